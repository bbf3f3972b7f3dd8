"""Connected components of binary masks (8-connected), and morphology helpers."""

from __future__ import annotations

import numba
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor


@numba.njit(cache=True)
def _label(mask: np.ndarray) -> tuple[np.ndarray, int]:  # pragma: no cover - compiled
    h, w = mask.shape
    labels = np.zeros((h, w), np.int64)
    stack = np.empty((h * w, 2), np.int64)
    count = 0
    for y0 in range(h):
        for x0 in range(w):
            if not mask[y0, x0] or labels[y0, x0] != 0:
                continue
            count += 1
            labels[y0, x0] = count
            top = 0
            stack[0, 0], stack[0, 1] = y0, x0
            top = 1
            while top > 0:
                top -= 1
                y, x = stack[top, 0], stack[top, 1]
                for dy in range(-1, 2):
                    for dx in range(-1, 2):
                        ny, nx = y + dy, x + dx
                        if 0 <= ny < h and 0 <= nx < w and mask[ny, nx] and labels[ny, nx] == 0:
                            labels[ny, nx] = count
                            stack[top, 0], stack[top, 1] = ny, nx
                            top += 1
    return labels, count


def label(mask: Tensor) -> tuple[Tensor, int]:
    """8-connected components of a bool mask [H, W]: labels [H, W] int64 (0 = background), count."""
    labels, count = _label(np.ascontiguousarray(mask.numpy().astype(np.bool_)))
    return torch.from_numpy(labels), int(count)


def dilate(mask: Tensor, radius: int) -> Tensor:
    """Binary dilation of a bool mask [H, W] by a (2r+1) square."""
    if radius <= 0:
        return mask
    x = mask.float()[None, None]
    return F.max_pool2d(x, 2 * radius + 1, stride=1, padding=radius)[0, 0] > 0.5


def erode(mask: Tensor, radius: int) -> Tensor:
    """Binary erosion of a bool mask [H, W] by a (2r+1) square."""
    return ~dilate(~mask, radius) if radius > 0 else mask


def ring(mask: Tensor, width: int) -> Tensor:
    """The band [H, W] bool of `width` pixels around a bool mask [H, W], one pixel clear of it."""
    return dilate(mask, width) & ~dilate(mask, 1)


def grid(like: Tensor, stride: int) -> Tensor:
    """Every `stride`-th pixel along each axis (from stride // 2) as a bool mask shaped like [H, W]."""
    out = torch.zeros(like.shape, dtype=torch.bool)
    out[stride // 2 :: stride, stride // 2 :: stride] = True
    return out
