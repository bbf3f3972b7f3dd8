"""Segmentation validation (ALGORITHM.md section 5): snap each mask component to an image segment.

For every connected component of a view's addition and removal masks, a grid of points inside it
prompts the segmenter (additions on the photo, removals on the baseline render); proposals are
filtered like the authors' code (predicted IoU, stability, minimum area, box non-maximum
suppression) and the proposal with the highest IoU with the component replaces it when that IoU
reaches `min_iou`; otherwise the component stays as it is.

`ColorRegionSegmenter` is the weight-free default: a flood fill from the prompt over pixels whose
smoothed colour stays within a tolerance of the seed's, bounded to a window around the component.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from scar3d_core.detect.components import label
from scar3d_core.detect.interfaces import Segment, Segmenter
from scar3d_core.imageops import gaussian_blur


@dataclass(frozen=True)
class ValidateConfig:
    """Segmentation validation."""

    points_per_side: int = 4
    """Prompt grid per component (points x points over its box; those inside it are used)."""
    min_score: float = 0.7
    """Proposals with a lower predicted IoU are dropped."""
    min_stability: float = 0.9
    """... or a lower stability."""
    min_area: int = 100
    """... or fewer pixels."""
    nms_iou: float = 0.7
    """Box non-maximum suppression among proposals."""
    min_iou: float = 0.3
    """A proposal replaces a component only if it overlaps it at least this much (IoU)."""


def _box(mask: Tensor) -> tuple[int, int, int, int]:
    ys, xs = torch.nonzero(mask, as_tuple=True)
    return int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())


def _box_iou(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> float:
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]) + 1)
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]) + 1)
    inter = ix * iy
    area = (a[2] - a[0] + 1) * (a[3] - a[1] + 1) + (b[2] - b[0] + 1) * (b[3] - b[1] + 1) - inter
    return inter / area if area else 0.0


def filter_segments(segments: list[Segment], cfg: ValidateConfig) -> list[Segment]:
    """Drop weak, unstable and small proposals; box NMS by score."""
    good = [s for s in segments if s.score >= cfg.min_score and s.stability >= cfg.min_stability
            and int(s.mask.sum()) >= cfg.min_area]  # fmt: skip
    good.sort(key=lambda s: -s.score)
    kept: list[Segment] = []
    boxes: list[tuple[int, int, int, int]] = []
    for s in good:
        b = _box(s.mask)
        if all(_box_iou(b, k) < cfg.nms_iou for k in boxes):
            kept.append(s)
            boxes.append(b)
    return kept


def grid_points(component: Tensor, per_side: int) -> Tensor:
    """Points [P, 2] (x, y; pixel centres) of a per_side^2 grid over the component's box, inside it."""
    x0, y0, x1, y1 = _box(component)
    xs = torch.linspace(x0, x1, per_side + 2)[1:-1].round().long()
    ys = torch.linspace(y0, y1, per_side + 2)[1:-1].round().long()
    pts = [(int(x), int(y)) for y in ys for x in xs if bool(component[y, x])]
    if not pts:  # a thin component: its first pixel
        ys_, xs_ = torch.nonzero(component, as_tuple=True)
        pts = [(int(xs_[0]), int(ys_[0]))]
    return torch.tensor(pts, dtype=torch.float64) + 0.5


def snap(mask: Tensor, image: Tensor, segmenter: Segmenter, cfg: ValidateConfig) -> Tensor:
    """Replace every component of `mask` [H, W] bool by its best segment of `image` [H, W, 3]."""
    labels, count = label(mask)
    out = torch.zeros_like(mask)
    for c in range(1, count + 1):
        comp = labels == c
        proposals = filter_segments(segmenter.segment(image, grid_points(comp, cfg.points_per_side)), cfg)
        best, best_iou = None, cfg.min_iou
        for s in proposals:
            inter = int((s.mask & comp).sum())
            iou = inter / int((s.mask | comp).sum())
            if iou >= best_iou:
                best, best_iou = s.mask, iou
        out |= best if best is not None else comp
    return out


def validate(views: list, photos: list[Tensor], segmenter: Segmenter, cfg: ValidateConfig) -> None:  # type: ignore[type-arg]
    """Snap every view's masks in place: additions on the photo, removals on the baseline render."""
    for view, photo in zip(views, photos, strict=True):
        view.removal = snap(view.removal, view.render, segmenter, cfg)
        view.addition = snap(view.addition, photo, segmenter, cfg) & ~view.removal


@dataclass(frozen=True)
class ColorRegionConfig:
    """The weight-free flood-fill segmenter."""

    tolerance: float = 0.15
    """Largest colour distance (RGB, [0, 1]) from the seed's smoothed colour."""
    smooth_sigma: float = 0.0
    """Gaussian blur (pixels) before comparing colours (0: none; a blur erodes the fill by its
    width at every edge)."""
    max_fraction: float = 0.25
    """A fill larger than this share of the image leaked into the background and is dropped."""


class ColorRegionSegmenter:
    """Flood fill of similar colour from each prompt point (no weights)."""

    name = "color-region"

    def __init__(self, config: ColorRegionConfig | None = None) -> None:
        self.config = config or ColorRegionConfig()

    def segment(self, image: Tensor, points: Tensor) -> list[Segment]:
        """image [H, W, 3], points [P, 2] (x, y) -> one Segment per point (score and stability 1)."""
        cfg = self.config
        chw = image.permute(2, 0, 1).double()
        smooth = (
            (gaussian_blur(chw, cfg.smooth_sigma) if cfg.smooth_sigma > 0 else chw).permute(1, 2, 0).numpy()
        )
        h, w = smooth.shape[:2]
        out = []
        for x, y in points.tolist():
            sx, sy = min(max(int(x), 0), w - 1), min(max(int(y), 0), h - 1)
            seed = smooth[sy, sx]
            close = np.linalg.norm(smooth - seed, axis=2) <= cfg.tolerance
            filled = _fill(close, sx, sy)
            if filled.mean() <= cfg.max_fraction:
                out.append(Segment(torch.from_numpy(filled), 1.0, 1.0))
        return out


def _fill(allowed: np.ndarray, x: int, y: int) -> np.ndarray:
    """The connected part of `allowed` [H, W] bool that contains (x, y)."""
    if not allowed[y, x]:
        return np.zeros_like(allowed)
    labels, _ = label(torch.from_numpy(allowed))
    return (labels == labels[y, x]).numpy()


SEGMENTERS = ("none", "color-region", "efficientsam-onnx")


def make_segmenter(name: str, encoder_model: str | None = None, decoder_model: str | None = None,
                   color_region: ColorRegionConfig | None = None) -> Segmenter | None:  # fmt: skip
    """A segmenter by name: 'none' (no validation: None), 'color-region' (no weights) or
    'efficientsam-onnx' (needs the EfficientSAM encoder and decoder ONNX files)."""
    if name == "none":
        return None
    if name == "color-region":
        return ColorRegionSegmenter(color_region)
    if name == "efficientsam-onnx":
        if not encoder_model or not decoder_model:
            raise ValueError(
                "the efficientsam-onnx segmenter needs the EfficientSAM encoder ONNX file (encoder_model) "
                "and its decoder ONNX file (segmenter_model)"
            )
        from scar3d_core.detect.sam_onnx import EfficientSamOnnxSegmenter

        return EfficientSamOnnxSegmenter(encoder_model, decoder_model)
    raise ValueError(f"unknown segmenter {name!r}: use one of {', '.join(SEGMENTERS)}")
