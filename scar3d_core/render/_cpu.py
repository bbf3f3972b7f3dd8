"""The CPU backend: PyTorch projection + compiled tile kernels behind one autograd Function."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scar3d_core.render import _cpu_kernels as kernels
from scar3d_core.render.config import TILE_SIZE, RasterConfig
from scar3d_core.render.projection import Projection, tile_grid


@dataclass
class TileBins:
    """Tile lists of one view: which Gaussians each tile composites, front to back."""

    tile_starts: np.ndarray  # [T + 1] int64
    entries: np.ndarray  # [M] int32 Gaussian ids
    tiles_x: int
    extents: Tensor  # [N, 2] opacity-aware half-sizes of the splat boxes, 0 = culled


def _np(t: Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy())


def bin_projection(proj: Projection, width: int, height: int) -> TileBins:
    """Sort the surviving Gaussians by depth and bin them into tiles."""
    tiles_x, tiles_y = tile_grid(width, height, TILE_SIZE)
    valid = _np(proj.valid)
    ids = np.flatnonzero(valid)
    depths = _np(proj.depths)[ids]
    # Introsort: deterministic, and ties in depth (e.g. freshly cloned Gaussians) are identical splats.
    order = ids[np.argsort(depths)].astype(np.int64)
    starts, entries = kernels.bin_gaussians(
        _np(proj.means2d), _np(proj.extents), order, width, height, tiles_x, tiles_y
    )
    return TileBins(starts, entries, tiles_x, proj.extents.detach())


class _Composite(torch.autograd.Function):
    """(means2d, conics, opacities, features) -> (accumulated features, final transmittance, touched,
    median depth when config-independent `median_ch` >= 0: feature median_ch at transmittance 0.5)."""

    @staticmethod
    def forward(
        ctx: Any,
        means2d: Tensor,  # [N, 2]
        conics: Tensor,  # [N, 3]
        opacities: Tensor,  # [N]
        features: Tensor,  # [N, C]
        bins: TileBins,
        width: int,
        height: int,
        config: RasterConfig,
        median_ch: int,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        dtype = features.dtype
        arrays = tuple(_np(t.to(dtype)) for t in (means2d, conics, opacities, features, bins.extents))
        no_masks = np.zeros((0, height, width), dtype=arrays[0].dtype)
        acc, trans, n_contrib, touched, _, _, _, median = kernels.forward(  # type: ignore[call-arg]
            *arrays, bins.tile_starts, bins.entries, width, height, bins.tiles_x,
            config.alpha_min, config.alpha_max, config.transmittance_min, no_masks, median_ch,
        )  # fmt: skip
        visible = kernels.reduce_any(bins.entries, touched, means2d.shape[0])
        ctx.arrays, ctx.bins, ctx.size, ctx.config = arrays, bins, (width, height), config
        ctx.trans, ctx.n_contrib = trans, n_contrib
        visible_t, median_t = torch.from_numpy(visible), torch.from_numpy(median)
        ctx.mark_non_differentiable(visible_t, median_t)
        return torch.from_numpy(acc), torch.from_numpy(trans), visible_t, median_t

    @staticmethod
    def backward(ctx: Any, grad_acc: Tensor, grad_trans: Tensor, _grad_visible: Tensor, _grad_median: Tensor):
        means2d, conics, opac, feats, extents = ctx.arrays
        bins: TileBins = ctx.bins
        width, height = ctx.size
        config: RasterConfig = ctx.config
        dtype = feats.dtype
        g_acc = (
            np.zeros((height, width, feats.shape[1]), dtype)
            if grad_acc is None
            else _np(grad_acc).astype(dtype)
        )
        g_tr = np.zeros((height, width), dtype) if grad_trans is None else _np(grad_trans).astype(dtype)
        rows = kernels.backward(
            means2d, conics, opac, feats, extents, bins.tile_starts, bins.entries,
            width, height, bins.tiles_x, config.alpha_min, config.alpha_max,
            ctx.trans, ctx.n_contrib, g_acc, g_tr,
        )  # fmt: skip
        grads = torch.from_numpy(kernels.reduce_rows(bins.entries, rows, means2d.shape[0]))
        return grads[:, 0:2], grads[:, 2:5], grads[:, 5], grads[:, 6:], None, None, None, None, None


def composite(
    proj: Projection,
    opacities: Tensor,  # [N]
    features: Tensor,  # [N, C]
    width: int,
    height: int,
    config: RasterConfig,
    median_ch: int = -1,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Differentiable front-to-back compositing on the CPU.

    Returns acc [H, W, C], transmittance [H, W], visible [N] bool and median [H, W]: feature
    `median_ch` (the depth) of the splat where the transmittance crosses 0.5 (zeros when -1).
    """
    bins = bin_projection(proj, width, height)
    return _Composite.apply(
        proj.means2d, proj.conics, opacities, features, bins, width, height, config, median_ch
    )


def composite_traced(
    proj: Projection,
    opacities: Tensor,  # [N]
    features: Tensor,  # [N, C]
    masks: Tensor,  # [K, H, W] float
    width: int,
    height: int,
    config: RasterConfig,
) -> dict[str, Tensor]:
    """Forward-only compositing that also traces per-Gaussian weights inside masks (one pass).

    Returns acc [H, W, C], trans [H, W], weights [N, K] (sum of alpha * T * mask), n_pixels [N]
    and n_in_mask [N, K].
    """
    bins = bin_projection(proj, width, height)
    dtype = features.dtype
    arrays = tuple(_np(t.to(dtype)) for t in (proj.means2d, proj.conics, opacities, features, bins.extents))
    acc, trans, _, _, n_pixels, weights, n_in, _ = kernels.forward(  # type: ignore[call-arg]
        *arrays, bins.tile_starts, bins.entries, width, height, bins.tiles_x,
        config.alpha_min, config.alpha_max, config.transmittance_min, _np(masks.to(dtype)), -1,
    )  # fmt: skip
    n = proj.means2d.shape[0]
    return {
        "acc": torch.from_numpy(acc),
        "trans": torch.from_numpy(trans),
        "weights": torch.from_numpy(kernels.reduce_rows(bins.entries, weights, n)),
        "n_pixels": torch.from_numpy(kernels.reduce_rows(bins.entries, n_pixels[:, None], n)[:, 0]),
        "n_in_mask": torch.from_numpy(kernels.reduce_rows(bins.entries, n_in, n)),
    }
