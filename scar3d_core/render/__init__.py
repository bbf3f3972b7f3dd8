"""Differentiable Gaussian rasterization (CPU kernels; gsplat on CUDA) and voting traces."""

from scar3d_core.render.config import TILE_SIZE, RasterConfig
from scar3d_core.render.rasterize import RenderOutput, TraceOutput, rasterize, render_values, trace

__all__ = ["TILE_SIZE", "RasterConfig", "RenderOutput", "TraceOutput", "rasterize", "render_values", "trace"]
