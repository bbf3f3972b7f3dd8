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

Only Gaussians that two post views see are judged, and a pixel must also differ itself (its
residual at least `pixel_gate x c`); mask parts under `min_area` of the image are dropped. These
three keep no-change batches empty: without them room0's control batch had 5.4% of its pixels
masked. Measured on the standard suite (docs/detection.md, docs/results.md): the full method's
mean F1 0.28 -> 0.38 with it, for about 4 s more per 8-view batch; on by default.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.detect.components import label
from scar3d_core.detect.difference import MAD_TO_SIGMA, upsample
from scar3d_core.render import render_values, trace
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


@dataclass(frozen=True)
class ResidualVoteConfig:
    """Residual voting: masks from per-Gaussian residuals scored against the baseline's own."""

    enabled: bool = True
    """Join these masks to the 2D difference's (needs the baseline's photos)."""
    baseline_views: int = 3
    """Baseline photos nearest to each post view whose residuals give the expected one."""
    min_views: int = 2
    """Judge only the Gaussians that at least this many post views see: a change is in the
    residual of every view that sees it, one view's error need not be."""
    judged_in_baseline: bool = False
    """Judge only the Gaussians that one of those baseline photos sees too: elsewhere the expected
    residual is unknown, not 0."""
    references: int = 0
    """Baseline photos warped into each post view (`detect/reference.py`); the post residual is
    then per pixel the smallest over the render and the warped photos (0: the render only). Where
    the render of a novel view is poor but the photos agree, the photos explain the difference."""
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
    """... and the baseline is this opaque there ..."""
    pixel_gate: float = 2.0
    """... and the post view's own residual there is at least this many times the constant `c`
    (0: no gate). A big splat voted for the changed edge it straddles renders far past that edge;
    the gate keeps the mask to where the photo does differ."""
    min_area: float = 0.002
    """Connected parts of a view's mask smaller than this fraction of the image are dropped."""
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


def residual_constant(expected: Tensor, config: ResidualVoteConfig) -> float:
    """c: the median of the expected residuals [N] that are > 0, at least `min_residual`."""
    positive = expected[expected > 0]
    return max(float(positive.median()) if len(positive) else 0.0, config.min_residual)


def residual_scores(post: Tensor, expected: Tensor, config: ResidualVoteConfig) -> Tensor:
    """Score [N] = post [N] / (expected [N] + c), c = `residual_constant(expected)`."""
    return post / (expected + residual_constant(expected, config))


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
    raster: RasterConfig | None = None, residuals: list[Tensor] | None = None, constant: float = 0.0,
) -> list[Tensor]:  # fmt: skip
    """Per camera [H, W] bool: where the changed Gaussians ([N] bool) render `share` of the alpha.

    With `residuals` (per camera [H, W]) and `config.pixel_gate` > 0, only where the residual is at
    least `pixel_gate x constant`."""
    out = []
    for k, cam in enumerate(cameras):
        if not bool(changed.any()):
            out.append(torch.zeros(cam.height, cam.width, dtype=torch.bool))
            continue
        part, alpha = render_values(model, cam, changed.to(model.dtype)[:, None], raster)
        mask = part[..., 0] >= config.share * alpha.clamp_min(config.min_weight)
        mask &= alpha >= config.min_alpha
        if residuals is not None and config.pixel_gate > 0:
            mask &= residuals[k] >= config.pixel_gate * constant
        if config.min_area > 0 and bool(mask.any()):
            labels, _ = label(mask)
            sizes = torch.bincount(labels.flatten())
            big = sizes >= config.min_area * mask.numel()
            big[0] = False
            mask = big[labels]
        out.append(mask)
    return out
