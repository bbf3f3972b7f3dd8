"""A full re-fit of a site's 3DGS from all its current photos, for a chain of local updates that
has drifted.

A long-lived site's photos were taken at different versions: the baseline's dense walk shows the
scene before any change, each folded batch (`sfm/fold.py`) the scene at its own version. A photo
is stale where a later change happened: a re-fit leaves out of the loss, in each photo, the
screen rectangle of every change object (its 3D box, grown by a margin) of a later version.
Everything else of every photo is current and is fitted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor

from scar3d_core.scene.camera import Camera
from scar3d_core.train.baseline import TrainConfig

NEAR_DEPTH = 1e-3
"""Box corners behind the camera are moved to this depth before projecting (a box the camera sits
next to covers most of the image, as it should)."""


@dataclass(frozen=True)
class Change:
    """A change object of the site's history."""

    version: int  # the version whose update found it
    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]


@dataclass(frozen=True)
class RefitConfig:
    """Re-fitting a site's 3DGS from all its current photos."""

    train: TrainConfig = field(default_factory=TrainConfig)
    """The optimisation (as for a baseline: from the registration model's points)."""
    box_margin: float = 0.15
    """A change's box is grown by this fraction of its size before masking it out of older photos."""
    min_current_fraction: float = 0.05
    """A photo with less of its image current than this is left out of the fit."""


def box_rectangle(camera: Camera, box_min: Tensor, box_max: Tensor) -> tuple[int, int, int, int] | None:
    """Pixel rectangle (x0, y0, x1, y1), end-exclusive and clipped, covering a box [3], [3] seen by
    `camera`; None when it is off the image or wholly behind the camera."""
    corners = torch.cartesian_prod(*[torch.stack([lo, hi]) for lo, hi in zip(box_min, box_max, strict=True)])
    pose = camera.cam_from_world.double()
    p_cam = corners.double() @ pose[:3, :3].T + pose[:3, 3]  # [8, 3]
    if bool((p_cam[:, 2] <= 0).all()):
        return None
    z = p_cam[:, 2].clamp_min(NEAR_DEPTH)
    u = camera.fx * p_cam[:, 0] / z + camera.cx
    v = camera.fy * p_cam[:, 1] / z + camera.cy
    x0, x1 = int(u.min().floor().clamp(0, camera.width)), int(u.max().ceil().clamp(0, camera.width))
    y0, y1 = int(v.min().floor().clamp(0, camera.height)), int(v.max().ceil().clamp(0, camera.height))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def current_masks(cameras: Sequence[Camera], taken_at: Sequence[int], changes: Sequence[Change],
                  margin: float) -> list[Tensor]:  # fmt: skip
    """Per photo [H, W] bool: the pixels no later change touched.

    Args:
        cameras: the photos' cameras.
        taken_at: the version each photo shows (0 for the baseline's walk).
        changes: the site's change objects with the version that found them.
        margin: fraction of a box's size it is grown by.
    """
    masks = []
    for camera, version in zip(cameras, taken_at, strict=True):
        mask = torch.ones(camera.height, camera.width, dtype=torch.bool)
        for change in changes:
            if change.version <= version:
                continue
            lo, hi = torch.tensor(change.box_min).double(), torch.tensor(change.box_max).double()
            pad = margin * (hi - lo)
            rect = box_rectangle(camera, lo - pad, hi + pad)
            if rect is not None:
                x0, y0, x1, y1 = rect
                mask[y0:y1, x0:x1] = False
        masks.append(mask)
    return masks
