"""The renderer's public entry points: `rasterize` (differentiable) and `trace` (voting weights)."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.errors import BackendUnavailableError
from scar3d_core.render import _cpu
from scar3d_core.render.config import RasterConfig
from scar3d_core.render.projection import project_gaussians
from scar3d_core.render.sh import sh_to_rgb
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


@dataclass
class RenderOutput:
    """One rendered view."""

    color: Tensor  # [H, W, 3]
    depth: Tensor  # [H, W] expected camera-space depth (accumulated depth / alpha; 0 where empty)
    alpha: Tensor  # [H, W] accumulated opacity, 1 - final transmittance
    radii: Tensor  # [N] int32 screen radius in pixels, 0 = culled
    visible: Tensor  # [N] bool, contributed to at least one pixel
    means2d: Tensor  # [N, 2] projected centres; call .retain_grad() before backward for densification
    median_depth: Tensor | None = None  # [H, W] depth where transmittance crosses 0.5 (CPU backend; 0: never)


@dataclass
class TraceOutput:
    """Per-Gaussian statistics of one view for multi-view voting (ALGORITHM.md section 2)."""

    weights: Tensor  # [N] or [N, K]: sum over pixels of alpha * T * mask
    n_pixels: Tensor  # [N] int64: pixels the Gaussian contributes to
    n_in_mask: Tensor  # [N] or [N, K] int64: of those, pixels inside the mask (> 0.5)
    visible: Tensor  # [N] bool: contributes to at least one pixel
    depth: Tensor  # [N] camera-space depth of the centre
    center_pixel: Tensor  # [N, 2] int64 (x, y) of the pixel the centre projects to; -1 if off-image or culled
    center_depth: Tensor  # [N] rendered expected depth at center_pixel; NaN where center_pixel is -1
    render: RenderOutput  # the view rendered with the same kernels


def _resolve_backend(model: GaussianModel, config: RasterConfig) -> str:
    if config.backend not in ("auto", "cpu", "gsplat"):
        raise ValueError(f"unknown render backend {config.backend!r}: use 'auto', 'cpu' or 'gsplat'")
    has_gsplat = importlib.util.find_spec("gsplat") is not None
    if config.backend == "gsplat" or (config.backend == "auto" and model.device.type == "cuda"):
        if model.device.type != "cuda" or not has_gsplat:
            raise BackendUnavailableError(
                "the gsplat backend needs the model on a CUDA device and gsplat installed "
                "(pip install 'scar3d[cuda]'); use backend='cpu' or move the model to the CPU"
            )
        return "gsplat"
    if model.device.type != "cpu":
        raise BackendUnavailableError(f"the CPU backend needs the model on the CPU, it is on {model.device}")
    return "cpu"


def rasterize(
    model: GaussianModel,
    camera: Camera,
    background: Tensor | None = None,  # [3], default black
    config: RasterConfig | None = None,
) -> RenderOutput:
    """Render `model` from `camera`, differentiably in every Gaussian parameter and the pose.

    Semantics of the reference 3DGS rasterizer (EWA splatting with a low-pass of
    `config.eps2d`, 16x16 tiles, depth-sorted front-to-back alpha compositing, alpha skipped
    below 1/255 and clamped at 0.99, early stop at transmittance 1e-4, SH colour seen from the
    camera centre). Tile culling uses the exact opacity-aware radius, so no contribution above
    `alpha_min` is ever dropped (the reference's 3-sigma cut drops a few).
    """
    config = config or RasterConfig()
    if _resolve_backend(model, config) == "gsplat":
        from scar3d_core.render import _gsplat

        return _gsplat.rasterize_gsplat(model, camera, background, config)
    dtype = model.dtype
    bg = torch.zeros(3, dtype=dtype) if background is None else background.to(dtype)
    assert bg.shape == (3,), f"background must be [3], got {tuple(bg.shape)}"
    opacities = model.opacities
    proj = project_gaussians(model.means, model.quats, model.log_scales, opacities, camera, config)
    center = camera.center.to(dtype)
    rgb = sh_to_rgb(model.sh, model.means, center)
    features = torch.cat([rgb, proj.depths[:, None]], dim=1)
    acc, trans, visible, median = _cpu.composite(
        proj, opacities, features, camera.width, camera.height, config, median_ch=3
    )
    out = _finish(acc, trans, visible, proj.radii, proj.means2d, bg, config)
    out.median_depth = median
    return out


def _finish(
    acc: Tensor,
    trans: Tensor,
    visible: Tensor,
    radii: Tensor,
    means2d: Tensor,
    bg: Tensor,
    config: RasterConfig,
) -> RenderOutput:
    alpha = 1.0 - trans
    covered = alpha > config.depth_alpha_eps
    depth = torch.where(covered, acc[..., 3] / torch.where(covered, alpha, torch.ones_like(alpha)), 0.0)
    color = acc[..., :3] + trans[..., None] * bg
    return RenderOutput(color, depth, alpha, torch.ceil(radii).to(torch.int32), visible, means2d)


@torch.no_grad()
def trace(
    model: GaussianModel,
    camera: Camera,
    mask: Tensor,  # [H, W] or [K, H, W], bool or float in [0, 1]
    config: RasterConfig | None = None,
) -> TraceOutput:
    """The forward-only pass of multi-view voting: per-Gaussian blending weight inside a mask.

    For every Gaussian i: `S_i = sum_p alpha_i(p) T_i(p) M(p)` over the pixels it contributes to,
    with the same kernels and thresholds as `rasterize` (so for a full mask, sum_i S_i equals
    the rendered alpha summed over the image). Runs on the CPU kernels whatever the backend.
    """
    config = config or RasterConfig()
    model = model.to("cpu")
    single = mask.ndim == 2
    masks = (mask[None] if single else mask).to(dtype=model.dtype, device="cpu")
    assert masks.shape[1:] == (camera.height, camera.width), (
        f"mask must be [H, W] = [{camera.height}, {camera.width}] or [K, H, W], got {tuple(mask.shape)}"
    )
    opacities = model.opacities
    proj = project_gaussians(model.means, model.quats, model.log_scales, opacities, camera, config)
    rgb = sh_to_rgb(model.sh, model.means, camera.center.to(model.dtype))
    features = torch.cat([rgb, proj.depths[:, None]], dim=1)
    out = _cpu.composite_traced(proj, opacities, features, masks, camera.width, camera.height, config)
    weights, n_pixels, n_in = out["weights"], out["n_pixels"], out["n_in_mask"]
    black = torch.zeros(3, dtype=model.dtype)
    render = _finish(out["acc"], out["trans"], n_pixels > 0, proj.radii, proj.means2d, black, config)

    px = torch.floor(proj.means2d).to(torch.int64)
    on_image = (
        proj.valid
        & (px[:, 0] >= 0)
        & (px[:, 0] < camera.width)
        & (px[:, 1] >= 0)
        & (px[:, 1] < camera.height)
    )
    center_pixel = torch.where(on_image[:, None], px, torch.full_like(px, -1))
    safe = center_pixel.clamp_min(0)
    center_depth = render.depth[safe[:, 1], safe[:, 0]]
    center_depth = torch.where(on_image, center_depth, torch.full_like(center_depth, float("nan")))
    if single:
        weights, n_in = weights[:, 0], n_in[:, 0]
    return TraceOutput(
        weights, n_pixels, n_in, render.visible, proj.depths, center_pixel, center_depth, render
    )


@torch.no_grad()
def render_values(
    model: GaussianModel, camera: Camera, values: Tensor, config: RasterConfig | None = None
) -> tuple[Tensor, Tensor]:
    """Alpha-composite arbitrary per-Gaussian values instead of colours (CPU kernels).

    Args:
        values: [N, C] one row per Gaussian (e.g. 1 for selected Gaussians, 0 for the others:
            the result is then the selected Gaussians' share of each pixel, occlusion included).
    Returns:
        image [H, W, C] (sum of alpha * T * value per pixel) and alpha [H, W].
    """
    config = config or RasterConfig()
    model = model.to("cpu")
    assert values.shape[0] == len(model), (
        f"values must be [N, C] with N = {len(model)}, got {tuple(values.shape)}"
    )
    opacities = model.opacities
    proj = project_gaussians(model.means, model.quats, model.log_scales, opacities, camera, config)
    acc, trans, _, _ = _cpu.composite(
        proj, opacities, values.to(model.dtype), camera.width, camera.height, config
    )
    return acc, 1.0 - trans
