"""3DGS optimisation of a baseline from SfM points, with the reference training schedule scaled for the CPU.

Reference settings (ALGORITHM.md): L = (1 - l) L1 + l (1 - SSIM) with l = 0.2; Adam with per-parameter
learning rates (positions 1.6e-4 -> 1.6e-6 exponentially, times the scene extent; SH DC 2.5e-3, rest /20;
opacity 0.05; scale 5e-3; rotation 1e-3); densify every 100 iterations between `densify_from` and
`densify_until` where the screen-space (NDC) position gradient exceeds 2e-4: clone small Gaussians,
split large ones; prune opacity < 0.005; reset opacities periodically; raise the SH degree every 1000
iterations. On the CPU the iteration counts are smaller and a cap bounds the number of Gaussians.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from scar3d_core.eval.metrics import ssim_map
from scar3d_core.render import RasterConfig, rasterize
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import SH_C0, GaussianModel, num_sh_bases, spatial_order
from scar3d_core.sfm.refine import se3_exp_torch

Progress = Callable[[int, int, float], None]
"""progress(iteration, total iterations, loss)"""


@dataclass(frozen=True)
class TrainConfig:
    """Baseline training; the defaults fit a 320x240 scene of 60 views in about ten minutes on 2 cores."""

    iterations: int = 3000
    """Optimisation steps (one view each)."""
    max_seconds: float | None = None
    """Stop early after this much wall time (None: run all iterations)."""
    resolution_scale: float = 1.0
    """Train on images resized by this factor (intrinsics scaled to match)."""
    max_gaussians: int = 120_000
    """Densification stops adding Gaussians beyond this many."""
    lambda_dssim: float = 0.2
    """Weight of the D-SSIM term."""
    lr_means: float = 1.6e-4
    """Initial position learning rate, times the scene extent."""
    lr_means_final: float = 1.6e-6
    """Final position learning rate, times the scene extent (exponential decay)."""
    lr_sh_dc: float = 2.5e-3
    """Learning rate of the degree-0 SH coefficients."""
    lr_sh_rest_factor: float = 1.0 / 20.0
    """Higher-order SH learn at this fraction of the DC rate."""
    lr_opacity: float = 0.05
    """Opacity-logit learning rate."""
    lr_scales: float = 5e-3
    """Log-scale learning rate."""
    lr_quats: float = 1e-3
    """Quaternion learning rate."""
    densify_from: int = 300
    """First iteration at which to densify."""
    densify_until: int = 2000
    """Last iteration at which to densify."""
    densify_every: int = 100
    """Densify every this many iterations."""
    densify_grad_threshold: float = 2e-4
    """Mean screen-space (NDC) positional gradient above which a Gaussian is cloned or split."""
    percent_dense: float = 0.01
    """Gaussians larger than this fraction of the scene extent are split, smaller ones cloned."""
    prune_opacity: float = 0.005
    """Gaussians less opaque than this are removed when densifying."""
    opacity_reset_every: int = 1000
    """Reset all opacities to at most `opacity_reset_value` this often (0: never)."""
    opacity_reset_value: float = 0.01
    """Opacity after a reset."""
    sh_degree: int = 3
    """Final SH degree."""
    sh_degree_every: int = 500
    """Raise the active SH degree by one this often."""
    init_opacity: float = 0.1
    """Opacity of the Gaussians made from SfM points."""
    init_max_points: int = 60_000
    """At most this many SfM points initialise Gaussians (a random subset when there are more)."""
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Background colour behind the Gaussians."""
    seed: int = 0
    """Random seed: the same seed and inputs give the same model."""
    pose_lr: float = 0.0
    """Learning rate (Adam) of a pose correction per photo, trained with the Gaussians: a twist
    whose rotation is in radians and translation in units of the scene extent (0: the SfM poses
    stay fixed). Each photo's pose gets a step only when the photo is drawn (iterations / photos
    steps in all), so the rate is constant. For SfM poses that disagree by tenths of a degree
    (low-texture rooms, loosely registered photos), where fixed poses blur the model. The first
    photo's pose stays fixed: it pins the frame of the scene."""
    pose_from: int = 500
    """First iteration at which poses are corrected (the coarse structure is in place by then)."""


@dataclass
class TrainResult:
    model: GaussianModel
    iterations: int
    seconds: float
    history: list[dict[str, float]]  # per logged iteration: iteration, seconds, loss, gaussians
    cameras: list[Camera] = field(default_factory=list)  # the input cameras, poses corrected (`pose_lr`)


class _PoseCorrections:
    """One twist [6] per camera (translation in units of `extent`, rotation in radians), applied on
    the left of its pose: cam_from_world' = exp(xi) @ cam_from_world. Camera 0 is not corrected."""

    def __init__(self, cameras: list[Camera], extent: float, lr: float) -> None:
        self.init = [c.cam_from_world.double() for c in cameras]
        self.unit = torch.tensor([extent] * 3 + [1.0] * 3, dtype=torch.float64)
        self.xi = [torch.zeros(6, dtype=torch.float64, requires_grad=True) for _ in cameras]
        self.opt = torch.optim.Adam(self.xi[1:], lr=lr) if len(cameras) > 1 else None

    def pose(self, i: int) -> Tensor:
        """cam_from_world [4, 4] float64 of camera i, differentiable in its twist."""
        if i == 0:
            return self.init[0]
        return se3_exp_torch(self.xi[i] * self.unit) @ self.init[i]

    def step(self) -> None:
        """One Adam step on the twists that received a gradient (the others keep theirs)."""
        if self.opt is not None:
            self.opt.step()
            self.opt.zero_grad(set_to_none=True)

    def corrected(self, cameras: list[Camera]) -> list[Camera]:
        """`cameras` with the corrected poses (in their own dtype), detached."""
        with torch.no_grad():
            return [c.with_pose(self.pose(i).to(c.cam_from_world.dtype)) for i, c in enumerate(cameras)]


def init_from_points(
    points: Tensor, colors: Tensor, config: TrainConfig, gen: torch.Generator
) -> GaussianModel:
    """Isotropic Gaussians at SfM points [P, 3] with colours [P, 3] in [0, 1], sized by neighbour distance."""
    if len(points) > config.init_max_points:
        keep = torch.randperm(len(points), generator=gen)[: config.init_max_points]
        points, colors = points[keep], colors[keep]
    n = len(points)
    # Mean distance to the 3 nearest neighbours (chunked to bound memory).
    d2 = []
    for chunk in torch.split(points, 2048):
        dist = torch.cdist(chunk, points)
        d2.append(torch.topk(dist, k=min(4, n), largest=False).values[:, 1:].pow(2).mean(1))
    scale = torch.sqrt(torch.cat(d2).clamp_min(1e-7))
    k = num_sh_bases(config.sh_degree)
    sh = torch.zeros(n, k, 3)
    sh[:, 0] = (colors - 0.5) / SH_C0
    logit = math.log(config.init_opacity / (1 - config.init_opacity))
    return GaussianModel(
        points.float().clone(),
        torch.tensor([[1.0, 0.0, 0.0, 0.0]]).repeat(n, 1),
        torch.log(scale)[:, None].repeat(1, 3).float(),
        torch.full((n,), logit),
        sh,
    )


class GaussianTrainer:
    """Trainable parameters of a model with one Adam group per parameter, and the 3DGS
    densification (clone, split, prune) that keeps Adam's state with the Gaussians it keeps.

    Learning rates are `cfg`'s, the centres' times `extent` (the scene's size, or the depth of the
    region a scene update fits). Screen-space gradients are gathered in `grad_accum` /
    `grad_count` by the caller (one entry per Gaussian, [N]). `origin` [N] int64 says which
    Gaussian of the initial model each one is, or descends from by cloning and splitting."""

    def __init__(self, model: GaussianModel, extent: float, cfg: TrainConfig) -> None:
        self.cfg = cfg
        self.extent = extent
        self.params = {k: torch.nn.Parameter(v.detach().clone()) for k, v in model.parameters().items()}
        self._make_optimizer()
        self.grad_accum = torch.zeros(len(model))
        self.grad_count = torch.zeros(len(model))
        self.origin = torch.arange(len(model))

    def _lrs(self) -> dict[str, float]:
        c = self.cfg
        return {"means": c.lr_means * self.extent, "quats": c.lr_quats, "log_scales": c.lr_scales,
                "opacity_logits": c.lr_opacity, "sh": c.lr_sh_dc}  # fmt: skip

    def _make_optimizer(self, state: dict[str, dict[str, Tensor]] | None = None) -> None:
        lrs = self._lrs()
        groups = [{"params": [p], "lr": lrs[k], "name": k} for k, p in self.params.items()]
        self.opt = torch.optim.Adam(groups,
                                    eps=1e-15)  # fmt: skip
        if state:
            for group in self.opt.param_groups:
                p = group["params"][0]
                self.opt.state[p] = state[group["name"]]

    def model(self) -> GaussianModel:
        return GaussianModel(**dict(self.params.items()))

    def set_means_lr(self, step: int) -> None:
        c = self.cfg
        t = min(step / max(c.iterations, 1), 1.0)
        lr = math.exp((1 - t) * math.log(c.lr_means) + t * math.log(c.lr_means_final)) * self.extent
        for group in self.opt.param_groups:
            if group["name"] == "means":
                group["lr"] = lr

    def sh_grad_scale(self) -> None:
        # The higher-order SH share the group of the DC term; scale their gradients instead.
        g = self.params["sh"].grad
        if g is not None and g.shape[1] > 1:
            g[:, 1:] *= self.cfg.lr_sh_rest_factor

    def edit(
        self, keep: Tensor, extra: dict[str, Tensor] | None = None, extra_origin: Tensor | None = None
    ) -> None:
        """Keep the Gaussians in `keep` [N] bool, append `extra` (whose `origin` is `extra_origin`
        [E] int64; None: -1, none); Adam state follows, new ones start at 0."""
        state = {}
        for group in self.opt.param_groups:
            name, p = group["name"], group["params"][0]
            st = self.opt.state.get(p, {})
            new_state = {}
            for key in ("exp_avg", "exp_avg_sq"):
                if key in st:
                    v = st[key][keep]
                    if extra:
                        v = torch.cat([v, torch.zeros_like(extra[name])])
                    new_state[key] = v
            if "step" in st:
                new_state["step"] = st["step"]
            state[name] = new_state
        for name in self.params:
            v = self.params[name].detach()[keep]
            if extra:
                v = torch.cat([v, extra[name]])
            self.params[name] = torch.nn.Parameter(v)
        self._make_optimizer(state)
        n_extra = 0 if not extra else len(extra["means"])
        self.grad_accum = torch.cat([self.grad_accum[keep], torch.zeros(n_extra)])
        self.grad_count = torch.cat([self.grad_count[keep], torch.zeros(n_extra)])
        new_origin = torch.full((n_extra,), -1, dtype=torch.int64) if extra_origin is None else extra_origin
        self.origin = torch.cat([self.origin[keep], new_origin])

    def gather_gradients(self, means2d_grad: Tensor, visible: Tensor, width: int, height: int) -> None:
        """Add one step's screen-space centre gradients ([N, 2] pixels, of the Gaussians `visible`
        [N] bool in a `width` x `height` view) to the densification statistics, in NDC units
        (x 0.5 W, 0.5 H), the reference threshold's unit."""
        g = means2d_grad * torch.tensor([0.5 * width, 0.5 * height])
        self.grad_accum[visible] += g[visible].norm(dim=1)
        self.grad_count[visible] += 1

    def densify(self, gen: torch.Generator) -> None:
        """Clone the small Gaussians and split the big ones (`percent_dense` x extent) whose mean
        screen-space gradient is at least `densify_grad_threshold`, up to `max_gaussians` in all;
        drop those less opaque than `prune_opacity`; reset the gradient statistics."""
        c = self.cfg
        with torch.no_grad():
            grads = self.grad_accum / self.grad_count.clamp_min(1)
            opac = torch.sigmoid(self.params["opacity_logits"])
            scales = torch.exp(self.params["log_scales"])
            big = scales.max(1).values > c.percent_dense * self.extent
            hot = grads >= c.densify_grad_threshold
            room = max(c.max_gaussians - len(opac), 0)
            clone = hot & ~big
            split = hot & big
            # Respect the cap (clone and split each add one Gaussian net): prefer the highest gradients.
            if int(hot.sum()) > room:
                ranked = torch.argsort(torch.where(hot, grads, torch.full_like(grads, -1.0)), descending=True)
                allowed = torch.zeros_like(hot)
                allowed[ranked[:room]] = True
                clone &= allowed
                split &= allowed
            extra: dict[str, list[Tensor]] = {k: [] for k in self.params}
            for k in self.params:
                extra[k].append(self.params[k].detach()[clone])
            # Split: two samples from each Gaussian, scales / 1.6 (reference).
            if split.any():
                from scar3d_core.render.projection import quat_to_rotmat

                s = scales[split].repeat(2, 1)
                samples = torch.randn(s.shape, generator=gen) * s
                rot = quat_to_rotmat(self.params["quats"].detach()[split]).repeat(2, 1, 1)
                extra["means"].append(
                    (rot @ samples[..., None])[..., 0] + self.params["means"].detach()[split].repeat(2, 1)
                )
                extra["log_scales"].append(torch.log(s / 1.6))
                for k in ("quats", "opacity_logits", "sh"):
                    v = self.params[k].detach()[split]
                    extra[k].append(v.repeat(2, *([1] * (v.ndim - 1))))
            prune = (opac < c.prune_opacity) | split
            origin = torch.cat([self.origin[clone], self.origin[split].repeat(2)])
            self.edit(~prune, {k: torch.cat(v) for k, v in extra.items()}, origin)
            self.grad_accum.zero_()
            self.grad_count.zero_()

    def reset_opacity(self) -> None:
        with torch.no_grad():
            cap = math.log(self.cfg.opacity_reset_value / (1 - self.cfg.opacity_reset_value))
            self.params["opacity_logits"].clamp_(max=cap)
            for group in self.opt.param_groups:
                if group["name"] == "opacity_logits":
                    st = self.opt.state.get(group["params"][0], {})
                    for key in ("exp_avg", "exp_avg_sq"):
                        if key in st:
                            st[key].zero_()


def _resize_mask(mask: Tensor, height: int, width: int) -> Tensor:
    """A bool mask [H, W] at another size [height, width] (area average, then the majority)."""
    small = torch.nn.functional.interpolate(mask[None, None].float(), size=(height, width), mode="area")
    return small[0, 0] > 0.5


def image_loss(image: Tensor, target: Tensor, lambda_dssim: float, mask: Tensor | None = None) -> Tensor:
    """3DGS loss (1 - lambda) L1 + lambda (1 - SSIM) of a render against a photo [H, W, 3], over the
    pixels of `mask` [H, W] bool (all when None; zero when the mask is empty)."""
    l1 = (image - target).abs().mean(dim=2)
    dssim = 1 - ssim_map(image, target)
    per_pixel = (1 - lambda_dssim) * l1 + lambda_dssim * dssim  # [H, W]
    if mask is None:
        return per_pixel.mean()
    return (per_pixel * mask).sum() / mask.sum().clamp_min(1)


def _scene_extent(cameras: list[Camera]) -> float:
    centers = torch.stack([c.center.double() for c in cameras])
    return float(1.1 * (centers - centers.mean(0)).norm(dim=1).max().clamp_min(1e-3))


def train_baseline(
    cameras: list[Camera],
    images: list[Tensor],  # each [H, W, 3] float in [0, 1], matching its camera's size
    points: Tensor,  # [P, 3] SfM points
    colors: Tensor,  # [P, 3] their colours in [0, 1]
    config: TrainConfig | None = None,
    progress: Progress | None = None,
    snapshot: Callable[[int, GaussianModel], None] | None = None,
    snapshot_every: int = 0,
    masks: list[Tensor | None] | None = None,  # per image [H, W] bool: pixels the loss uses (None: all)
) -> TrainResult:
    """Optimise a 3DGS from SfM points to fit the images. Deterministic for a given seed. The
    model comes back in `spatial_order`.

    `masks` leave pixels out of the loss (a re-fit's stale regions of older photos, `refit.py`).

    `snapshot(iteration, model)` is called every `snapshot_every` iterations (e.g. to evaluate);
    its time is not counted in the training time or the `max_seconds` budget.
    """
    cfg = config or TrainConfig()
    if len(cameras) != len(images) or not cameras:
        raise ValueError("train_baseline needs one image per camera and at least one camera")
    given = list(cameras)
    weights = list(masks) if masks is not None else [None] * len(images)
    if len(weights) != len(images):
        raise ValueError("train_baseline needs one mask (or None) per image")
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    if cfg.resolution_scale != 1.0:
        cams, imgs = [], []
        for cam, img in zip(cameras, images, strict=True):
            w, h = (
                max(1, round(cam.width * cfg.resolution_scale)),
                max(1, round(cam.height * cfg.resolution_scale)),
            )
            cams.append(cam.scaled(w, h))
            small = torch.nn.functional.interpolate(img.permute(2, 0, 1)[None], size=(h, w), mode="area")
            imgs.append(small[0].permute(1, 2, 0).contiguous())
        weights = [None if m is None else _resize_mask(m, img.shape[0], img.shape[1])
                   for m, img in zip(weights, imgs, strict=True)]  # fmt: skip
        cameras, images = cams, imgs
    extent = _scene_extent(cameras)
    trainer = GaussianTrainer(init_from_points(points.float(), colors.float(), cfg, gen), extent, cfg)
    poses = _PoseCorrections(cameras, extent, cfg.pose_lr) if cfg.pose_lr > 0 else None
    bg = torch.tensor(cfg.background)
    raster = RasterConfig()
    history: list[dict[str, float]] = []
    start = time.perf_counter()
    paused = 0.0  # time spent in snapshot callbacks
    order = np.random.default_rng(cfg.seed)
    queue: list[int] = []
    step = 0
    for step in range(1, cfg.iterations + 1):
        if not queue:
            queue = order.permutation(len(cameras)).tolist()
        i = queue.pop()
        cam, target = cameras[i], images[i]
        move_pose = poses is not None and step >= cfg.pose_from
        if poses is not None and move_pose:  # before pose_from every twist is 0: the pose as given
            cam = cam.with_pose(poses.pose(i))
        trainer.set_means_lr(step)
        degree = min(cfg.sh_degree, (step - 1) // cfg.sh_degree_every)
        model = trainer.model()
        if degree < model.sh_degree:  # only the active SH bands are evaluated (and trained)
            model = GaussianModel(model.means, model.quats, model.log_scales, model.opacity_logits,
                                  model.sh[:, : num_sh_bases(degree)])  # fmt: skip
        out = rasterize(model, cam, background=bg, config=raster)
        out.means2d.retain_grad()
        loss = image_loss(out.color, target, cfg.lambda_dssim, weights[i])
        trainer.opt.zero_grad(set_to_none=True)
        loss.backward()
        trainer.sh_grad_scale()
        trainer.opt.step()
        if poses is not None and move_pose:
            poses.step()
        if snapshot is not None and snapshot_every and step % snapshot_every == 0:
            t0 = time.perf_counter()  # before densification/opacity reset: the model as trained so far
            snapshot(step, trainer.model().detach())
            paused += time.perf_counter() - t0
        with torch.no_grad():
            if step <= cfg.densify_until and out.means2d.grad is not None:
                trainer.gather_gradients(out.means2d.grad, out.visible, cam.width, cam.height)
            if cfg.densify_from <= step <= cfg.densify_until and step % cfg.densify_every == 0:
                trainer.densify(gen)
            if cfg.opacity_reset_every and step % cfg.opacity_reset_every == 0 and step < cfg.densify_until:
                trainer.reset_opacity()
        elapsed = time.perf_counter() - start - paused
        out_of_time = cfg.max_seconds is not None and elapsed > cfg.max_seconds
        if step % 50 == 0 or step == cfg.iterations or out_of_time:
            history.append({"iteration": step, "seconds": elapsed, "loss": float(loss.detach()),
                            "gaussians": float(len(trainer.params["means"]))})  # fmt: skip
            if progress:
                progress(step, cfg.iterations, float(loss.detach()))
        if out_of_time:
            break
    # Stored in space order: a later local change then rewrites few chunks of the PLY (versionstore).
    model = spatial_order(trainer.model().detach())
    corrected = poses.corrected(given) if poses is not None else given
    return TrainResult(model, step, time.perf_counter() - start - paused, history, corrected)
