"""Multi-view voting and pruning on the baseline Gaussians (ALGORITHM.md sections 2 and 3).

Voting (default 'share', ours): the share of each Gaussian's blending weight that falls inside
the mask, averaged over the views that see it. The paper's variant ('blend'): for view k and
mask M_k, `S_i^k = sum_p alpha_i^k(p) T_i^k(p) M_k(p)` (traced with
the rendering kernels), normalised per view by `w_max^k = max_i S_i^k`, summed over views and
divided by `n_seen_i`, the number of views in which Gaussian i contributes to some pixel (paper
Eq. 7). The code's variant (`weighting="fraction"`) uses the fraction of a Gaussian's pixels
inside the mask, averaged over all views.

Pruning: a selected Gaussian is pruned when its centre falls outside the (slightly dilated) mask
in more than `tau` of the views that really see that centre. A view does not count when the
centre is off the image or the Gaussian is hidden behind another surface there: its blending
weight per pixel, relative to its opacity, is below `min_visibility` (little light of it reaches
the camera). The code has no such test and counts every in-bounds view. (A depth test against
the rendered expected depth was tried first: on CPU-trained baselines faint splats in front of
surfaces pull the expected depth forward, and it declared 99% of a removed object's Gaussians
hidden.)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.detect.components import dilate
from scar3d_core.render import trace
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


@dataclass(frozen=True)
class VotingConfig:
    """Multi-view voting."""

    weighting: str = "share"
    """'share' (ours): the share of a Gaussian's alpha x transmittance weight that falls inside the
    mask, averaged over the views that see it; 'blend': alpha x transmittance weights divided by
    the view's w_max, visibility-aware n_seen (paper Eq. 7); 'fraction': pixel fraction inside the
    mask averaged over all views (code). 'blend' favours large Gaussians: w_max belongs to the
    largest splat, so a small object's Gaussians score near zero (seen on trained baselines:
    the top votes went to big, faint background splats behind the surfaces)."""
    threshold: float = 0.5
    """Gaussians whose aggregated vote exceeds this are selected."""


@dataclass(frozen=True)
class PruneConfig:
    """Multi-view pruning with an occlusion test."""

    tau: float = 0.25
    """Prune when the centre is outside the mask in more than this fraction of the views seeing it."""
    min_visibility: float = 0.05
    """A Gaussian is hidden in a view when its mean transmittance-weighted footprint there,
    sum(alpha T) / (pixels x opacity), is below this (it lies behind another surface)."""
    mask_dilation: int = 2
    """Masks are dilated by this many pixels for the centre test (registration and mask edges)."""
    occlusion_test: bool = True
    """False reproduces the code: every in-bounds view counts."""


@dataclass
class ViewTrace:
    """What voting and pruning need from one view."""

    weights: Tensor  # [N] S_i^k
    total: Tensor  # [N] the same sum without the mask (the Gaussian's whole blending weight)
    pixels: Tensor  # [N] int64 pixels it contributes to
    fraction: Tensor  # [N] pixels inside the mask / pixels contributed to (0 where none)
    visible: Tensor  # [N] bool
    center_pixel: Tensor  # [N, 2] int64, -1 off-image
    center_depth: Tensor  # [N] depth of the centre
    rendered_depth: Tensor  # [N] rendered depth at the centre pixel (NaN off-image)


def trace_views(
    model: GaussianModel, cameras: list[Camera], masks: list[Tensor], raster: RasterConfig | None = None
) -> list[ViewTrace]:
    """Trace every view's change mask [H, W] bool through the model."""
    out = []
    for cam, mask in zip(cameras, masks, strict=True):
        t = trace(model, cam, torch.stack([mask.float(), torch.ones_like(mask, dtype=torch.float32)]), raster)
        npx = t.n_pixels.to(torch.float64)
        frac = torch.where(
            npx > 0, t.n_in_mask[:, 0].to(torch.float64) / npx.clamp_min(1), torch.zeros_like(npx)
        )
        out.append(ViewTrace(t.weights[:, 0].double(), t.weights[:, 1].double(), t.n_pixels, frac, t.visible,
                             t.center_pixel, t.depth.double(), t.center_depth.double()))  # fmt: skip
    return out


def aggregate_votes(traces: list[ViewTrace], config: VotingConfig) -> tuple[Tensor, Tensor]:
    """Aggregated vote [N] float64 and n_seen [N] int64."""
    n = traces[0].weights.shape[0]
    total = torch.zeros(n, dtype=torch.float64)
    seen = torch.zeros(n, dtype=torch.int64)
    for t in traces:
        seen += t.visible.to(torch.int64)
        if config.weighting == "blend":
            w_max = float(t.weights.max()) if n else 0.0
            if w_max > 0:
                total += t.weights / w_max
        elif config.weighting == "share":
            total += torch.where(
                t.total > 0, t.weights / t.total.clamp_min(1e-300), torch.zeros_like(t.total)
            )
        elif config.weighting == "fraction":
            total += t.fraction
        else:
            raise ValueError(
                f"unknown vote weighting {config.weighting!r}: use 'share', 'blend' or 'fraction'"
            )
    if config.weighting in ("blend", "share"):
        votes = torch.where(seen > 0, total / seen.clamp_min(1), torch.zeros_like(total))
    else:
        votes = total / max(len(traces), 1)
    return votes, seen


def prune(
    selected: Tensor, traces: list[ViewTrace], masks: list[Tensor], opacities: Tensor, config: PruneConfig
) -> tuple[Tensor, Tensor, Tensor]:
    """Which selected Gaussians survive pruning.

    Args:
        selected: [S] int64 indices of selected Gaussians.
        masks: per view [H, W] bool change masks (the ones voted with); opacities: [N] of the model.
    Returns:
        keep [S] bool, n_out [S] and n_valid [S] (views whose test counted).
    """
    n_out = torch.zeros(len(selected), dtype=torch.int64)
    n_valid = torch.zeros(len(selected), dtype=torch.int64)
    for t, mask in zip(traces, masks, strict=True):
        grown = dilate(mask, config.mask_dilation)
        px = t.center_pixel[selected]
        on = px[:, 0] >= 0
        if config.occlusion_test:
            per_pixel = t.total[selected] / t.pixels[selected].clamp_min(1).to(torch.float64)
            on &= t.visible[selected] & (per_pixel >= config.min_visibility * opacities[selected])
        safe = px.clamp_min(0)
        inside = grown[safe[:, 1], safe[:, 0]]
        n_valid += on.to(torch.int64)
        n_out += (on & ~inside).to(torch.int64)
    keep = n_out <= config.tau * n_valid  # never seen unoccluded: no evidence against it, kept
    return keep, n_out, n_valid
