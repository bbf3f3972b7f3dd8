"""Removal regions filled in 3D: every baseline Gaussian inside a removal's upright box joins it.

The 2D difference of a turned object holds only the slivers its silhouette uncovers or covers:
inside the silhouette the photo shows the same object in the same colours. Voting selects the
baseline Gaussians of those slivers and pruning keeps them, so the removal's footprint is a ring of
pieces around the object. Yet the slivers of a turned object reach its extremities -- its corners
stick out -- so the box of the kept Gaussians spans nearly all of it. Filling the box gives the
removal the whole old object, whose footprint is the old silhouette the ground truth marks, and the
update then fits the turned object from the photos instead of keeping the old one.

The box is upright: its vertical axis is the batch's mean camera up (photos are taken upright), its
horizontal axes the principal directions of the kept centres' horizontal spread. Its bottom slice
(`base_fraction` of its height) stays out: the surface the object stood on.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.scene.camera import Camera


@dataclass(frozen=True)
class RemovalFillConfig:
    """Filling removal regions with the baseline Gaussians inside their upright box (`fill.py`)."""

    enabled: bool = False
    """Fill every removal region (after its direction is decided, before its masks are drawn)."""
    quantile: float = 0.02
    """The box spans these quantiles of the region's kept centres (and 1 minus it) per axis."""
    base_fraction: float = 0.1
    """Centres in the bottom slice of the box, this share of its height, stay out (the support)."""
    max_growth: float = 10.0
    """A region that the box would grow to more than this many times its kept Gaussians is left as
    it is: its box holds more than one object (a wall, a shelf's boards)."""
    min_kept: int = 10
    """Regions with fewer kept Gaussians are left as they are (too few to span an object)."""
    refill: bool = True
    """After the pixel refinement (`refine.py`), a filled removal gets back the pixels of its
    unrefined mask inside the convex hull of those it kept: where the turned object now stands
    over its old place, photo and render agree in colour and the refinement cut them."""


def up_direction(cameras: list[Camera]) -> Tensor:
    """The world's up [3] float64 as the batch sees it: the mean of the cameras' up axes (OpenCV's
    -y), unit length."""
    assert cameras, "up_direction needs at least one camera"
    ups = torch.stack([-c.rotation.to(torch.float64)[1] for c in cameras])
    mean = ups.mean(0)
    return mean / mean.norm().clamp_min(1e-12)


def upright_frame(points: Tensor, up: Tensor) -> Tensor:
    """Rows [3, 3] float64: two horizontal axes (the principal directions of `points` [P, 3]
    projected on the plane normal to `up` [3]) and `up` itself, an orthonormal basis."""
    up = up.to(torch.float64) / up.to(torch.float64).norm().clamp_min(1e-12)
    seed = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    if abs(float(seed @ up)) > 0.9:
        seed = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    a = seed - (seed @ up) * up
    a = a / a.norm()
    b = torch.linalg.cross(up, a)
    flat = points.to(torch.float64) @ torch.stack([a, b]).T  # [P, 2]
    if len(flat) > 1:
        centred = flat - flat.mean(0)
        _, vectors = torch.linalg.eigh(centred.T @ centred)
        major = vectors[:, -1]
        a, b = major[0] * a + major[1] * b, -major[1] * a + major[0] * b
    return torch.stack([a, b, up])


def fill_removal(means: Tensor, kept: Tensor, up: Tensor, config: RemovalFillConfig) -> Tensor:
    """The region's kept Gaussians and every Gaussian whose centre lies in their upright box above
    its bottom slice (or `kept` unchanged, see `RemovalFillConfig`).

    Args:
        means: [N, 3] Gaussian centres; kept: [K] int64 indices; up: [3] the world's up.
    Returns:
        [K'] int64 sorted indices, K' >= K.
    """
    if len(kept) < config.min_kept:
        return kept
    frame = upright_frame(means[kept], up)
    coords = means.detach().to(torch.float64) @ frame.T  # [N, 3]
    own = coords[kept]
    lo = torch.quantile(own, config.quantile, dim=0)
    hi = torch.quantile(own, 1 - config.quantile, dim=0)
    lo[2] = lo[2] + config.base_fraction * (hi[2] - lo[2])
    inside = ((coords >= lo) & (coords <= hi)).all(1)
    inside[kept] = True
    if int(inside.sum()) > config.max_growth * len(kept):
        return kept
    return torch.nonzero(inside).squeeze(1)


def fill_removal_reference(means: Tensor, kept: Tensor, up: Tensor, config: RemovalFillConfig) -> Tensor:
    """`fill_removal` one Gaussian at a time (the tests' reference)."""
    if len(kept) < config.min_kept:
        return kept
    frame = upright_frame(means[kept], up)
    own = [[float(frame[j] @ means[i].double()) for j in range(3)] for i in kept.tolist()]
    columns = torch.tensor(own, dtype=torch.float64)
    lo = [float(torch.quantile(columns[:, j], config.quantile)) for j in range(3)]
    hi = [float(torch.quantile(columns[:, j], 1 - config.quantile)) for j in range(3)]
    lo[2] += config.base_fraction * (hi[2] - lo[2])
    members = set(kept.tolist())
    for i in range(len(means)):
        c = [float(frame[j] @ means[i].double()) for j in range(3)]
        if all(lo[j] <= c[j] <= hi[j] for j in range(3)):
            members.add(i)
    if len(members) > config.max_growth * len(kept):
        return kept
    return torch.tensor(sorted(members), dtype=torch.int64)
