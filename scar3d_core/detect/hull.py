"""Multi-view consistency along viewing rays: a visual hull search for added objects.

An added object has no Gaussians in the baseline, so voting on the baseline sees it only through
the background behind it, which a different part of the background in every view. What the views
do share is the object itself: along the ray of one of its pixels there is a depth whose point
falls inside the change masks of the other views that see it. `hull_search` finds that depth
among candidates between `near` x and 1 x a reference depth (the surface around the change);
detection accepts a 2D component as an addition when its points are consistent in other views
and stand in front of that surface, and the scene update seeds new Gaussians there.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.scene.camera import Camera


@dataclass(frozen=True)
class HullConfig:
    """The depth search along rays."""

    depths: int = 32
    """Candidate depths per ray, between `near` and 1 times the reference depth."""
    near: float = 0.3
    """Nearest candidate, as a fraction of the reference depth."""
    grow_px: int = 2
    """Pixels the other views' change masks are grown by before the search (detection's hull
    additions): each view's mask may hold a different part of the object, and a candidate point
    on the rim of one falls just outside another (standard suite, one build: F1 0.382 with 0,
    0.404 with 2; the control batches stay empty; docs/detection.md)."""
    occlusion: bool = True
    """Where the other views' baseline depths are given, a candidate point behind a view's
    baseline surface (deeper than its depth there by more than `occlusion_margin` of it) is hidden
    in that view: it counts neither as seen nor as a miss. Without it, a view in which furniture
    stands in front of the added object counts as one that should have masked it: room2_translate1's
    moved box, masked in 3 of the 4 views that see it, was dropped (the other 4 views have its
    place in frame, hidden behind nearer surfaces, and each counted as a miss). Nineteenth
    session, one build, same registrations: standard suite F1 0.500 -> 0.528, IoU 0.418 -> 0.446,
    room2_translate1 0.469 -> 0.805; the control batches stay empty (docs/detection.md)."""
    occlusion_margin: float = 0.05
    """... as a fraction of the view's baseline depth at the point's pixel."""
    prior_views: float = 0.0
    """Views added to every candidate's count of views that see it when the depth is picked: the
    depth with the most `hits / (seen + prior_views)` wins; the share reported is the raw one,
    at the depth picked. With 0 (the raw share) a depth that a single other view sees and masks
    ties with one that five views see and mask. 1 was tried (thirtieth session, one build, same
    registrations; docs/detection.md): it moves the pick to better-seen depths, where more
    pixels pass detection's `hull_support`, false ones too: room2_remove2 gains a false
    addition (F1 0.929 -> 0.861) and room0_insert1 loses 0.036; no scenario gains."""


def hull_search(camera: Camera, points: Tensor, others: list[tuple[Camera, Tensor]], config: HullConfig,
                depths: list[Tensor] | None = None) -> tuple[Tensor, Tensor, Tensor]:  # fmt: skip
    """For rays from `camera` through points [P, 3] (at the reference depth), the most consistent depth.

    Args:
        others: (camera, mask [H, W] bool) of the other views.
        depths: per other view its baseline depth [H, W] (0: no surface), read with
            `config.occlusion`: a point behind that surface is hidden there.
    Returns:
        best [P, 3] points (the middle of the best-scoring candidates), score [P] (share of the
        other views that see the best point and have it inside their mask) and seen [P] (how many
        other views see it).
    """
    centre = camera.center.to(points.dtype)
    scales = torch.linspace(config.near, 1.0, config.depths, dtype=points.dtype)
    candidates = centre + (points - centre)[:, None, :] * scales[None, :, None]  # [P, D, 3]
    hits = torch.zeros(candidates.shape[:2], dtype=points.dtype)
    seen = torch.zeros_like(hits)
    for k, (cam, mask) in enumerate(others):
        uv, z = cam.project(candidates.reshape(-1, 3))
        u, v = uv[:, 0].floor().long(), uv[:, 1].floor().long()
        inside = (z > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        if config.occlusion and depths is not None:
            surface = torch.zeros_like(z)
            surface[inside] = depths[k][v[inside], u[inside]].to(z.dtype)
            inside &= (surface <= 0) | (z <= surface * (1 + config.occlusion_margin))
        inside_mask = torch.zeros_like(inside)
        inside_mask[inside] = mask[v[inside], u[inside]]
        hits += inside_mask.reshape(hits.shape).to(hits.dtype)
        seen += inside.reshape(hits.shape).to(hits.dtype)
    middle = pick_depth(hits, seen, config.prior_views)
    rows = torch.arange(len(points))
    hit, saw = hits[rows, middle], seen[rows, middle]
    score = hit / saw.clamp_min(1)  # a candidate no view sees has no hits either
    return candidates[rows, middle], score, saw


def pick_depth(hits: Tensor, seen: Tensor, prior_views: float) -> Tensor:
    """Per ray the candidate index [P] with the most `hits / (seen + prior_views)`, from hits and
    seen [P, D] (other views that see each candidate and have it inside their mask / see it); of
    tied candidates the middle one (the lower median of their indices)."""
    score = hits / (seen + prior_views).clamp_min(1)  # hits <= seen: 0 where no view sees it
    top = score.max(1, keepdim=True).values
    best = score >= top - 1e-9  # [P, D]
    idx = torch.arange(hits.shape[1], dtype=hits.dtype).expand_as(best)
    return torch.where(best, idx, torch.nan).nanmedian(1).values.long()
