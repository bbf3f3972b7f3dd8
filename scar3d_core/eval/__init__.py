"""Metrics and evaluation."""

from scar3d_core.eval.metrics import psnr, ssim, ssim_map

__all__ = ["psnr", "ssim", "ssim_map"]
