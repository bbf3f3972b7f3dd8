"""The weight-free feature encoder and the registry that builds encoders by name.

`LocalStatsEncoder` describes each pixel by local colour (and optionally texture) statistics at a
few scales: opponent colour (intensity and two chroma axes) and the local intensity spread, each
after a Gaussian blur of sigma 1 and 2 feature pixels, on a map at 1/2 of the image size (1/4
until the thirty-second session: `LocalStatsConfig.stride`). On the generated rooms colour alone at
sigma 1, 2 gave the best 2D F1 (0.35 over six scenarios, against 0.26 with the spread channel and
sigma 4 added, 0.09-0.25 with EfficientNet-Lite0 stages). Blurred
statistics are what a 3DGS render reproduces well (its fine detail is softer than a photo's,
floaters are small), while an object that appears or disappears changes them strongly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from scar3d_core.detect.interfaces import FeatureEncoder
from scar3d_core.imageops import gaussian_blur

SQRT2, SQRT6 = math.sqrt(2.0), math.sqrt(6.0)


@dataclass(frozen=True)
class LocalStatsConfig:
    """The weight-free encoder."""

    stride: int = 2
    """Features are computed on the image area-averaged by this factor. 2 since the thirty-second
    session (4 before): on a rebuilt second build of the three rooms the standard suite's F1 went
    0.567 -> 0.656 with the control batches empty (room1_rotate2, 0 on every build before, 0.342);
    on a third 0.614 -> 0.654 with three false objects in the controls against one; the path-traced
    dev scene 0.572 -> 0.578 on the same registrations (docs/detection.md "A finer encoder grid").
    The blur sigmas below are in feature pixels, so the blur shrank with it."""
    scales: tuple[float, ...] = (1.0, 2.0)
    """Blur sigmas (feature pixels) of the statistics; one group of channels per scale."""
    texture_weight: float = 0.0
    """Weight of the local-spread channel relative to the colour channels (0: colour only; the
    soft CPU-trained renders differ from photos in texture far more than in colour)."""
    gamma: float = 1.0
    """The images' encoding, stored = linear ** (1 / gamma): with gamma > 1 the downsampling and the
    blurs average linear light (each value raised to `gamma` first, the means encoded back after),
    as a camera further away averages a texture over its larger pixel footprint; the 3DGS render,
    fitted to the baseline's photos, shows a texture seen closer than in those photos as that
    average, whereas averaging the stored values of the close photo makes a high-contrast texture
    darker (the mean of encoded values is below the encoding of the mean). 1: the stored values
    are averaged (the behaviour until the twenty-fifth session)."""


class LocalStatsEncoder:
    """Multi-scale local colour and texture statistics (no weights)."""

    def __init__(self, config: LocalStatsConfig | None = None) -> None:
        self.config = config or LocalStatsConfig()
        self.name = "local-stats"

    def encode(self, image: Tensor) -> Tensor:
        """image [H, W, 3] in [0, 1] -> features [H / stride, W / stride, (3 or 4) * len(scales)]."""
        cfg = self.config
        x = image.permute(2, 0, 1).float()
        h, w = max(1, x.shape[1] // cfg.stride), max(1, x.shape[2] // cfg.stride)
        if cfg.gamma == 1.0:
            x = F.interpolate(x[None], size=(h, w), mode="area")[0]
            opponent = _opponent(x)
            means = [gaussian_blur(opponent, sigma) for sigma in cfg.scales]
        else:  # average linear light, then encode back
            light = F.interpolate(x.clamp(0, 1)[None] ** cfg.gamma, size=(h, w), mode="area")[0]
            opponent = _opponent(light ** (1 / cfg.gamma))
            means = [
                _opponent(gaussian_blur(light, sigma).clamp_min(0) ** (1 / cfg.gamma)) for sigma in cfg.scales
            ]
        channels = []
        for sigma, mean in zip(cfg.scales, means, strict=True):
            if cfg.texture_weight > 0:
                square = gaussian_blur(opponent[:1] ** 2, sigma)
                # At gamma 1 the mean's intensity channel is that blur already.
                local = mean[:1] if cfg.gamma == 1.0 else gaussian_blur(opponent[:1], sigma)
                spread = torch.sqrt((square - local**2).clamp_min(0.0))
                channels += [mean, cfg.texture_weight * spread]
            else:
                channels.append(mean)
        return torch.cat(channels).permute(1, 2, 0).contiguous()


def _opponent(x: Tensor) -> Tensor:
    """[3, H, W] RGB -> [3, H, W] intensity and two chroma axes."""
    r, g, b = x[0], x[1], x[2]
    return torch.stack([(r + g + b) / 3.0, (r - g) / SQRT2, (r + g - 2 * b) / SQRT6])


ENCODERS = ("local-stats", "efficientnet-lite0", "efficientsam-onnx")


def make_encoder(
    name: str,
    model_path: str | None = None,
    layers: tuple[str, ...] | None = None,
    local_stats: LocalStatsConfig | None = None,
) -> FeatureEncoder:
    """An encoder by name: 'local-stats' (default; `local_stats` its settings), 'efficientnet-lite0'
    (layers optional) or 'efficientsam-onnx' (needs `model_path`, the EfficientSAM encoder ONNX file)."""
    if name == "local-stats":
        return LocalStatsEncoder(local_stats)
    if name == "efficientnet-lite0":
        from scar3d_core.detect.efficientnet import EfficientNetLiteEncoder

        return EfficientNetLiteEncoder(layers=layers) if layers else EfficientNetLiteEncoder()
    if name == "efficientsam-onnx":
        if not model_path:
            raise ValueError(
                "the efficientsam-onnx encoder needs the path of an EfficientSAM encoder ONNX file"
            )
        from scar3d_core.detect.sam_onnx import EfficientSamOnnxEncoder

        return EfficientSamOnnxEncoder(model_path)
    raise ValueError(f"unknown feature encoder {name!r}: use one of {', '.join(ENCODERS)}")
