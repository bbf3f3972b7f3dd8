"""Residual voting (ours): a change mask from per-Gaussian residuals, against the baseline's own.

The 2D difference thresholds each view on its own, and on CPU-trained baselines a view's render
differs from its photo almost as much on badly fitted texture as at a changed object. Two facts
separate them in 3D. A changed object's Gaussians are in the residual of every post view that
sees them; and a badly fitted surface is in the residual of the baseline's own photos too, while
a surface that was fitted well and then changed is not.

So, for every Gaussian i, its residual share over a set of views is the mean over the views that
see it of `sum_p w_i(p) R(p) / sum_p w_i(p)`, with `w_i(p)` its alpha x transmittance weight and
`R` the length of the feature difference between render and photo (traced with the rendering
kernels, `render.trace`). With `p_i` over the post views and `t_i` over the baseline photos
nearest to them, the score is `s_i = p_i / (t_i + c)`, with `c` the median of `t` (or
`min_residual`, if larger). The Gaussians whose score lies more than `k_sigma` robust standard
deviations above the median over the Gaussians the batch sees, and above `min_score`, are
changed; a pixel of a post view joins the mask where they render at least `share` of its alpha.

Measured on room0's five standard scenarios (7-minute baseline, docs/detection.md): the best
per-view F1 over all thresholds of the rendered score is 0.51, against 0.37-0.41 for per-pixel
scores; as masks joined to the 2D difference's, the full method's F1 went from 0.23 to 0.34
(4-6 s more per 8-view batch). Off by default: see docs/detection.md for why.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.detect.difference import MAD_TO_SIGMA, upsample
from scar3d_core.render import render_values, trace
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


@dataclass(frozen=True)
class ResidualVoteConfig:
    """Residual voting: masks from per-Gaussian residuals scored against the baseline's own."""

    enabled: bool = False
    """Join these masks to the 2D difference's (needs the baseline's photos)."""
    baseline_views: int = 3
    """Baseline photos nearest to each post view whose residuals give the expected one."""
    k_sigma: float = 5.0
    """Changed Gaussians score this many robust standard deviations above the median score of the
    Gaussians the batch sees ..."""
    min_score: float = 2.0
    """... and at least this (the post residual at least this many times the expected one)."""
    min_residual: float = 0.02
    """Floor of the constant added to the expected residual (feature units): where the baseline
    fits its photos exactly, a small post residual must not divide by ~0."""
    share: float = 0.3
    """A pixel joins the mask where the changed Gaussians render at least this share of its alpha ..."""
    min_alpha: float = 0.5
    """... and the baseline is this opaque there."""
    min_weight: float = 1e-8
    """A Gaussian contributes to a view when its summed blending weight there exceeds this ..."""
    min_visibility: float = 0.05
    """... and it counts there when it is not hidden: sum(alpha T) / (pixels x opacity) at least
    this (as pruning's occlusion test). A splat behind a removed object is seen only through the
    changed pixels, so all of its little weight lies in the residual."""


def residual_map(f_ren: Tensor, f_photo: Tensor, height: int, width: int) -> Tensor:
    """[height, width] length of the feature difference of render and photo ([h, w, d] each)."""
    return upsample((f_ren - f_photo).norm(dim=-1), height, width).clamp_min(0)


def residual_shares(
    model: GaussianModel, cameras: list[Camera], residuals: list[Tensor], config: ResidualVoteConfig,
    raster: RasterConfig | None = None,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Per-Gaussian mean residual share over views.

    Args:
        cameras: the views; residuals: per view [H, W] float >= 0 (the view's image size).
    Returns:
        mean [N] float64 (0 where no view sees the Gaussian) and seen [N] int64 (views in which it
        is visible, `min_visibility`).
    """
    total = torch.zeros(len(model), dtype=torch.float64)
    seen = torch.zeros(len(model), dtype=torch.int64)
    for cam, residual in zip(cameras, residuals, strict=True):
        traced = trace(model, cam, torch.stack([residual.float(), torch.ones_like(residual).float()]), raster)
        inside, whole = traced.weights[:, 0].double(), traced.weights[:, 1].double()
        footprint = traced.n_pixels.double().clamp_min(1) * model.opacities.detach().double()
        ok = (whole > config.min_weight) & (whole >= config.min_visibility * footprint)
        total += torch.where(ok, inside / whole.clamp_min(config.min_weight), torch.zeros_like(inside))
        seen += ok.to(torch.int64)
    return torch.where(seen > 0, total / seen.clamp_min(1), torch.zeros_like(total)), seen


def residual_scores(post: Tensor, expected: Tensor, config: ResidualVoteConfig) -> Tensor:
    """Score [N] = post [N] / (expected [N] + c): c the median of the expected residuals seen (> 0)."""
    positive = expected[expected > 0]
    c = max(float(positive.median()) if len(positive) else 0.0, config.min_residual)
    return post / (expected + c)


def changed_gaussians(scores: Tensor, seen: Tensor, config: ResidualVoteConfig) -> Tensor:
    """[N] bool: scores [N] above the automatic threshold among the Gaussians seen ([N] int64 > 0)."""
    visible = seen > 0
    if not bool(visible.any()):
        return torch.zeros_like(visible)
    s = scores[visible]
    med = float(s.median())
    spread = MAD_TO_SIGMA * float((s - med).abs().median())
    threshold = max(med + config.k_sigma * spread, config.min_score)
    return visible & (scores > threshold)


def residual_masks(
    model: GaussianModel, cameras: list[Camera], changed: Tensor, config: ResidualVoteConfig,
    raster: RasterConfig | None = None,
) -> list[Tensor]:  # fmt: skip
    """Per camera [H, W] bool: where the changed Gaussians ([N] bool) render `share` of the alpha."""
    out = []
    for cam in cameras:
        if not bool(changed.any()):
            out.append(torch.zeros(cam.height, cam.width, dtype=torch.bool))
            continue
        part, alpha = render_values(model, cam, changed.to(model.dtype)[:, None], raster)
        out.append(
            (part[..., 0] >= config.share * alpha.clamp_min(config.min_weight)) & (alpha >= config.min_alpha)
        )
    return out
