"""The two pluggable models of change detection: a feature encoder and an image segmenter.

Defaults that need no weights live in `encoders.py` and `validate.py` (`ColorRegionSegmenter`);
EfficientSAM through user-supplied ONNX files in `sam_onnx.py`; ImageNet EfficientNet-Lite0 in
`efficientnet.py`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from torch import Tensor


@runtime_checkable
class FeatureEncoder(Protocol):
    """Dense image features for the signed-distance difference (ALGORITHM.md section 1)."""

    name: str

    def encode(self, image: Tensor) -> Tensor:
        """Features of an RGB image.

        Args:
            image: [H, W, 3] float32 in [0, 1].
        Returns:
            [h, w, d] float32 feature map covering the whole image (any h, w; the caller
            resamples it bilinearly to the image size).
        """
        ...


@dataclass
class Segment:
    """One mask proposed by a segmenter."""

    mask: Tensor  # [H, W] bool
    score: float  # the model's predicted IoU (1.0 when the segmenter has no such estimate)
    stability: float  # IoU of the mask thresholded at logit +1 and -1 (1.0 when not applicable)


@runtime_checkable
class Segmenter(Protocol):
    """Point-prompted image segmentation (ALGORITHM.md section 5)."""

    name: str

    def segment(self, image: Tensor, points: Tensor) -> list[Segment]:
        """Masks for positive point prompts, each point prompted on its own.

        Args:
            image: [H, W, 3] float32 in [0, 1].
            points: [P, 2] float (x, y) pixel coordinates (COLMAP convention: pixel centres at +0.5).
        Returns:
            Masks at the image's size, any number per point (e.g. a multimask output's candidates).
        """
        ...
