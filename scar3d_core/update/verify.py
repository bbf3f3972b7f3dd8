"""Photometric evidence for a scene update: change only what the batch photos show has changed.

Detection finds changes in feature space, and some of its mask pixels are pixels the baseline
already renders as the photo shows them: a false object, or the margin of an oversized mask
around a real one. Updating those pixels costs the scene: the baseline's Gaussians there came
from the dense baseline photos, the update's from a handful of batch views, and from any other
viewpoint the re-fit is worse. On the chain benchmark that is where the unchanged regions drift.

So before the update each view's change mask is cut down to its evidence: the pixels where the
baseline render and the photo disagree by clearly more than they do on a ring just outside the
mask's component (the ring carries the local level of render error: texture, blur, lighting).
The update seeds, fits and selects new Gaussians in the evidence only, and a Gaussian that
detection selected for removal is deleted only when most of its blending weight in the views
falls on evidence (`removal_vote`): an object the photos show still standing stays, and
the Gaussians no view sees (its inside) follow the vote of their 3D cluster (`hidden`). Where the
removal Gaussians draw most of a pixel, the pixel is evidence only if deleting them brings the
render closer to the photo (`explain`): where the baseline renders a view poorly (a viewpoint its
photos never came near), the photo disagrees with the render everywhere, and a removal detected
there would delete surfaces that still stand (chain step 17: a third of each photo masked).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from scar3d_core.detect.components import dilate, erode, label, ring
from scar3d_core.detect.regions import cluster
from scar3d_core.imageops import box_mean
from scar3d_core.render import rasterize, render_values, trace
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


@dataclass(frozen=True)
class VerifyConfig:
    """Which of the detected change pixels the update may change (`update/verify.py`)."""

    enabled: bool = True
    """False: the update changes every pixel of the detected masks (the paper's behaviour)."""
    blur: int = 1
    """The per-pixel colour error is averaged over a (2 r + 1) square first (photo noise)."""
    contrast: float = 1.5
    """A mask pixel is evidence when its error exceeds this times the mean error on the ring
    around its mask component ..."""
    min_error: float = 0.03
    """... and this mean absolute colour error (RGB in [0, 1]; what a clean render of an
    unchanged surface reaches)."""
    ring_width: int = 6
    """Width in pixels of that ring (pixels of other change components excluded)."""
    close: int = 2
    """The evidence is closed (dilated, then eroded) by this radius, filling the gaps where a new
    surface happens to match the old colour ..."""
    grow: int = 2
    """... then dilated by this radius (edges of the change) and cut back to the mask."""
    min_pixels: int = 20
    """Evidence components smaller than this are dropped (isolated noisy pixels)."""
    explain: bool = True
    """Where the removal Gaussians draw at least `explain_share` of a pixel, the pixel stays
    evidence only if the render without them is closer to the photo than the render with them:
    the photo must show what they hid, not just disagree with a render that is poor there."""
    explain_share: float = 0.5
    """See `explain`."""
    removal_vote: float = 0.5
    """A Gaussian selected for removal is deleted when at least this share of its blending weight
    on the detected masks (summed over the views) falls on evidence."""
    hidden: str = "region"
    """A removal Gaussian with no weight on the masks (hidden in every view: the inside or the
    back of an object) follows "region": the vote of the visible removal Gaussians near it (the
    3D cluster it belongs to, their weights summed), so a removal the photos refute is kept
    whole; or "detection": detection's decision (deleted). A cluster no view sees is deleted."""
    region_fraction: float = 0.03
    """Removal Gaussians closer than this fraction of their median viewing depth (voxels,
    26-connected, as detection's regions) form one cluster for `hidden`."""


@dataclass
class Evidence:
    """What verification kept of a batch's change masks."""

    masks: list[Tensor]  # per view [H, W] bool: the change pixels the update may change
    removed: Tensor  # [R'] int64: the removal Gaussians the evidence supports
    masked_pixels: int  # change pixels before verification, all views
    kept_pixels: int  # ... and after
    kept_removals: int  # removal Gaussians kept in the scene (not supported)
    renders: list[Tensor | None] = field(default_factory=list)  # per view [H, W, 3] render, None: none


def evidence_mask(render: Tensor, photo: Tensor, change: Tensor, cfg: VerifyConfig) -> Tensor:
    """The evidence [H, W] bool inside a change mask [H, W] bool, from the baseline render and the
    photo ([H, W, 3] in [0, 1])."""
    err = _error(render, photo, cfg)
    labels, count = label(change)
    strong = torch.zeros_like(change)
    for c in range(1, count + 1):
        comp = labels == c
        around = err[ring(comp, cfg.ring_width) & ~change]
        level = float(around.mean()) if len(around) else 0.0
        strong |= comp & (err > max(cfg.contrast * level, cfg.min_error))
    closed = erode(dilate(strong, cfg.close), cfg.close) & change
    pieces, n = label(closed)
    if n:
        sizes = torch.bincount(pieces.flatten(), minlength=n + 1)
        closed &= sizes[pieces] >= cfg.min_pixels
    return dilate(closed, cfg.grow) & change


def _error(render: Tensor, photo: Tensor, cfg: VerifyConfig) -> Tensor:
    """[H, W] mean absolute colour error of a render against the photo ([H, W, 3]), box-blurred."""
    return box_mean((render.double() - photo.double()).abs().mean(-1), cfg.blur)


def verify(
    model: GaussianModel,
    cameras: list[Camera],
    photos: list[Tensor],
    changes: list[Tensor],
    removed: Tensor,
    cfg: VerifyConfig,
    raster: RasterConfig | None = None,
) -> Evidence:
    """The evidence of every view and the removal Gaussians it supports.

    Args:
        model: the baseline G_pre (N Gaussians).
        cameras, photos: the post views ([H, W, 3] in [0, 1]).
        changes: per view [H, W] bool, the detected change masks.
        removed: [R] int64 indices into `model` that detection selected for removal.
    """
    total = sum(int(c.sum()) for c in changes)
    if not cfg.enabled:
        return Evidence(list(changes), removed, total, total, 0)
    masks: list[Tensor] = []
    renders: list[Tensor | None] = []
    gone = torch.zeros(len(model), dtype=torch.bool)
    gone[removed] = True
    without = model.subset(torch.nonzero(~gone).squeeze(1)) if cfg.explain and len(removed) else None
    for cam, photo, change in zip(cameras, photos, changes, strict=True):
        if not bool(change.any()):
            masks.append(change)
            renders.append(None)
            continue
        with torch.no_grad():
            render = rasterize(model, cam, config=raster).color.clamp(0, 1)
        renders.append(render)
        mask = evidence_mask(render, photo, change, cfg)
        if without is not None:
            share, alpha = render_values(model, cam, gone.to(model.dtype)[:, None], raster)
            theirs = share[..., 0] >= cfg.explain_share * alpha.clamp_min(1e-12)
            with torch.no_grad():
                revealed = rasterize(without, cam, config=raster).color.clamp(0, 1)
            mask &= ~(theirs & (_error(revealed, photo, cfg) >= _error(render, photo, cfg)))
        masks.append(mask)
    kept = removed
    if len(removed):
        on = torch.zeros(len(model), 2, dtype=torch.float64)  # weight on evidence, on the masks
        for cam, mask, change in zip(cameras, masks, changes, strict=True):
            if bool(change.any()):
                on += trace(model, cam, torch.stack([mask, change]).float(), raster).weights.double()
        ev, det = on[removed, 0], on[removed, 1]
        delete = ev >= cfg.removal_vote * det
        unseen = det <= 0
        if cfg.hidden == "region":
            if bool(unseen.any()):  # clustering costs a pass over every removal Gaussian
                delete[unseen] = _cluster_votes(model, cameras, removed, ev, det, cfg)[unseen]
        elif cfg.hidden == "detection":
            delete[unseen] = True
        else:
            raise ValueError(f"unknown VerifyConfig.hidden {cfg.hidden!r}: use 'region' or 'detection'")
        kept = removed[delete]
    kept_pixels = sum(int(m.sum()) for m in masks)
    return Evidence(masks, kept, total, kept_pixels, len(removed) - len(kept), renders)


def _cluster_votes(
    model: GaussianModel,
    cameras: list[Camera],
    removed: Tensor,
    ev: Tensor,
    det: Tensor,
    cfg: VerifyConfig,
) -> Tensor:
    """[R] bool: whether the 3D cluster of each removal Gaussian votes for deletion, from the
    members' weights on evidence `ev` [R] and on the masks `det` [R] (a cluster with no weight:
    True)."""
    means = model.means.detach()[removed].double()
    depths = [z[z > 0] for z in (cam.project(means)[1] for cam in cameras)]
    pooled = torch.cat(depths) if depths else torch.zeros(0, dtype=torch.float64)
    scale = float(pooled.median()) if len(pooled) else 1.0
    groups = cluster(means, cfg.region_fraction * scale)
    count = int(groups.max()) + 1 if len(groups) else 0
    ev_sum = torch.zeros(count, dtype=torch.float64).index_add_(0, groups, ev)
    det_sum = torch.zeros(count, dtype=torch.float64).index_add_(0, groups, det)
    return ((det_sum <= 0) | (ev_sum >= cfg.removal_vote * det_sum))[groups]
