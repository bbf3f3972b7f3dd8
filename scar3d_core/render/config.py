"""Settings of the rasterizer."""

from __future__ import annotations

from dataclasses import dataclass

TILE_SIZE = 16
"""Screen tiles are TILE_SIZE x TILE_SIZE pixels, as in the reference rasterizer."""


@dataclass(frozen=True)
class RasterConfig:
    """How Gaussians are splatted; the defaults are the reference 3DGS rasterizer's."""

    near_plane: float = 0.01
    """Gaussians whose centre is closer to the camera than this (camera-space z) are culled."""
    eps2d: float = 0.3
    """Low-pass filter: added to the diagonal of every projected 2D covariance, in pixels^2."""
    alpha_min: float = 1.0 / 255.0
    """A Gaussian whose alpha at a pixel is below this is skipped there."""
    alpha_max: float = 0.99
    """Per-Gaussian alpha is clamped to this, so no single splat is fully opaque."""
    transmittance_min: float = 1e-4
    """Compositing of a pixel stops before the splat that would bring transmittance below this."""
    frustum_margin: float = 1.3
    """Projection Jacobians are evaluated with x/z, y/z clamped to this many half-fields-of-view
    (plus the principal-point offset), which keeps Gaussians far off-screen from exploding."""
    depth_alpha_eps: float = 1e-8
    """Expected depth is accumulated depth / alpha where alpha exceeds this, else 0."""
    backend: str = "auto"
    """'auto' (gsplat when the model is on CUDA and gsplat imports, else the CPU kernels),
    'cpu' or 'gsplat'."""
