"""Change regions: clusters of selected Gaussians, their retention rate and direction (ALGORITHM.md 4).

Selected Gaussians are grouped by 3D proximity (26-connected occupied voxels of a grid whose cell
is `voxel_fraction` of the median viewing depth). The retention rate of a region is the share
of its Gaussians that survive pruning. Voting runs on the baseline, so a region whose masks lie
on real pre-change surfaces keeps its Gaussians (high retention: an object that was there and is
gone, a **removal**), while the weights of an **addition** bleed onto the background behind the
new object, which other views see outside their masks (low retention). One batch can hold both.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

ADDITION, REMOVAL = "addition", "removal"


@dataclass(frozen=True)
class RegionConfig:
    """Clustering selected Gaussians into change regions, and their direction."""

    voxel_fraction: float = 0.03
    """Cluster cell size as a fraction of the median viewing depth of the selected Gaussians."""
    min_gaussians: int = 10
    """Regions with fewer selected Gaussians are noise and dropped."""
    retention_threshold: float = 0.5
    """Retention at or above this makes a region a removal; below, an addition."""


@dataclass
class Region:
    """One change region."""

    id: int
    label: str  # "addition" or "removal"
    members: Tensor  # [M] int64 Gaussian indices (all selected ones in the region)
    kept: Tensor  # [K] int64 those surviving pruning
    retention: float
    box_min: list[float]
    box_max: list[float]


def cluster(points: Tensor, cell: float) -> Tensor:
    """Connected components of points [P, 3] over 26-connected occupied voxels: labels [P] int64 from 0."""
    if len(points) == 0:
        return torch.zeros(0, dtype=torch.int64)
    keys = torch.floor(points.double() / cell).to(torch.int64).numpy()
    voxels, inverse = np.unique(keys, axis=0, return_inverse=True)
    index = {tuple(v): i for i, v in enumerate(voxels.tolist())}
    comp = np.full(len(voxels), -1, np.int64)
    offsets = [
        (a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)
    ]
    count = 0
    for start in range(len(voxels)):
        if comp[start] >= 0:
            continue
        comp[start] = count
        queue = deque([start])
        while queue:
            v = voxels[queue.popleft()]
            for o in offsets:
                j = index.get((v[0] + o[0], v[1] + o[1], v[2] + o[2]))
                if j is not None and comp[j] < 0:
                    comp[j] = count
                    queue.append(j)
        count += 1
    return torch.from_numpy(comp[inverse.reshape(-1)])


def make_regions(
    means: Tensor, selected: Tensor, keep: Tensor, depth_scale: float, config: RegionConfig
) -> list[Region]:
    """Regions of the selected Gaussians.

    Args:
        means: [N, 3] Gaussian centres; selected: [S] int64 indices; keep: [S] bool (survived pruning).
        depth_scale: typical viewing depth (sets the voxel size).
    """
    labels = cluster(means[selected], config.voxel_fraction * depth_scale)
    regions: list[Region] = []
    for r in range(int(labels.max()) + 1 if len(labels) else 0):
        inside = labels == r
        members = selected[inside]
        if len(members) < config.min_gaussians:
            continue
        kept = members[keep[inside]]
        retention = len(kept) / len(members)
        pts = means[kept if len(kept) else members].double()
        lo = torch.quantile(pts, 0.02, dim=0) if len(pts) > 1 else pts.min(0).values
        hi = torch.quantile(pts, 0.98, dim=0) if len(pts) > 1 else pts.max(0).values
        label = REMOVAL if retention >= config.retention_threshold else ADDITION
        regions.append(Region(len(regions), label, members, kept, retention, lo.tolist(), hi.tolist()))
    return regions
