"""Random scenes that exercise the rasterizer's corner cases."""

from __future__ import annotations

import torch

from scar3d_core.scene import Camera, GaussianModel, look_at


def camera(width: int = 40, height: int = 32, dtype: torch.dtype = torch.float64) -> Camera:
    """A camera at (0, -3, 0.4) looking at the origin, principal point off-centre."""
    pose = look_at(torch.tensor([0.0, -3.0, 0.4]), torch.zeros(3)).to(dtype)
    return Camera(width, height, 0.9 * width, 0.95 * width, 0.47 * width, 0.53 * height, pose, "test")


def random_model(
    seed: int, n: int = 120, sh_degree: int = 2, dtype: torch.dtype = torch.float64
) -> GaussianModel:
    """Overlapping, anisotropic Gaussians; some behind the camera, some off-screen, some tiny.

    The camera of `camera()` sits at y = -3: a fifth of the means are placed behind it or
    beside it, outside the field of view.
    """
    gen = torch.Generator().manual_seed(seed)

    def randn(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=gen, dtype=dtype)

    means = randn(n, 3) * 0.6
    k = n // 5
    means[: k // 2, 1] = -3.5 - torch.rand(k // 2, generator=gen, dtype=dtype)  # behind the camera
    means[k // 2 : k, 0] = 3.0 + randn(k - k // 2).abs()  # beside it, off-screen
    means[k : 2 * k] = means[2 * k : 3 * k] + 0.05 * randn(k, 3)  # tight overlapping pairs
    log_scales = randn(n, 3) * 0.7 - 2.3  # strongly anisotropic
    opacity_logits = randn(n) * 2.0
    quats = randn(n, 4)
    sh = randn(n, (sh_degree + 1) ** 2, 3) * 0.4
    return GaussianModel(means, quats, log_scales, opacity_logits, sh)
