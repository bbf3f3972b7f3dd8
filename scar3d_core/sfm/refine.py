"""Photometric pose refinement: move a camera until the baseline's 3DGS render matches the photo.

Differencing (ALGORITHM.md section 1) compares the render and the photo pixel by pixel, so the
pose from PnP (a few tenths of a pixel at best, more with few matches) is refined against the
render itself, coarse to fine.

Two implementations of the same objective -- a robust (Cauchy) photometric residual between the
photo, corrected by a per-channel gain and bias, and the render:

- ``direct`` (the default, fast): direct image alignment with the render's depth. At each pyramid
  level the scene is rendered once or twice; between renders the pose is solved by Levenberg-
  Marquardt on the photo warped through the rendered depth (the warp of a pixel is exact for a
  rigid motion; only disocclusions differ, and they are outliers of the robust loss).
- ``rasterizer`` (the slow reference): Adam on the pose through the differentiable rasterizer,
  re-rendering at every step. Used by the tests to check the fast path.

Changed regions (objects added, removed, moved) are outliers: the Cauchy weights fall off with the
residual, scaled by a robust estimate of the residual spread (MAD). The refined pose is kept only
when it lowers the full-resolution robust cost of the initial (PnP) pose by at least
`min_relative_improvement` and moved the camera less than `max_rotation_deg` and
`max_translation_fraction`; otherwise the initial pose is kept and the reason recorded, so
refinement never makes a good pose worse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from scar3d_core.render import rasterize
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel

MAD_TO_SIGMA = 1.4826  # median absolute deviation -> standard deviation of a normal distribution


@dataclass(frozen=True)
class RefineConfig:
    """Photometric pose refinement against the baseline render."""

    enabled: bool = True
    """Refine PnP poses photometrically (off: keep the PnP pose)."""
    method: str = "direct"
    """'direct' (fast: alignment through the rendered depth) or 'rasterizer' (slow reference:
    gradient descent through the rasterizer)."""
    levels: tuple[float, ...] = (0.25, 0.5, 1.0)
    """Image scales of the coarse-to-fine pyramid, coarsest first."""
    renders_per_level: int = 2
    """direct: renders per coarse level; the pose is solved against each render's depth in between."""
    finest_renders: int = 1
    """direct: renders at the finest level (the costly one; the pose is nearly final by then)."""
    iterations: int = 10
    """direct: Levenberg-Marquardt steps per render. rasterizer: Adam steps per level x 4."""
    min_alpha: float = 0.95
    """Only pixels the render covers at least this much take part (background is undefined)."""
    cauchy_scale: float = 1.0
    """Cauchy loss scale in units of the robust residual spread; larger trusts more pixels."""
    sigma_floor: float = 0.005
    """Lower bound of the residual spread (colour units), so a near-perfect fit is not overweighted."""
    affine_brightness: bool = True
    """Also solve a per-channel gain and bias of the photo (exposure, white balance, lighting)."""
    damping: float = 1e-4
    """Initial Levenberg-Marquardt damping (relative to the diagonal)."""
    step_tolerance: float = 1e-6
    """Stop when a step changes the pose by less than this (radians / scene units)."""
    min_relative_improvement: float = 0.03
    """Keep the refined pose only if it lowers the full-resolution robust cost by this fraction:
    a good PnP pose sits in a flat basin where smaller gains are render noise, not alignment."""
    max_pixels: int = 20_000
    """direct: at most this many pixels per render take part, those with the strongest render
    gradient (flat pixels carry no pose information)."""
    max_rotation_deg: float = 2.0
    """Reject a refinement that rotates the camera further than this from the PnP pose."""
    max_translation_fraction: float = 0.05
    """... or moves it further than this fraction of the median scene depth."""
    cull_margin: float = 1.5
    """Only Gaussians inside the initial view's frustum widened by this factor are rendered."""
    learning_rate: float = 2e-3
    """rasterizer: Adam learning rate of the pose (radians / scene units scaled by the depth)."""


@dataclass
class RefineResult:
    """What refinement did to one pose."""

    cam_from_world: Tensor  # [4, 4] float64: the refined pose if accepted, else the initial one
    accepted: bool
    reason: str  # why the refinement was rejected ("" when accepted)
    cost_before: float  # full-resolution robust cost at the initial pose
    cost_after: float  # ... at the refined pose
    rotation_change_deg: float
    translation_change: float  # in scene units
    inlier_fraction_before: float  # covered pixels whose residual is within the Cauchy scale, initial pose
    inlier_fraction_after: float  # ... at the refined pose

    @property
    def inlier_fraction(self) -> float:
        """The inlier fraction at the kept pose (the refined one if accepted, else the initial)."""
        return self.inlier_fraction_after if self.accepted else self.inlier_fraction_before

    def to_dict(self) -> dict[str, object]:
        return {
            "accepted": self.accepted,
            "reason": self.reason,
            "cost_before": self.cost_before,
            "cost_after": self.cost_after,
            "rotation_change_deg": self.rotation_change_deg,
            "translation_change": self.translation_change,
            "inlier_fraction": self.inlier_fraction,
            "inlier_fraction_before": self.inlier_fraction_before,
            "inlier_fraction_after": self.inlier_fraction_after,
        }


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Rigid transform [4, 4] of a twist xi [6] = (translation part v, rotation vector w)."""
    v, w = xi[:3], xi[3:]
    theta = float(np.linalg.norm(w))
    wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-8:
        rot, left = np.eye(3) + wx, np.eye(3) + 0.5 * wx
    else:
        a, b = math.sin(theta) / theta, (1 - math.cos(theta)) / theta**2
        c = (1 - a) / theta**2
        rot = np.eye(3) + a * wx + b * wx @ wx
        left = np.eye(3) + b * wx + c * wx @ wx
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, left @ v
    return out


def se3_exp_torch(xi: Tensor) -> Tensor:
    """Differentiable twin of `se3_exp`: xi [6] float64 -> [4, 4] (first order in the translation)."""
    v, w = xi[:3], xi[3:]
    theta = torch.sqrt((w * w).sum() + 1e-24)
    zero = torch.zeros((), dtype=xi.dtype)
    wx = torch.stack(
        [torch.stack([zero, -w[2], w[1]]), torch.stack([w[2], zero, -w[0]]), torch.stack([-w[1], w[0], zero])]
    )
    eye = torch.eye(3, dtype=xi.dtype)
    rot = eye + torch.sin(theta) / theta * wx + (1 - torch.cos(theta)) / theta**2 * wx @ wx
    top = torch.cat([rot, v[:, None]], dim=1)
    return torch.cat([top, torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=xi.dtype)], dim=0)


def frustum_subset(model: GaussianModel, camera: Camera, margin: float, near: float) -> GaussianModel:
    """The Gaussians whose centres lie in front of `camera` and inside its frustum widened by `margin`."""
    with torch.no_grad():
        uv, z = camera.project(model.means.double())
        half_w, half_h = margin * camera.width / 2, margin * camera.height / 2
        inside = (
            (z > near)
            & ((uv[:, 0] - camera.width / 2).abs() < half_w)
            & ((uv[:, 1] - camera.height / 2).abs() < half_h)
        )
    return model.subset(torch.nonzero(inside).squeeze(1))


def resize(image: Tensor, width: int, height: int) -> Tensor:
    """Area-average resize of an image [H, W, C] to [height, width, C]."""
    if image.shape[0] == height and image.shape[1] == width:
        return image
    return F.interpolate(image.permute(2, 0, 1)[None], size=(height, width), mode="area")[0].permute(1, 2, 0)


def _render(model: GaussianModel, camera: Camera, raster: RasterConfig) -> tuple[np.ndarray, ...]:
    with torch.no_grad():
        out = rasterize(model, camera, config=raster)
    return out.color.double().numpy(), out.depth.double().numpy(), out.alpha.double().numpy()


def _bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Sample image [H, W, C] at pixel-index coordinates x, y [N] (inside [0, W-1] x [0, H-1])."""
    x0 = np.clip(np.floor(x).astype(np.int64), 0, image.shape[1] - 2)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, image.shape[0] - 2)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    top = image[y0, x0] * (1 - fx) + image[y0, x0 + 1] * fx
    bottom = image[y0 + 1, x0] * (1 - fx) + image[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def _cauchy(r: np.ndarray, c: float) -> np.ndarray:
    return 0.5 * c * c * np.log1p((r / c) ** 2)


def _robust_scale(r: np.ndarray, cfg: RefineConfig) -> float:
    sigma = MAD_TO_SIGMA * float(np.median(np.abs(r))) if r.size else cfg.sigma_floor
    return cfg.cauchy_scale * max(sigma, cfg.sigma_floor)


class _Warp:
    """Pixels of one render lifted to 3D with its depth; residuals of the photo warped onto them."""

    def __init__(self, color: np.ndarray, depth: np.ndarray, alpha: np.ndarray, photo: np.ndarray,
                 camera: Camera, cfg: RefineConfig) -> None:  # fmt: skip
        ys, xs = np.nonzero((alpha >= cfg.min_alpha) & (depth > 0))
        if len(ys) > cfg.max_pixels:
            gy, gx = np.gradient(color.mean(axis=2))
            strength = np.hypot(gx, gy)[ys, xs]
            keep = np.argpartition(-strength, cfg.max_pixels)[: cfg.max_pixels]
            ys, xs = ys[keep], xs[keep]
        z = depth[ys, xs]
        self.points = np.stack(
            [(xs + 0.5 - camera.cx) / camera.fx * z, (ys + 0.5 - camera.cy) / camera.fy * z, z], axis=1
        )  # [N, 3] in the render's camera frame
        self.target = color[ys, xs]  # [N, 3]
        self.photo = photo
        gy, gx = np.gradient(photo, axis=(0, 1))
        self.grad = np.concatenate([gx, gy], axis=2)  # [H, W, 6]
        self.camera = camera
        self.affine = cfg.affine_brightness

    def residuals(self, delta: np.ndarray, gain: np.ndarray, bias: np.ndarray, jacobian: bool
                  ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:  # fmt: skip
        """Residuals [N, 3] (NaN rows where the warped pixel leaves the photo), Jacobian [N, 3, P]."""
        cam = self.camera
        p = self.points @ delta[:3, :3].T + delta[:3, 3]
        z = p[:, 2]
        safe = np.where(z > 1e-9, z, 1.0)
        u = cam.fx * p[:, 0] / safe + cam.cx
        v = cam.fy * p[:, 1] / safe + cam.cy
        x, y = u - 0.5, v - 0.5
        valid = (z > 1e-9) & (x >= 0) & (x <= cam.width - 1) & (y >= 0) & (y <= cam.height - 1)
        sampled = _bilinear(self.photo, x, y)
        r = gain * sampled + bias - self.target
        r[~valid] = np.nan
        if not jacobian:
            return r, None, valid
        g = _bilinear(self.grad, x, y)
        gx, gy = g[:, :3] * gain, g[:, 3:] * gain  # [N, 3]
        du = np.stack([cam.fx / safe, np.zeros_like(z), -cam.fx * p[:, 0] / safe**2], axis=1)  # [N, 3]
        dv = np.stack([np.zeros_like(z), cam.fy / safe, -cam.fy * p[:, 1] / safe**2], axis=1)
        # d p / d twist for a left perturbation: [I | -[p]x]
        dp = np.zeros((len(p), 3, 6))
        dp[:, :, :3] = np.eye(3)
        px, py, pz = p[:, 0], p[:, 1], p[:, 2]
        dp[:, 0, 4], dp[:, 0, 5] = pz, -py
        dp[:, 1, 3], dp[:, 1, 5] = -pz, px
        dp[:, 2, 3], dp[:, 2, 4] = py, -px
        du_dxi = np.einsum("nk,nkj->nj", du, dp)  # [N, 6]
        dv_dxi = np.einsum("nk,nkj->nj", dv, dp)
        j_pose = gx[:, :, None] * du_dxi[:, None, :] + gy[:, :, None] * dv_dxi[:, None, :]  # [N, 3, 6]
        if not self.affine:
            return r, j_pose, valid
        j_aff = np.zeros((len(p), 3, 6))
        for c in range(3):
            j_aff[:, c, c] = sampled[:, c]
            j_aff[:, c, 3 + c] = 1.0
        return r, np.concatenate([j_pose, j_aff], axis=2), valid


def _solve_level(warp: _Warp, gain: np.ndarray, bias: np.ndarray, cfg: RefineConfig
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Levenberg-Marquardt on the warp: returns delta [4, 4] (render camera -> photo camera), gain, bias."""
    delta = np.eye(4)
    lam = cfg.damping
    for _ in range(cfg.iterations):
        r, jac, valid = warp.residuals(delta, gain, bias, jacobian=True)
        assert jac is not None
        rv, jv = r[valid].reshape(-1), jac[valid].reshape(-1, jac.shape[2])
        if len(rv) < jac.shape[2] * 10:
            break
        c = _robust_scale(rv, cfg)
        w = 1.0 / (1.0 + (rv / c) ** 2)
        hess = jv.T @ (jv * w[:, None])
        grad = jv.T @ (w * rv)
        improved = False
        for _attempt in range(6):
            step = -np.linalg.solve(hess + lam * np.diag(np.diag(hess)) + 1e-12 * np.eye(len(grad)), grad)
            cand = se3_exp(step[:6]) @ delta
            cg, cb = (gain + step[6:9], bias + step[9:12]) if warp.affine else (gain, bias)
            r2, _, valid2 = warp.residuals(cand, cg, cb, jacobian=False)
            both = valid & valid2
            new_cost = float(_cauchy(r2[both].reshape(-1), c).sum()) / max(both.sum() * 3, 1)
            old_cost = float(_cauchy(r[both].reshape(-1), c).sum()) / max(both.sum() * 3, 1)
            if both.sum() > 0 and new_cost <= old_cost:
                delta, gain, bias = cand, cg, cb
                lam = max(lam / 10.0, 1e-9)
                improved = True
                break
            lam *= 10.0
        if not improved or np.abs(step[:6]).max() < cfg.step_tolerance:
            break
    return delta, gain, bias


def _full_cost(model: GaussianModel, camera: Camera, photo: np.ndarray, raster: RasterConfig,
               cfg: RefineConfig, scale: float | None) -> tuple[float, float, float]:  # fmt: skip
    """Robust cost of the photo (gain/bias fitted) against the render at `camera`; (cost, c, inliers)."""
    color, _, alpha = _render(model, camera, raster)
    sel = alpha >= cfg.min_alpha
    target, obs = color[sel], photo[sel]  # [N, 3]
    if len(target) == 0:
        return math.inf, scale or cfg.sigma_floor, 0.0
    gain, bias = np.ones(3), np.zeros(3)
    for _ in range(3 if cfg.affine_brightness else 0):  # IRLS fit of gain and bias per channel
        r = gain * obs + bias - target
        c = scale or _robust_scale(r.reshape(-1), cfg)
        w = 1.0 / (1.0 + (r / c) ** 2)
        for ch in range(3):
            a = np.stack([obs[:, ch], np.ones(len(obs))], axis=1)
            sol = np.linalg.lstsq(
                a * np.sqrt(w[:, ch : ch + 1]), target[:, ch] * np.sqrt(w[:, ch]), rcond=None
            )
            gain[ch], bias[ch] = sol[0]
    r = (gain * obs + bias - target).reshape(-1)
    c = scale or _robust_scale(r, cfg)
    return float(_cauchy(r, c).mean()), c, float((np.abs(r) <= c).mean())


def refine_pose(model: GaussianModel, camera: Camera, photo: Tensor, config: RefineConfig | None = None,
                raster: RasterConfig | None = None) -> RefineResult:  # fmt: skip
    """Refine `camera`'s pose so the render of `model` matches `photo` [H, W, 3] (float, [0, 1]).

    `camera` carries the photo's intrinsics and the initial pose (e.g. from PnP), in the model's
    frame. Returns the refined pose, or the initial one with the reason it was rejected.
    """
    cfg = config or RefineConfig()
    raster = raster or RasterConfig(backend="cpu")
    if cfg.method not in ("direct", "rasterizer"):
        raise ValueError(f"unknown refinement method {cfg.method!r}: use 'direct' or 'rasterizer'")
    if tuple(photo.shape) != (camera.height, camera.width, 3):
        raise ValueError(f"photo is {tuple(photo.shape)}, camera is {camera.width}x{camera.height}")
    init = camera.cam_from_world.double().clone()
    sub = frustum_subset(model, camera, cfg.cull_margin, raster.near_plane)
    photo64 = photo.double()
    full = photo64.numpy()
    cost_before, c_full, inl_before = _full_cost(sub, camera, full, raster, cfg, None)
    if not math.isfinite(cost_before):
        return RefineResult(init, False, "the baseline renders nothing at this pose", math.inf, math.inf,
                            0.0, 0.0, 0.0, 0.0)  # fmt: skip
    if cfg.method == "direct":
        pose = _refine_direct(sub, camera, photo64, raster, cfg)
    else:
        pose = _refine_rasterizer(sub, camera, photo64, raster, cfg)
    rel = pose @ torch.linalg.inv(init)
    rot_change = math.degrees(math.acos(float(np.clip((float(torch.trace(rel[:3, :3])) - 1) / 2, -1, 1))))
    moved = float((camera.with_pose(pose).center - camera.center.double()).norm())
    with torch.no_grad():
        _, z = camera.project(sub.means.double())
    depth = float(z[z > raster.near_plane].median()) if bool((z > raster.near_plane).any()) else 1.0
    cost_after, _, inl_after = _full_cost(sub, camera.with_pose(pose), full, raster, cfg, c_full)
    reason = ""
    if rot_change > cfg.max_rotation_deg:
        reason = (
            f"refinement rotated the camera {rot_change:.2f} deg > {cfg.max_rotation_deg}; kept the PnP pose"
        )
    elif moved > cfg.max_translation_fraction * depth:
        reason = (
            f"refinement moved the camera {moved:.3g} (> {cfg.max_translation_fraction} x depth); kept PnP"
        )
    elif not cost_after <= (1.0 - cfg.min_relative_improvement) * cost_before:
        reason = (
            f"refinement did not lower the photometric cost by {cfg.min_relative_improvement:.0%} "
            f"({cost_before:.4g} -> {cost_after:.4g}); kept PnP"
        )
    accepted = not reason
    return RefineResult(pose if accepted else init, accepted, reason, cost_before, cost_after, rot_change,
                        moved, inl_before, inl_after)  # fmt: skip


def _level_camera(camera: Camera, scale: float) -> Camera:
    return camera.scaled(max(int(round(camera.width * scale)), 8), max(int(round(camera.height * scale)), 8))


def _refine_direct(model: GaussianModel, camera: Camera, photo: Tensor, raster: RasterConfig,
                   cfg: RefineConfig) -> Tensor:  # fmt: skip
    pose = camera.cam_from_world.double().numpy().copy()
    gain, bias = np.ones(3), np.zeros(3)
    for k, scale in enumerate(cfg.levels):
        cam = _level_camera(camera, scale)
        level_photo = resize(photo, cam.width, cam.height).numpy()
        renders = cfg.finest_renders if k == len(cfg.levels) - 1 else cfg.renders_per_level
        for _ in range(renders):
            color, depth, alpha = _render(model, cam.with_pose(torch.from_numpy(pose)), raster)
            warp = _Warp(color, depth, alpha, level_photo, cam, cfg)
            if len(warp.points) < 50:
                return torch.from_numpy(pose)
            delta, gain, bias = _solve_level(warp, gain, bias, cfg)
            pose = delta @ pose
    return torch.from_numpy(pose)


def _refine_rasterizer(model: GaussianModel, camera: Camera, photo: Tensor, raster: RasterConfig,
                       cfg: RefineConfig) -> Tensor:  # fmt: skip
    """Adam on a twist of the pose through the rasterizer (slow: a render and backward per step)."""
    init = camera.cam_from_world.double()
    with torch.no_grad():
        _, z = camera.project(model.means.double())
    depth = float(z[z > raster.near_plane].median())
    xi = torch.zeros(6, dtype=torch.float64, requires_grad=True)
    gain = torch.ones(3, dtype=torch.float64, requires_grad=cfg.affine_brightness)
    bias = torch.zeros(3, dtype=torch.float64, requires_grad=cfg.affine_brightness)
    # The translation is optimised in units of the scene depth, so one learning rate fits both parts.
    unit = torch.tensor([depth] * 3 + [1.0] * 3, dtype=torch.float64)
    params = [xi] + ([gain, bias] if cfg.affine_brightness else [])
    opt = torch.optim.Adam(params, lr=cfg.learning_rate)
    for scale in cfg.levels:
        cam = _level_camera(camera, scale)
        level_photo = resize(photo, cam.width, cam.height)
        for _ in range(4 * cfg.iterations):
            opt.zero_grad()
            pose = se3_exp_torch(xi * unit) @ init
            out = rasterize(model, cam.with_pose(pose), config=raster)
            sel = out.alpha.detach() >= cfg.min_alpha
            r = (gain * level_photo + bias - out.color.double())[sel].reshape(-1)
            c = _robust_scale(r.detach().numpy(), cfg)
            loss = (0.5 * c * c * torch.log1p((r / c) ** 2)).mean() / (c * c)
            loss.backward()
            opt.step()
    with torch.no_grad():
        return se3_exp_torch(xi * unit) @ init
