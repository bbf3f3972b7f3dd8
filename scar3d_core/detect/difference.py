"""2D difference (ALGORITHM.md section 1): PCA signed distance between render and photo features.

For a pair, the features of both images are pooled, centred, and their first principal
direction v is found; the paper's D(p) = (f_ren(p) - f_post(p)) . v / |v| (`projection="pca"`).
By default D is the full length of the feature difference, signed by that projection
(`projection="norm"`), so a change orthogonal to v is not lost. D is computed at the feature
resolution and the scalar map upsampled. Two
directional masks follow:
M1 = D > eps1 and M2 = D < eps2. The sign of v is arbitrary; which mask holds additions is
decided later (section 4), per change region.

Thresholds are chosen automatically, per view: the spread of D over a view is estimated
robustly (MAD around the median, so changed pixels barely move it) and eps = median +- k x
spread, but never closer to the median than `min_threshold` (in feature units): a view without
change has a small spread, and the floor keeps its render noise out of the masks; nor closer than
`peak_fraction` of the view's strongest difference, which keeps a strong change's blurred edge out. The code's
single PCA direction fitted over all views of the batch is available as `pca="batch"`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
from torch import Tensor

MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class DifferenceConfig:
    """Signed-distance differencing and its automatic thresholds."""

    pca: str = "pair"
    """'pair': one PCA direction per render/photo pair (paper); 'batch': one over all views (code)."""
    projection: str = "norm"
    """'norm' (default): the length of the difference, signed by its projection on the features'
    first principal direction; 'pca': the projection itself (the paper). A change orthogonal to the
    direction -- a purple ball on a grey shelf in a scene that varies mostly in brightness -- is
    invisible to the projection. Full method on the standard suite (2026-12-17, with
    `peak_fraction` 0.3): 'norm' F1 0.413 / IoU 0.328, 'pca' 0.369 / 0.279 (docs/detection.md)."""
    k_sigma: float = 4.0
    """Thresholds lie this many robust standard deviations of D from its median."""
    min_threshold: float = 0.06
    """... and at least this far from it (feature units; the default encoder's are colour units)."""
    peak_fraction: float = 0.3
    """... and at least this fraction of the view's peak |D - median| (its `peak_quantile`): a floor
    that follows the change's own strength, so a strong change's blurred edge stays out (0: off).
    Needed by 'norm': with exact renders the spread is 0 and the fixed floor alone let the length
    of a strong change's blurred edge into the mask (toy scenes: mask F1 0.44-0.53 without, 0.83-0.85
    with)."""
    peak_quantile: float = 0.999
    """The quantile of |D - median| taken as the view's peak (robust to a few extreme pixels)."""
    smooth_sigma: float = 0.0
    """Gaussian blur (feature pixels) of D before thresholding (0: none)."""
    min_area_fraction: float = 0.0005
    """Connected mask components smaller than this fraction of the image are dropped."""
    hysteresis: float = 0.0
    """Hysteresis thresholding (0: off): a mask also takes the pixels past this fraction of its
    threshold's distance from the median that are connected to a pixel past the threshold itself,
    so a change found in part grows over the rest of it without new components being added."""
    novelty_radius: int = 12
    """Colour novelty (ours; 0: off): a photo pixel whose colour the render shows nowhere within this
    many pixels of it also joins the change masks. A blurred render of a textured surface still holds
    the surface's colours near every pixel; an inserted object brings colours it holds nowhere near.
    Oracle per-view F1 on room0_insert1 (1500-iteration baseline): 0.34 at 12 px against 0.04 for the
    feature difference; suite F1 0.422 -> 0.470 with controls unchanged (docs/detection.md)."""
    novelty_sigma: float = 0.5
    """Gaussian blur (image pixels) of the photo before the novelty search: its sharp texture
    extremes, which the render blurs away, are not novel colours."""
    novelty_scale: int = 1
    """The novelty search runs on the images shrunk by this factor (box average), its radius shrunk
    alike, and the map is enlarged back (1: full size, as measured)."""
    novelty_k_sigma: float = 4.0
    """A pixel is novel this many robust standard deviations of the view's novelty above its median ..."""
    novelty_min: float = 0.2
    """... and at least this far from the render's nearest colour (RGB distance, colours in [0, 1])."""
    render_novelty: bool = True
    """Also add the render's novel pixels to the change masks: a render pixel whose colour the photo
    shows nowhere within `novelty_radius` of it (the same map with render and photo swapped, thresholded
    by the same rule). The removal twin of the above: a removed object leaves its colours in the render
    only. Needs `novelty_radius`. On by default since the seventeenth session (docs/detection.md)."""


def principal_direction(features: Tensor) -> Tensor:
    """First principal direction [d] of feature vectors [P, d] (unit length)."""
    centred = features - features.mean(0, keepdim=True)
    cov = centred.T @ centred / max(len(features) - 1, 1)
    _, vectors = torch.linalg.eigh(cov.double())
    return vectors[:, -1].to(features.dtype)


def signed_distance(
    f_ren: Tensor, f_post: Tensor, direction: Tensor | None = None, projection: str = "pca"
) -> Tensor:
    """D = (f_ren - f_post) . v at the feature resolution.

    Args:
        f_ren, f_post: [h, w, d] features of the render and of the photo.
        direction: [d] a given PCA direction (the batch variant); None fits one on this pair.
    Returns:
        [h, w] signed distance.
    """
    assert f_ren.shape == f_post.shape, f"feature maps differ: {tuple(f_ren.shape)} vs {tuple(f_post.shape)}"
    d = f_ren.shape[-1]
    v = (
        direction
        if direction is not None
        else principal_direction(torch.cat([f_ren.reshape(-1, d), f_post.reshape(-1, d)]))
    )
    diff = f_ren - f_post
    along = diff @ (v / v.norm())
    if projection == "pca":
        return along
    if projection == "norm":
        return torch.where(along >= 0, 1.0, -1.0) * diff.norm(dim=-1)
    raise ValueError(f"unknown projection {projection!r}: use 'pca' or 'norm'")


def thresholds(dist: Tensor, config: DifferenceConfig) -> tuple[float, float]:
    """(eps1, eps2) for a signed-distance map [h, w]: eps1 >= median >= eps2."""
    med = float(dist.median())
    deviation = (dist - med).abs()
    spread = MAD_TO_SIGMA * float(deviation.median())
    half = max(config.k_sigma * spread, config.min_threshold)
    if config.peak_fraction > 0:
        half = max(
            half,
            config.peak_fraction * float(torch.quantile(deviation.flatten().double(), config.peak_quantile)),
        )
    return med + half, med - half


def upsample(dist: Tensor, height: int, width: int) -> Tensor:
    """Bilinear resize of a map [h, w] to [height, width]."""
    return F.interpolate(dist[None, None], size=(height, width), mode="bilinear", align_corners=False)[0, 0]


def directional_masks(
    dist: Tensor, height: int, width: int, config: DifferenceConfig
) -> tuple[Tensor, Tensor]:
    """M1 = D > eps1 and M2 = D < eps2 at the image size, small components removed. Both [H, W] bool."""
    if config.smooth_sigma > 0:
        from scar3d_core.imageops import gaussian_blur

        dist = gaussian_blur(dist[None], config.smooth_sigma)[0]
    eps1, eps2 = thresholds(dist, config)
    full = upsample(dist, height, width)
    min_area = int(config.min_area_fraction * height * width)
    m1, m2 = remove_small(full > eps1, min_area), remove_small(full < eps2, min_area)
    if config.hysteresis > 0:
        med = float(dist.median())
        low1, low2 = med + config.hysteresis * (eps1 - med), med - config.hysteresis * (med - eps2)
        m1, m2 = grow_into(m1, full > low1), grow_into(m2, full < low2)
    return m1, m2


def grow_into(seeds: Tensor, allowed: Tensor) -> Tensor:
    """The 8-connected components of `allowed` [H, W] bool that hold a pixel of `seeds` [H, W] bool
    (the seeds themselves included). -> [H, W] bool."""
    from scar3d_core.detect.components import label

    if not bool(seeds.any()):
        return seeds
    labels, count = label(allowed | seeds)
    keep = torch.zeros(count + 1, dtype=torch.bool)
    keep[labels[seeds]] = True
    keep[0] = False
    return keep[labels]


def novelty_map(render: Tensor, photo: Tensor, radius: int, sigma: float, scale: int = 1) -> Tensor:
    """N(p) = min over |d| <= radius of |photo_s(p) - render(p + d)|: how far the (blurred) photo's
    colour at p is from every colour the render shows within `radius` pixels (a disc), edges
    replicated. With `scale` > 1 both images are box-averaged by that factor first, the disc's
    radius divided by it, and the map enlarged back (bilinear). render, photo: [H, W, 3]. -> [H, W]."""
    from scar3d_core.imageops import gaussian_blur

    h, w, _ = photo.shape
    target = photo.permute(2, 0, 1).float()
    if sigma > 0:
        target = gaussian_blur(target, sigma)
    source = render.permute(2, 0, 1).float()
    if scale > 1:
        target = F.avg_pool2d(target[None], scale, ceil_mode=True)[0]
        source = F.avg_pool2d(source[None], scale, ceil_mode=True)[0]
        radius = max(1, round(radius / scale))
    _, sh, sw = target.shape
    padded = F.pad(source[None], (radius, radius, radius, radius), mode="replicate")[0]
    best = torch.full((sh, sw), float("inf"))
    diff = torch.empty_like(target)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if dy * dy + dx * dx > radius * radius:
                continue
            torch.sub(
                target, padded[:, radius + dy : radius + dy + sh, radius + dx : radius + dx + sw], out=diff
            )
            torch.minimum(best, diff.square_().sum(0), out=best)
    best = best.sqrt()
    return upsample(best, h, w) if scale > 1 else best


def novelty_mask(render: Tensor, photo: Tensor, config: DifferenceConfig) -> Tensor:
    """Pixels of the photo [H, W, 3] whose colour the render [H, W, 3] shows nowhere near
    (`novelty_radius`), thresholded per view like D (one-sided); all False when off. -> [H, W] bool."""
    h, w, _ = photo.shape
    if config.novelty_radius <= 0:
        return torch.zeros(h, w, dtype=torch.bool)
    novelty = novelty_map(render, photo, config.novelty_radius, config.novelty_sigma, config.novelty_scale)
    return novel_pixels(novelty, config)


def novel_pixels(novelty: Tensor, config: DifferenceConfig) -> Tensor:
    """The novelty map [H, W] thresholded per view like D (one-sided: `novelty_k_sigma`,
    `novelty_min`, D's peak floor), small components removed. -> [H, W] bool."""
    h, w = novelty.shape
    rule = replace(config, k_sigma=config.novelty_k_sigma, min_threshold=config.novelty_min)
    eps, _ = thresholds(novelty, rule)
    mask = remove_small(novelty > eps, int(config.min_area_fraction * h * w))
    if config.hysteresis > 0:
        med = float(novelty.median())
        mask = grow_into(mask, novelty > med + config.hysteresis * (eps - med))
    return mask


def remove_small(mask: Tensor, min_area: int) -> Tensor:
    """Drop 8-connected components of a bool mask [H, W] with fewer than `min_area` pixels."""
    if min_area <= 1 or not bool(mask.any()):
        return mask
    from scar3d_core.detect.components import label

    labels, count = label(mask)
    sizes = torch.bincount(labels.reshape(-1), minlength=count + 1)
    keep = sizes >= min_area
    keep[0] = False
    return keep[labels]


def baseline_mask(render: Tensor, photo: Tensor, kind: str, config: DifferenceConfig) -> Tensor:
    """The paper's comparison rows: 'pixel' (mean absolute colour difference) or 'ssim' (1 - SSIM map)
    between render and photo [H, W, 3], thresholded one-sided with the same automatic rule. -> [H, W] bool."""
    if kind == "pixel":
        diff = (render - photo).abs().mean(-1)
    elif kind == "ssim":
        from scar3d_core.eval.metrics import ssim_map

        diff = 1.0 - ssim_map(render, photo)
    else:
        raise ValueError(f"unknown baseline difference {kind!r}: use 'pixel' or 'ssim'")
    eps1, _ = thresholds(diff, config)
    h, w = diff.shape
    return remove_small(diff > eps1, int(config.min_area_fraction * h * w))
