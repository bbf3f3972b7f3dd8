"""What a removed object's Gaussians also drew around it, and must be drawn again after the removal.

A trained 3DGS object is not a clean solid: its Gaussians spill over its outline, and the
Gaussians of the floor and wall around it were fitted together with that spill. Deleting the
object's Gaussians therefore also changes the pixels around its outline, in every view of the
site and not only in the batch's. Measured on the chain benchmark (step 9, a flat L-block
translated): deleting only the Gaussians inside the object's true box moved the unchanged pixels
of the test views from 46.4 to 39.3 dB against version 1's render; 82% of that error sat on
pixels where the removed Gaussians rendered less than half of the alpha.

So the update reads, in the post views and in the baseline views that see the removed Gaussians
best (the *anchors*), the removal's footprint: the *ring*, the pixels where the removed Gaussians
render a part of the alpha, and the *object*, the pixels where they render most of it. New
Gaussians are then fitted so the ring looks as the baseline rendered it before the removal, and
the object pixels of the anchors are left free (what lay behind the object is unknown there: it
comes from the post photos).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.render import rasterize, render_values
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


@dataclass(frozen=True)
class FootprintConfig:
    """Keeping what a removed object's Gaussians drew around it (`update/footprint.py`)."""

    enabled: bool = True
    """False: removed Gaussians are deleted and only the change masks are fitted (the paper)."""
    anchor_views: int = 6
    """Baseline views in which the update must also reproduce the baseline's render around a
    removed object: the views into which most of the removed Gaussians' centres project (0: the
    post views only, the paper's behaviour)."""
    min_share: float = 0.02
    """A pixel is in a removal's footprint where the removed Gaussians render at least this share
    of its alpha ..."""
    object_share: float = 0.2
    """... and is the removed object itself, not its ring, where they render at least this share
    (its fringe and its shadow changed too: replayed chain steps 9 and 13 updated their changed
    test pixels by +2.35 / +0.10 dB at 0.5, +2.68 / +0.23 dB at 0.2, +3.22 / +0.31 dB without the
    footprint; the untouched pixels by -0.02 / -0.10, -0.02 / -0.12 and -0.12 / -0.27 dB)."""


@dataclass
class Footprint:
    """A removal's footprint in one view."""

    camera: Camera
    before: Tensor  # [H, W, 3] the baseline's render with the removed Gaussians
    ring: Tensor  # [H, W] bool: pixels the removed Gaussians draw a part of
    object: Tensor  # [H, W] bool: pixels they draw most of


def footprint(
    model: GaussianModel,
    camera: Camera,
    removed: Tensor,
    cfg: FootprintConfig,
    raster: RasterConfig | None = None,
    before: Tensor | None = None,
) -> Footprint:
    """The footprint of the Gaussians `removed` ([N] bool over `model`) in `camera`; `before`
    [H, W, 3] is `model`'s render there when the caller has it (None: rendered here)."""
    with torch.no_grad():
        share, alpha = render_values(model.detach(), camera, removed.to(model.dtype)[:, None], raster)
        if before is None:
            before = rasterize(model.detach(), camera, config=raster).color.clamp(0, 1)
    part = torch.where(alpha > 0, share[..., 0] / alpha.clamp_min(1e-12), torch.zeros_like(alpha))
    obj = part >= cfg.object_share
    return Footprint(camera, before, (part >= cfg.min_share) & ~obj, obj)


def anchor_cameras(model: GaussianModel, removed: Tensor, cameras: list[Camera], count: int) -> list[Camera]:
    """Up to `count` of `cameras` into which most centres of the Gaussians `removed` ([R] int64)
    project (in front of the camera, inside the image); cameras that see none are never chosen."""
    if count <= 0 or len(removed) == 0 or not cameras:
        return []
    points = model.means.detach()[removed].double()
    seen = []
    for cam in cameras:
        uv, z = cam.project(points)
        u, v = uv[:, 0], uv[:, 1]
        inside = (z > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        seen.append(int(inside.sum()))
    order = sorted(range(len(cameras)), key=lambda i: (-seen[i], i))
    return [cameras[i] for i in order[:count] if seen[i] > 0]
