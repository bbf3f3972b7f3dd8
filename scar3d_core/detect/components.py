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


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Vertices [V, 2] of the convex hull of points [P, 2] (x, y), counter-clockwise in x-right,
    y-up terms (Andrew's monotone chain); fewer than 3 distinct points come back as they are."""
    pts = np.unique(points.astype(np.float64), axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts

    def half(seq: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2 and _cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return _area2((float(o[0]), float(o[1])), (float(a[0]), float(a[1])), (float(b[0]), float(b[1])))


def in_convex_hull(mask: Tensor, candidates: Tensor) -> Tensor:
    """[H, W] bool: the `candidates` pixels ([H, W] bool) whose centres lie inside (or on) the
    convex hull of the pixel centres of `mask` ([H, W] bool). A mask of fewer than 3 pixels, or of
    pixels on one line, has no inside: the result is the candidates that are mask pixels."""
    out = candidates & mask
    ys, xs = np.nonzero(mask.numpy())
    hull = convex_hull(np.stack([xs, ys], 1))
    if len(hull) < 3:
        return out
    cy, cx = np.nonzero((candidates & ~mask).numpy())
    if len(cy) == 0:
        return out
    a, b = hull, np.roll(hull, -1, axis=0)  # edges a -> b, counter-clockwise
    cross = (b[None, :, 0] - a[None, :, 0]) * (cy[:, None] - a[None, :, 1]) - (
        b[None, :, 1] - a[None, :, 1]
    ) * (cx[:, None] - a[None, :, 0])
    inside = (cross >= -1e-9).all(1)
    out[torch.from_numpy(cy[inside]), torch.from_numpy(cx[inside])] = True
    return out


def in_convex_hull_reference(mask: Tensor, candidates: Tensor) -> Tensor:
    """`in_convex_hull` by brute force (the test's reference, for small masks): a candidate is
    inside when some triangle of three mask pixel centres, not on one line, holds it (Caratheodory)."""
    h, w = mask.shape
    pts = [(float(x), float(y)) for y in range(h) for x in range(w) if bool(mask[y, x])]
    triangles = [
        (a, b, c)
        for i, a in enumerate(pts)
        for j, b in enumerate(pts[i + 1 :], i + 1)
        for c in pts[j + 1 :]
        if abs(_area2(a, b, c)) > 1e-12
    ]
    out = candidates & mask
    for y in range(h):
        for x in range(w):
            if bool(candidates[y, x]) and not bool(mask[y, x]):
                q = (float(x), float(y))
                out[y, x] = any(_in_triangle(q, *t) for t in triangles)
    return out


def _area2(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _in_triangle(q: tuple[float, float], a: tuple[float, float], b: tuple[float, float],
                 c: tuple[float, float]) -> bool:  # fmt: skip
    s = [_area2(a, b, q), _area2(b, c, q), _area2(c, a, q)]
    return all(v >= -1e-9 for v in s) or all(v <= 1e-9 for v in s)
