"""The CUDA backend: a thin adapter over gsplat's `rasterization` (pip install 'scar3d[cuda]').

Differences from the CPU kernels, from gsplat's own semantics: screen radii are 3 sigma rather
than opacity-aware, the per-splat alpha clamp is gsplat's, and `visible` is "radius > 0" (gsplat
does not report which Gaussians touched a pixel).
"""

from __future__ import annotations

import torch
from torch import Tensor

from scar3d_core.render.config import TILE_SIZE, RasterConfig
from scar3d_core.render.rasterize import RenderOutput
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


def rasterize_gsplat(
    model: GaussianModel, camera: Camera, background: Tensor | None, config: RasterConfig
) -> RenderOutput:
    """Same contract as `scar3d_core.render.rasterize`, on CUDA."""
    from gsplat import rasterization

    device, dtype = model.device, model.dtype
    viewmat = camera.cam_from_world.to(device=device, dtype=dtype)[None]  # [1, 4, 4]
    ks = camera.intrinsics().to(device=device, dtype=dtype)[None]  # [1, 3, 3]
    colors, alphas, meta = rasterization(
        means=model.means,
        quats=model.quats,
        scales=model.scales,
        opacities=model.opacities,
        colors=model.sh,
        viewmats=viewmat,
        Ks=ks,
        width=camera.width,
        height=camera.height,
        near_plane=config.near_plane,
        eps2d=config.eps2d,
        sh_degree=model.sh_degree,
        packed=False,
        tile_size=TILE_SIZE,
        render_mode="RGB+ED",
    )
    rgb, depth, alpha = colors[0, ..., :3], colors[0, ..., 3], alphas[0, ..., 0]
    if background is not None:
        rgb = rgb + (1.0 - alpha)[..., None] * background.to(device=device, dtype=dtype)
    radii = meta["radii"][0]
    if radii.ndim == 2:  # gsplat >= 1.5 reports (x, y) radii
        radii = radii.max(dim=-1).values
    depth = torch.where(alpha > config.depth_alpha_eps, depth, torch.zeros_like(depth))
    return RenderOutput(rgb, depth, alpha, radii.to(torch.int32), radii > 0, meta["means2d"][0])
