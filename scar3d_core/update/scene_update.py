"""Continual reconstruction (ALGORITHM.md section 6): update the baseline only where it changed.

0. Verify the detected masks against the photos (`verify.py`): keep the pixels where the photo
   disagrees with the baseline render clearly more than around the mask, and the removal
   Gaussians whose blending weight falls mostly on such pixels. The steps below use these.
1. Remove the baseline Gaussians that detection selected for removal regions. Their footprint
   (`footprint.py`) is read first: the ring of pixels around the object that they drew in part,
   in the post views and in the baseline views that see them best (the anchors).
2. Fit the changed regions from the masked post photos. New Gaussians are seeded at the change
   masks' pixels (a grid of `seed_stride` pixels), on the depth of the unchanged surface around
   each mask component (for an addition: the surface it stands on or in front of; for a removal:
   what the object hid), with the photo's colour. Only these new Gaussians are optimised; the
   baseline's stay frozen, and the loss is restricted to the (dilated) change masks of each view,
   rendered in a window around them (the camera cropped to the masks' box) so a step costs a
   fraction of a full render. Where a removal's ring is, in the post views and the anchors,
   the target is the baseline's render before the removal, and more new Gaussians are seeded on
   the anchors' rings: what the removed Gaussians drew around the object is drawn again.
3. The new Gaussians are then chosen by the same voting and pruning as detection: a Gaussian is
   kept when most of its blending weight in the post views falls inside the change masks and its
   centre is inside them in the views that see it. Those that drifted elsewhere are dropped.
   The ring's seeds are judged the same way over the post views and the anchors, with the
   footprints as masks.

The baseline Gaussians that survive step 1 come out bit-for-bit identical: they are never
optimised, only copied, and the new ones are appended after them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from scar3d_core.detect.components import dilate, grid, label, ring
from scar3d_core.detect.hull import HullConfig, hull_search
from scar3d_core.detect.reference import backproject, surface_depth
from scar3d_core.detect.voting import PruneConfig, VotingConfig, aggregate_votes, prune, trace_views
from scar3d_core.eval.metrics import ssim_map
from scar3d_core.render import rasterize
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import SH_C0, GaussianModel, num_sh_bases
from scar3d_core.train.baseline import GaussianTrainer, TrainConfig
from scar3d_core.update.footprint import Footprint, FootprintConfig, anchor_cameras, footprint
from scar3d_core.update.verify import VerifyConfig, verify

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class DensifyConfig:
    """3DGS densification of the new Gaussians while they are fitted (ALGORITHM.md section 6:
    "then densify inside the region"): the seeds are one per `seed_stride` pixels of one view, too
    few for the detail of a close-up, so the ones whose screen-space gradient stays high are
    cloned (small) or split (big) as in the baseline's training. Baseline Gaussians never are."""

    every: int = 0
    """Densify every this many fitting steps (0: never)."""
    start: int = 50
    """First step at which to densify."""
    until: int = 250
    """No densification after this step (the last steps fit what is there)."""
    grad_threshold: float = 2e-4
    """Mean screen-space (NDC) gradient of a centre above which it is cloned or split."""
    percent_dense: float = 0.01
    """New Gaussians larger than this fraction of the change's depth are split, smaller cloned."""
    max_factor: float = 4.0
    """At most this many times the number of seeds in all."""
    prune_opacity: float = 0.005
    """New Gaussians less opaque than this are dropped when densifying."""


@dataclass(frozen=True)
class UpdateConfig:
    """The local scene update."""

    iterations: int = 300
    """Optimisation steps of the new Gaussians (one post view per step)."""
    verify: VerifyConfig = field(default_factory=VerifyConfig)
    """Step 0: the change pixels are cut down to where the photos disagree with the baseline, and
    only removal Gaussians on such pixels are deleted (`verify.py`)."""
    footprint: FootprintConfig = field(default_factory=FootprintConfig)
    """What removed Gaussians drew around their object is fitted again, in the post views and in
    the baseline views that see them best (`footprint.py`)."""
    max_seconds: float | None = None
    """Stop the optimisation after this many seconds (None: run all iterations)."""
    seed_stride: int = 2
    """One new Gaussian per this many pixels along each axis of a change mask, per view."""
    seed_opacity: float = 0.5
    """Initial opacity of a new Gaussian."""
    seed_scale: float = 1.0
    """Initial size of a new Gaussian, in seed-grid cells at its depth."""
    ring_width: int = 6
    """The unchanged surface around a mask component is read in a ring this many pixels wide."""
    opaque_alpha: float = 0.5
    """... on the pixels the baseline renders at least this opaque."""
    fill_depth_tolerance: float = 0.5
    """A seed on a removal pixel is put at the depth the baseline renders there without the removed
    Gaussians (what the object hid) where that is opaque and within this fraction of the
    surrounding surface's depth; elsewhere at the surrounding surface's depth (0: always there, a
    plane facing the camera across the whole component, the rule before the twenty-third
    session). That plane stood in front of the surface behind a removed box on a table and hid an
    unchanged object from other viewpoints: room0_remove4's unchanged pixels on the walk views
    -0.83 dB -> -0.06 dB against G_pre; five scenarios: change crops +0.27 dB (test) and +0.37 dB
    (walk), second-batch objects 4 -> 3 (docs/update.md). 1.0 and 10000 gave the same means."""
    min_seed_views: int = 2
    """An addition seed is kept only where at least this many other post views (at most all but
    one of the others, at least one) hold its point (the hull search's best depth) inside their
    addition masks (0: every seed). A mask pixel too few views agree with has no depth to seed
    at: fitted from a few close views it paints wrong places seen from elsewhere (version chain,
    step 17: a false addition over floor blotches cost the unchanged regions of the test views
    0.49 dB with 0, +0.01 with 2; the other eight replayed steps within 0.003 dB; room0 of the
    standard suite: test views +0.04 dB, crops +0.14, second-batch objects 5 -> 4; dev scene
    full image -0.02 dB; docs/update.md)."""
    hull: HullConfig = field(default_factory=HullConfig)
    """An addition's seed depth is searched along its ray up to the surrounding surface's depth:
    the point inside the addition masks of the most other views that see it (`detect/hull.py`)."""
    loss_dilation: int = 3
    """The loss covers the change masks dilated by this many pixels (edges of the new content)."""
    crop_margin: int = 8
    """Each step renders the box around the view's loss region plus this margin (pixels)."""
    outside_weight: float = 1.0
    """Weight of the window's pixels outside the loss region, whose target is the baseline's own
    render: new Gaussians may not change what did not change (0: the paper's masked loss only)."""
    lambda_dssim: float = 0.2
    """Weight of (1 - SSIM) in the loss, as the baseline's training (the rest is L1)."""
    lr_means: float = 1.6e-4
    """Learning rate of the centres, times the depth of the change (as 3DGS scales it by extent)."""
    lr_sh_dc: float = 2.5e-3
    """Learning rate of the base colour."""
    lr_opacity: float = 0.05
    """Learning rate of the opacity logits."""
    lr_scales: float = 5e-3
    """Learning rate of the log-scales."""
    lr_quats: float = 1e-3
    """Learning rate of the rotations."""
    densify: DensifyConfig = field(default_factory=DensifyConfig)
    """Step 2: densification of the new Gaussians inside the change regions (off by default)."""
    voting: VotingConfig = field(default_factory=VotingConfig)
    """Step 3: voting over the new Gaussians with the change masks."""
    prune: PruneConfig = field(default_factory=PruneConfig)
    """Step 3: pruning of the voted new Gaussians."""
    raster: RasterConfig = field(default_factory=lambda: RasterConfig(backend="cpu"))
    """Rendering settings."""
    seed: int = 0
    """Random seed (view order)."""


@dataclass
class UpdateView:
    """One registered post view with its detected change masks."""

    camera: Camera
    photo: Tensor  # [H, W, 3] in [0, 1]
    addition: Tensor  # [H, W] bool
    removal: Tensor  # [H, W] bool

    @property
    def change(self) -> Tensor:
        return self.addition | self.removal


@dataclass
class UpdateResult:
    """The updated scene and what the update did."""

    model: GaussianModel
    removed: int  # baseline Gaussians deleted
    seeded: int  # new Gaussians before selection (the seeds and what densification made of them)
    added: int  # new Gaussians kept
    iterations: int
    seconds: dict[str, float]
    verified: dict[str, int] = field(default_factory=dict)  # masked / kept pixels, removals kept

    def to_dict(self) -> dict[str, object]:
        seconds = {k: round(v, 3) for k, v in self.seconds.items()}
        return {"removed": self.removed, "seeded": self.seeded, "added": self.added,
                "iterations": self.iterations, "verified": self.verified, "seconds": seconds}  # fmt: skip


def update_scene(
    model: GaussianModel,
    views: list[UpdateView],
    removed: Tensor,
    config: UpdateConfig | None = None,
    progress: Progress | None = None,
    anchors: list[Camera] | None = None,
) -> UpdateResult:
    """G_post from G_pre, the post views with their change masks, and the Gaussians to remove.

    Args:
        model: the baseline G_pre (N Gaussians).
        views: registered post views with addition/removal masks.
        removed: [R] int64 indices into `model` of the Gaussians of removal regions.
        anchors: the baseline's own cameras (e.g. its photos'); up to `config.footprint.anchor_views`
            of them keep the baseline's render around removed objects (None: the post views only).
    Returns:
        the updated model: `model` without the removals the photos support (`config.verify`; all
        of `removed` when it is off), in the same order, then the new Gaussians.
    """
    cfg = config or UpdateConfig()
    report = progress or (lambda stage, fraction: None)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    report("verifying", 0.0)
    evidence = verify(model.detach(), [v.camera for v in views], [v.photo for v in views],
                      [v.change for v in views], removed.long(), cfg.verify, cfg.raster)  # fmt: skip
    views = [replace(v, addition=v.addition & m, removal=v.removal & m)
             for v, m in zip(views, evidence.masks, strict=True)]  # fmt: skip
    renders = evidence.renders or [None] * len(views)  # the baseline at each view, where verify rendered it
    verified = {"masked_pixels": evidence.masked_pixels, "kept_pixels": evidence.kept_pixels,
                "removals_kept": evidence.kept_removals}  # fmt: skip
    seconds["verify"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    keep = torch.ones(len(model), dtype=torch.bool)
    keep[evidence.removed] = False
    base = model.detach().subset(torch.nonzero(keep).squeeze(1))
    changed = [v for v in views if bool(v.change.any())]
    changed_renders = [r for v, r in zip(views, renders, strict=True) if bool(v.change.any())]
    if not changed:
        return UpdateResult(base, int((~keep).sum()), 0, 0, 0, seconds, verified)
    report("seeding", 0.05)
    feet: list[Footprint | None] = [None] * len(changed)
    rings: list[Footprint] = []
    if cfg.footprint.enabled and bool((~keep).any()):
        gone = ~keep
        feet = [footprint(model, v.camera, gone, cfg.footprint, cfg.raster, before=r)
                for v, r in zip(changed, changed_renders, strict=True)]  # fmt: skip
        chosen_anchors = anchor_cameras(model, torch.nonzero(gone).squeeze(1), anchors or [],
                                        cfg.footprint.anchor_views)  # fmt: skip
        rings = [f for f in (footprint(model, c, gone, cfg.footprint, cfg.raster) for c in chosen_anchors)
                 if bool(f.ring.any())]  # fmt: skip
    seeds, fills = _seed(base, changed, cfg)
    ring_seeds = _seed_rings(base, rings, cfg)
    seconds["seed"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    windows = _windows(base, changed, feet, rings, cfg)
    fitted, origin, iterations = _fit(GaussianModel.cat([seeds, ring_seeds]), windows, cfg,
                                      lambda f: report("fitting", 0.1 + 0.8 * f))  # fmt: skip
    # what fills a removal: the seeds on removal pixels and on the rings, and their offspring
    fills = torch.cat([fills, torch.ones(len(ring_seeds), dtype=torch.bool)])[origin]
    seconds["fit"] = time.perf_counter() - t0
    report("selecting", 0.9)
    t0 = time.perf_counter()
    post = [(v.camera, v.change | (f.ring if f is not None else torch.zeros_like(v.change)))
            for v, f in zip(changed, feet, strict=True)]  # fmt: skip
    if rings:  # what fills a removal must stay inside its footprint in the anchors too
        judges = post + [(f.camera, f.ring | f.object) for f in rings]
        chosen = torch.cat([_select(base, fitted, post, torch.nonzero(~fills).squeeze(1), cfg),
                            _select(base, fitted, judges, torch.nonzero(fills).squeeze(1), cfg)])  # fmt: skip
    else:
        chosen = _select(base, fitted, post, torch.arange(len(fitted)), cfg)
    seconds["select"] = time.perf_counter() - t0
    out = GaussianModel.cat([base, fitted.subset(chosen)])
    report("done", 1.0)
    return UpdateResult(out, int((~keep).sum()), len(fitted), len(chosen), iterations, seconds, verified)


def _seed_rings(base: GaussianModel, rings: list[Footprint], cfg: UpdateConfig) -> GaussianModel:
    """New Gaussians on a grid of each anchor's ring, at the depth of the surface the baseline
    renders there without the removed Gaussians, with the colour it rendered there before."""
    means, colors, scales = [], [], []
    s = cfg.seed_stride
    for ring_view in rings:
        cam = ring_view.camera
        with torch.no_grad():
            ren = rasterize(base, cam, config=cfg.raster)
        depth = surface_depth(ren).double()
        pick = grid(ring_view.ring, s) & ring_view.ring & (ren.alpha >= cfg.opaque_alpha) & (depth > 0)
        if not bool(pick.any()):
            continue
        means.append(backproject(cam, depth)[pick])
        colors.append(ring_view.before[pick].double())
        scales.append(depth[pick] * s * cfg.seed_scale / cam.fx)
    return _gaussians(base, means, colors, scales, cfg)


def _seed(base: GaussianModel, views: list[UpdateView], cfg: UpdateConfig) -> tuple[GaussianModel, Tensor]:
    """New Gaussians on a grid of each view's change-mask pixels, at the surrounding surface's depth;
    and [S] bool: which were seeded on removal pixels (they fill what a removed object hid)."""
    means, colors, scales, fills = [], [], [], []
    s = cfg.seed_stride
    depths, alphas = [], []  # the baseline's, per view (the hull search reads the other views')
    need = min(cfg.min_seed_views, max(len(views) - 2, 1))  # agreeing views; a small batch: all but one
    for view in views:
        with torch.no_grad():
            ren = rasterize(base, view.camera, config=cfg.raster)
        depths.append(surface_depth(ren).double())
        alphas.append(ren.alpha)
    for k, (view, depth, alpha) in enumerate(zip(views, depths, alphas, strict=True)):
        cam = view.camera
        opaque = alpha >= cfg.opaque_alpha
        labels, count = label(view.change)
        seed_depth = torch.zeros_like(depth)
        for c in range(1, count + 1):
            comp = labels == c
            around = depth[ring(comp, cfg.ring_width) & opaque & ~view.change]
            if len(around) == 0:
                around = depth[comp & opaque]
            if len(around):
                seed_depth[comp] = float(around.median())
        if cfg.fill_depth_tolerance > 0:
            behind = view.removal & opaque & (seed_depth > 0) & (depth > 0)
            behind &= (depth - seed_depth).abs() <= cfg.fill_depth_tolerance * seed_depth
            seed_depth = torch.where(behind, depth, seed_depth)
        pick = grid(view.change, s) & view.change & (seed_depth > 0)
        if not bool(pick.any()):
            continue
        points = backproject(cam, seed_depth)[pick]
        additions = view.addition[pick]
        if bool(additions.any()):
            others = [(v.camera, v.addition) for j, v in enumerate(views) if j != k]
            if others:
                other_depths = [d for j, d in enumerate(depths) if j != k]
                best, score, seen = hull_search(cam, points[additions], others, cfg.hull, other_depths)
                points[additions] = best
                agreed = torch.ones(len(points), dtype=torch.bool)
                agreed[additions] = score * seen >= need - 0.5  # counts held as floats
                pick[pick.clone()] = agreed
                points, additions = points[agreed], additions[agreed]
            seed_depth[pick] = cam.project(points)[1]
        means.append(points)
        fills.append(~additions)
        colors.append(view.photo[pick].double())
        scales.append(seed_depth[pick] * s * cfg.seed_scale / cam.fx)
    fill = torch.cat(fills) if fills else torch.zeros(0, dtype=torch.bool)
    return _gaussians(base, means, colors, scales, cfg), fill


def _gaussians(base: GaussianModel, means: list[Tensor], colors: list[Tensor], scales: list[Tensor],
               cfg: UpdateConfig) -> GaussianModel:  # fmt: skip
    """Isotropic new Gaussians of `base`'s kind at points [P, 3] with colours [P, 3] and sizes [P]."""
    if not means:
        return base.subset(torch.zeros(0, dtype=torch.int64))
    pts, rgb, size = torch.cat(means), torch.cat(colors), torch.cat(scales)
    n = len(pts)
    dtype = base.dtype
    sh = torch.zeros(n, num_sh_bases(base.sh_degree), 3, dtype=dtype)
    sh[:, 0] = ((rgb - 0.5) / SH_C0).to(dtype)
    logit = math.log(cfg.seed_opacity / (1 - cfg.seed_opacity))
    return GaussianModel(
        pts.to(dtype),
        torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=dtype).repeat(n, 1),
        torch.log(size.clamp_min(1e-6))[:, None].repeat(1, 3).to(dtype),
        torch.full((n,), logit, dtype=dtype),
        sh,
    )


def photometric_loss(
    image: Tensor, target: Tensor, lambda_dssim: float, weight: Tensor | None = None
) -> Tensor:
    """(1 - lambda) L1 + lambda (1 - SSIM) of images [H, W, 3], as weighted means over pixels
    (weight [H, W]; None: every pixel counts once)."""
    w = torch.ones(image.shape[:2], dtype=image.dtype) if weight is None else weight
    l1 = ((image - target).abs() * w[..., None]).sum() / (3 * w.sum()).clamp_min(1e-9)
    dssim = ((1 - ssim_map(image, target)) * w).sum() / w.sum().clamp_min(1e-9)
    return (1 - lambda_dssim) * l1 + lambda_dssim * dssim


def crop_camera(camera: Camera, mask: Tensor, margin: int) -> tuple[Camera, tuple[int, int, int, int]]:
    """The camera restricted to the box around mask [H, W] bool plus `margin` px; and (y0, y1, x0, x1)."""
    ys, xs = torch.nonzero(mask, as_tuple=True)
    y0, y1 = max(int(ys.min()) - margin, 0), min(int(ys.max()) + margin + 1, camera.height)
    x0, x1 = max(int(xs.min()) - margin, 0), min(int(xs.max()) + margin + 1, camera.width)
    crop = replace(camera, width=x1 - x0, height=y1 - y0, cx=camera.cx - x0, cy=camera.cy - y0)
    return crop, (y0, y1, x0, x1)


Window = tuple[Camera, Tensor, Tensor, GaussianModel]
"""(cropped camera, target [h, w, 3], loss weight [h, w], the frozen Gaussians that reach it)."""


def _windows(base: GaussianModel, views: list[UpdateView], feet: list[Footprint | None],
             rings: list[Footprint], cfg: UpdateConfig) -> list[Window]:  # fmt: skip
    """The fitting windows: one per connected part of each post view's loss region (the dilated
    change mask and the removal's ring) and of each anchor's footprint. The target is the photo
    on the change mask and, elsewhere, the baseline's render before the removal; an anchor's
    object pixels do not count."""
    out: list[Window] = []
    for view, foot in zip(views, feet, strict=True):
        inside = dilate(view.change, cfg.loss_dilation)
        region = inside if foot is None else inside | foot.ring
        out += _crops(base, view.camera, region, foot, torch.where(inside, 1.0, cfg.outside_weight),
                      inside, view.photo, cfg)  # fmt: skip
    for ring_view in rings:
        weight = torch.where(ring_view.object, 0.0, torch.where(ring_view.ring, 1.0, cfg.outside_weight))
        out += _crops(base, ring_view.camera, ring_view.ring | ring_view.object, ring_view, weight,
                      torch.zeros_like(ring_view.ring), ring_view.before, cfg)  # fmt: skip
    return out


def _crops(base: GaussianModel, camera: Camera, region: Tensor, foot: Footprint | None, weight: Tensor,
           inside: Tensor, photo: Tensor, cfg: UpdateConfig) -> list[Window]:  # fmt: skip
    """Windows over the connected parts of `region` [H, W] bool: target `photo` [H, W, 3] on
    `inside` [H, W] bool, elsewhere the render before the removal (`foot`; None: nothing was
    removed, the baseline's render), loss `weight` [H, W]."""
    out: list[Window] = []
    labels, count = label(region)
    for c in range(1, count + 1):
        cam, (y0, y1, x0, x1) = crop_camera(camera, labels == c, cfg.crop_margin)
        with torch.no_grad():  # the frozen Gaussians that reach the window
            seen = rasterize(base, cam, config=cfg.raster).visible
        frozen = base.subset(torch.nonzero(seen).squeeze(1))
        if foot is None:
            with torch.no_grad():
                before = rasterize(frozen, cam, config=cfg.raster).color
        else:
            before = foot.before[y0:y1, x0:x1].to(base.dtype)
        target = torch.where(inside[y0:y1, x0:x1, None], photo[y0:y1, x0:x1].to(base.dtype), before)
        out.append((cam, target, weight[y0:y1, x0:x1].to(base.dtype), frozen))
    return out


def _fit(seeds: GaussianModel, crops: list[Window], cfg: UpdateConfig,
         report: Callable[[float], None]) -> tuple[GaussianModel, Tensor, int]:  # fmt: skip
    """Optimise the seeds in the windows with the baseline frozen (seeds outside every window only
    move through the selection afterwards), densifying them as `cfg.densify` says.

    Returns the fitted Gaussians, [F] int64: which seed each one is or descends from, and the
    steps run."""
    if len(seeds) == 0 or cfg.iterations <= 0 or not crops:
        return seeds, torch.arange(len(seeds)), 0
    centre = crops[0][0].center.to(seeds.dtype)
    depth = float(torch.linalg.norm(seeds.means - centre, dim=1).median())
    d = cfg.densify
    train = TrainConfig(lr_means=cfg.lr_means, lr_quats=cfg.lr_quats, lr_scales=cfg.lr_scales,
                        lr_opacity=cfg.lr_opacity, lr_sh_dc=cfg.lr_sh_dc, prune_opacity=d.prune_opacity,
                        densify_grad_threshold=d.grad_threshold, percent_dense=d.percent_dense,
                        max_gaussians=int(d.max_factor * len(seeds)))  # fmt: skip
    trainer = GaussianTrainer(seeds, depth, train)  # centres' rate x the change's depth
    gen = torch.Generator().manual_seed(cfg.seed)
    split_gen = torch.Generator().manual_seed(cfg.seed + 1)
    start = time.perf_counter()
    done = 0
    for step in range(cfg.iterations):
        if cfg.max_seconds is not None and time.perf_counter() - start > cfg.max_seconds:
            break
        cam, target, weight, frozen = crops[int(torch.randint(len(crops), (1,), generator=gen))]
        out = rasterize(GaussianModel.cat([frozen, trainer.model()]), cam, config=cfg.raster)
        densifying = d.every > 0 and step < d.until
        if densifying:
            out.means2d.retain_grad()
        loss = photometric_loss(out.color, target, cfg.lambda_dssim, weight)
        trainer.opt.zero_grad(set_to_none=True)
        loss.backward()
        trainer.opt.step()
        done = step + 1
        if densifying and out.means2d.grad is not None:
            n = len(frozen)
            trainer.gather_gradients(out.means2d.grad[n:], out.visible[n:], cam.width, cam.height)
            if done >= d.start and done % d.every == 0:
                trainer.densify(split_gen)
        if step % 25 == 0:
            report(step / cfg.iterations)
    return trainer.model().detach(), trainer.origin, done


def _select(base: GaussianModel, fitted: GaussianModel, judges: list[tuple[Camera, Tensor]],
            candidates: Tensor, cfg: UpdateConfig) -> Tensor:  # fmt: skip
    """Indices [K] of the `candidates` ([C] int64 into `fitted`) chosen by voting and pruning over
    `judges`, (camera, mask [H, W] bool) pairs: a new Gaussian stays where the masks allow it."""
    if len(candidates) == 0 or not judges:
        return torch.zeros(0, dtype=torch.int64)
    scene = GaussianModel.cat([base, fitted])
    masks = [m for _, m in judges]
    traces = trace_views(scene, [c for c, _ in judges], masks, cfg.raster)
    votes, _ = aggregate_votes(traces, cfg.voting)
    new = candidates + len(base)
    selected = new[votes[new] > cfg.voting.threshold]
    kept, _, _ = prune(selected, traces, masks, scene.opacities.detach().double(), cfg.prune)
    return selected[kept] - len(base)
