"""Pixel refinement of the change masks: keep the pixels where the photo and the render differ.

The 2D difference compares features that are blurred over several pixels (`encoders.py`), and a
removal's footprint is drawn by Gaussians that spill over the object's outline, so a mask runs a
few pixels past the object on every side. Around a removed object the render shows the surface
it stood on there, and so does the photo: the two agree in colour. Inside the object they do not:
one shows the object, the other what is behind it. This stage keeps a mask pixel only where the
two differ in chromaticity (rgb / (r + g + b), which a shading or a shadow moves little) or
clearly in colour (the mean absolute RGB error, for an object of the surface's hue). Photos taken
under other light differ from the render everywhere, so the render's channels are first scaled to
the photo's over the pixels outside the view's masks (one gain per channel).

Measured on room0's removal, mixed and translation scenarios (`docs/detection.md`, eighteenth
session): the false pixels of the masks differ from the photo by 0.01-0.02 in chromaticity (median
per view), the right ones by 0.13-0.34. The default since then (standard suite F1 0.445 -> 0.493).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.imageops import box_mean


@dataclass(frozen=True)
class RefineConfig:
    """Which pixels of the detected masks are kept (`detect/refine.py`)."""

    enabled: bool = True
    """False: the masks as the 3D stages drew them (the default until the eighteenth session)."""
    blur: int = 1
    """Both differences are averaged over a (2 r + 1) square first (photo noise, edge aliasing)."""
    chroma: float = 0.05
    """A mask pixel stays when the L1 distance between the photo's and the render's chromaticity
    (each colour divided by the sum of its channels) exceeds this ..."""
    error: float = 0.2
    """... or when their mean absolute colour error (RGB in [0, 1]) exceeds this."""
    chroma_floor: float = 1e-3
    """Added to the channel sum before dividing: keeps the chromaticity of black pixels finite."""
    match_gain: bool = True
    """Scale each channel of the render by mean(photo) / mean(render) over the pixels outside the
    view's masks before comparing (a change of light or exposure between baseline and batch)."""
    min_gain_pixels: int = 100
    """With fewer pixels outside the masks than this the render is compared as it is."""
    hull_fill: bool = False
    """Give each change object back, per view, the pixels of its unrefined mask inside the convex
    hull of the pixels it kept: where photo and render agree inside an object (a turned or slightly
    moved object over its old place, a patch of the object in the background's colour)."""


def chromaticity(image: Tensor, floor: float) -> Tensor:
    """[H, W, 3] colours divided by the sum of their channels (+ `floor`)."""
    return image / (image.sum(-1, keepdim=True) + floor)


def channel_gain(photo: Tensor, render: Tensor, outside: Tensor, cfg: RefineConfig) -> Tensor:
    """[3] per-channel mean(photo) / mean(render) over the pixels `outside` ([H, W] bool); ones
    when `match_gain` is off or too few pixels are outside."""
    if not cfg.match_gain or int(outside.sum()) < cfg.min_gain_pixels:
        return torch.ones(3, dtype=torch.float64)
    p, r = photo.double()[outside].mean(0), render.double()[outside].mean(0)
    return p / r.clamp_min(cfg.chroma_floor)


def differing_pixels(
    photo: Tensor, render: Tensor, cfg: RefineConfig, outside: Tensor | None = None
) -> Tensor:
    """[H, W] bool: where the photo and the render ([H, W, 3] in [0, 1]) differ by `cfg`'s test;
    `outside` ([H, W] bool, the pixels no mask holds) sets the render's channel gain."""
    photo, render = photo.double(), render.double()
    if outside is not None:
        render = (render * channel_gain(photo, render, outside, cfg)).clamp(0, 1)
    chroma = (chromaticity(photo, cfg.chroma_floor) - chromaticity(render, cfg.chroma_floor)).abs().sum(-1)
    error = (photo - render).abs().mean(-1)
    return (box_mean(chroma, cfg.blur) > cfg.chroma) | (box_mean(error, cfg.blur) > cfg.error)


def differing_pixels_reference(
    photo: Tensor, render: Tensor, cfg: RefineConfig, outside: Tensor | None = None
) -> Tensor:
    """Pixel-by-pixel `differing_pixels` (the test's reference): the gain and the window sums in loops."""
    h, w, _ = photo.shape
    out = torch.zeros(h, w, dtype=torch.bool)
    p, r = photo.double(), render.double().clone()
    if outside is not None and cfg.match_gain and int(outside.sum()) >= cfg.min_gain_pixels:
        for c in range(3):
            sum_p = sum_r = 0.0
            n = 0
            for y in range(h):
                for x in range(w):
                    if outside[y, x]:
                        sum_p, sum_r, n = sum_p + float(p[y, x, c]), sum_r + float(r[y, x, c]), n + 1
            gain = (sum_p / n) / max(sum_r / n, cfg.chroma_floor)
            r[..., c] = (r[..., c] * gain).clamp(0, 1)
    for y in range(h):
        for x in range(w):
            ys = range(max(0, y - cfg.blur), min(h, y + cfg.blur + 1))
            xs = range(max(0, x - cfg.blur), min(w, x + cfg.blur + 1))
            chroma_sum = error_sum = 0.0
            for yy in ys:
                for xx in xs:
                    a, b = p[yy, xx], r[yy, xx]
                    ca, cb = a / (a.sum() + cfg.chroma_floor), b / (b.sum() + cfg.chroma_floor)
                    chroma_sum += float((ca - cb).abs().sum())
                    error_sum += float((a - b).abs().mean())
            n = len(ys) * len(xs)
            out[y, x] = chroma_sum / n > cfg.chroma or error_sum / n > cfg.error
    return out
