"""Image quality metrics: PSNR and SSIM (Wang et al. 2004, 11x11 Gaussian window, sigma 1.5)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

SSIM_WINDOW = 11
SSIM_SIGMA = 1.5
SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


def psnr(image: Tensor, reference: Tensor, mask: Tensor | None = None) -> float:
    """PSNR in dB of images [H, W, 3] in [0, 1]; optional bool mask [H, W] restricts the pixels."""
    diff = (image - reference) ** 2
    mse = diff[mask].mean() if mask is not None else diff.mean()
    return float("inf") if mse <= 0 else -10.0 * math.log10(float(mse))


def _window(dtype: torch.dtype, device: torch.device) -> Tensor:
    """The 1D Gaussian [11]; the 2D window is its outer product, applied as two 1D passes."""
    x = torch.arange(SSIM_WINDOW, dtype=dtype, device=device) - SSIM_WINDOW // 2
    g = torch.exp(-(x**2) / (2 * SSIM_SIGMA**2))
    return g / g.sum()


def ssim_map(image: Tensor, reference: Tensor) -> Tensor:
    """Per-pixel SSIM [H, W] of images [H, W, 3] (differentiable; zero padding at the border, as 3DGS)."""
    x = image.permute(2, 0, 1)[None]
    y = reference.permute(2, 0, 1)[None]
    g = _window(image.dtype, image.device)
    w_x = g.reshape(1, 1, 1, -1).expand(3, 1, 1, SSIM_WINDOW).contiguous()
    w_y = g.reshape(1, 1, -1, 1).expand(3, 1, SSIM_WINDOW, 1).contiguous()
    pad = SSIM_WINDOW // 2

    def blur(t: Tensor) -> Tensor:
        t = F.conv2d(t, w_x, padding=(0, pad), groups=3)
        return F.conv2d(t, w_y, padding=(pad, 0), groups=3)

    mu_x, mu_y = blur(x), blur(y)
    sxx = blur(x * x) - mu_x**2
    syy = blur(y * y) - mu_y**2
    sxy = blur(x * y) - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * sxy + SSIM_C2)
    den = (mu_x**2 + mu_y**2 + SSIM_C1) * (sxx + syy + SSIM_C2)
    return (num / den)[0].mean(0)


def ssim(image: Tensor, reference: Tensor) -> float:
    return float(ssim_map(image, reference).mean())
