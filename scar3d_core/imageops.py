"""Small image operations shared by registration and detection."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

GAUSS_RADIUS_SIGMAS = 3.0  # a Gaussian blur kernel extends this many sigmas each side


def gaussian_blur(x: Tensor, sigma: float) -> Tensor:
    """Separable Gaussian blur of a map [C, H, W] with replicate padding."""
    radius = max(1, int(math.ceil(GAUSS_RADIUS_SIGMAS * sigma)))
    t = torch.arange(-radius, radius + 1, dtype=x.dtype)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    k = k / k.sum()
    c = x.shape[0]
    y = F.pad(x[None], (radius, radius, 0, 0), mode="replicate")
    y = F.conv2d(y, k.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    y = F.pad(y, (0, 0, radius, radius), mode="replicate")
    return F.conv2d(y, k.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)[0]


def box_mean(values: Tensor, radius: int) -> Tensor:
    """[H, W] averaged over a (2 radius + 1) square around each pixel; at the borders over the part
    of the square inside the image. radius <= 0 returns `values`."""
    if radius <= 0:
        return values
    k = 2 * radius + 1
    return F.avg_pool2d(values[None, None], k, stride=1, padding=radius, count_include_pad=False)[0, 0]
