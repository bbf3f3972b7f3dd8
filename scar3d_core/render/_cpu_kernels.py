"""Compiled CPU kernels of the tile rasterizer (numba), forward, backward and trace.

Layout: every Gaussian that survives projection is binned into the 16x16 tiles its
opacity-aware radius touches; within a tile the list is sorted front to back. Each tile is
processed by one thread (`prange` over tiles), so per-(tile, Gaussian) outputs are written
without races and reduced to per-Gaussian values afterwards, which keeps gradients
deterministic.

Per pixel the compositing follows the reference 3DGS rasterizer: pixel centre at (x+0.5, y+0.5);
power = -0.5 (a dx^2 + c dy^2) - b dx dy, skipped if > 0; alpha = min(alpha_max, o exp(power)),
skipped if < alpha_min; compositing stops before the splat that would bring transmittance below
transmittance_min.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_TILE = 16


@nb.njit(cache=True)
def bin_gaussians(means2d, radii, order, width, height, tiles_x, tiles_y):  # type: ignore[no-untyped-def]
    """Tile lists: returns tile_starts [T+1] and entries [M] (Gaussian ids, front to back).

    `order` [V] holds the ids of the surviving Gaussians sorted by depth.
    """
    n_tiles = tiles_x * tiles_y
    counts = np.zeros(n_tiles + 1, np.int64)
    rects = np.zeros((order.shape[0], 4), np.int64)
    for k in range(order.shape[0]):
        i = order[k]
        r = radii[i]
        u = means2d[i, 0]
        v = means2d[i, 1]
        # Pixel x has its centre at x + 0.5; pad by one pixel against rounding.
        x0f = max(u - r - 1.5, -1.0)
        x1f = min(u + r + 0.5, width + 1.0)
        y0f = max(v - r - 1.5, -1.0)
        y1f = min(v + r + 0.5, height + 1.0)
        if x1f < 0.0 or y1f < 0.0 or x0f > width or y0f > height:
            rects[k, 0] = 1
            rects[k, 1] = 0
            continue
        tx0 = max(int(math.floor(x0f)) // _TILE, 0)
        tx1 = min(int(math.floor(x1f)) // _TILE, tiles_x - 1)
        ty0 = max(int(math.floor(y0f)) // _TILE, 0)
        ty1 = min(int(math.floor(y1f)) // _TILE, tiles_y - 1)
        rects[k, 0] = tx0
        rects[k, 1] = tx1
        rects[k, 2] = ty0
        rects[k, 3] = ty1
        for ty in range(ty0, ty1 + 1):
            for tx in range(tx0, tx1 + 1):
                counts[ty * tiles_x + tx + 1] += 1
    for t in range(n_tiles):
        counts[t + 1] += counts[t]
    entries = np.empty(counts[n_tiles], np.int32)
    fill = counts[:n_tiles].copy()
    for k in range(order.shape[0]):
        i = order[k]
        for ty in range(rects[k, 2], rects[k, 3] + 1):
            for tx in range(rects[k, 0], rects[k, 1] + 1):
                t = ty * tiles_x + tx
                entries[fill[t]] = i
                fill[t] += 1
    return counts, entries


@nb.njit(cache=True, inline="always")
def _gather_tile(means2d, conics, opac, feats, entries, s, e):  # type: ignore[no-untyped-def]
    m = e - s
    n_ch = feats.shape[1]
    mx = np.empty(m, means2d.dtype)
    my = np.empty(m, means2d.dtype)
    ca = np.empty(m, conics.dtype)
    cb = np.empty(m, conics.dtype)
    cc = np.empty(m, conics.dtype)
    op = np.empty(m, opac.dtype)
    ft = np.empty((m, n_ch), feats.dtype)
    for j in range(m):
        g = entries[s + j]
        mx[j] = means2d[g, 0]
        my[j] = means2d[g, 1]
        ca[j] = conics[g, 0]
        cb[j] = conics[g, 1]
        cc[j] = conics[g, 2]
        op[j] = opac[g]
        for ch in range(n_ch):
            ft[j, ch] = feats[g, ch]
    return mx, my, ca, cb, cc, op, ft


@nb.njit(parallel=True, cache=True)
def forward(  # type: ignore[no-untyped-def]
    means2d, conics, opac, feats, tile_starts, entries, width, height, tiles_x,
    alpha_min, alpha_max, t_min,
):  # fmt: skip
    """Composite features front to back.

    Returns acc [H, W, C] (sum of w * feature), trans [H, W] (final transmittance),
    n_contrib [H, W] (index within the tile list after the last splat used) and
    touched [M] (the entry contributed to at least one pixel).
    """
    n_ch = feats.shape[1]
    acc = np.zeros((height, width, n_ch), feats.dtype)
    trans = np.ones((height, width), feats.dtype)
    n_contrib = np.zeros((height, width), np.int32)
    touched = np.zeros(entries.shape[0], np.bool_)
    n_tiles = tile_starts.shape[0] - 1
    for t in nb.prange(n_tiles):
        s = tile_starts[t]
        e = tile_starts[t + 1]
        if s == e:
            continue
        mx, my, ca, cb, cc, op, ft = _gather_tile(means2d, conics, opac, feats, entries, s, e)
        y0 = (t // tiles_x) * _TILE
        x0 = (t % tiles_x) * _TILE
        for y in range(y0, min(y0 + _TILE, height)):
            py = y + 0.5
            for x in range(x0, min(x0 + _TILE, width)):
                px = x + 0.5
                tr = 1.0
                last = 0
                for j in range(e - s):
                    dx = mx[j] - px
                    dy = my[j] - py
                    power = -0.5 * (ca[j] * dx * dx + cc[j] * dy * dy) - cb[j] * dx * dy
                    if power > 0.0:
                        continue
                    alpha = op[j] * math.exp(power)
                    if alpha < alpha_min:
                        continue
                    alpha = min(alpha, alpha_max)
                    next_tr = tr * (1.0 - alpha)
                    if next_tr < t_min:
                        break
                    w = alpha * tr
                    for ch in range(n_ch):
                        acc[y, x, ch] += w * ft[j, ch]
                    tr = next_tr
                    last = j + 1
                    touched[s + j] = True
                trans[y, x] = tr
                n_contrib[y, x] = last
    return acc, trans, n_contrib, touched


@nb.njit(parallel=True, cache=True)
def backward(  # type: ignore[no-untyped-def]
    means2d, conics, opac, feats, tile_starts, entries, width, height, tiles_x,
    alpha_min, alpha_max, trans, n_contrib, grad_acc, grad_trans,
):  # fmt: skip
    """Gradients per tile entry: returns [M, 6 + C] = (d means2d [2], d conic [3], d opacity, d feats [C])."""
    n_ch = feats.shape[1]
    out = np.zeros((entries.shape[0], 6 + n_ch), feats.dtype)
    n_tiles = tile_starts.shape[0] - 1
    for t in nb.prange(n_tiles):
        s = tile_starts[t]
        e = tile_starts[t + 1]
        if s == e:
            continue
        mx, my, ca, cb, cc, op, ft = _gather_tile(means2d, conics, opac, feats, entries, s, e)
        behind = np.empty(n_ch, feats.dtype)
        y0 = (t // tiles_x) * _TILE
        x0 = (t % tiles_x) * _TILE
        for y in range(y0, min(y0 + _TILE, height)):
            py = y + 0.5
            for x in range(x0, min(x0 + _TILE, width)):
                last = n_contrib[y, x]
                if last == 0:
                    continue
                px = x + 0.5
                t_final = trans[y, x]
                g_tr = grad_trans[y, x]
                tr = t_final
                for ch in range(n_ch):
                    behind[ch] = 0.0
                for j in range(last - 1, -1, -1):
                    dx = mx[j] - px
                    dy = my[j] - py
                    power = -0.5 * (ca[j] * dx * dx + cc[j] * dy * dy) - cb[j] * dx * dy
                    if power > 0.0:
                        continue
                    gauss = math.exp(power)
                    raw = op[j] * gauss
                    if raw < alpha_min:
                        continue
                    alpha = min(raw, alpha_max)
                    inv = 1.0 / (1.0 - alpha)
                    tr = tr * inv  # transmittance in front of splat j
                    w = alpha * tr
                    g_alpha = -g_tr * t_final * inv
                    row = out[s + j]
                    for ch in range(n_ch):
                        g = grad_acc[y, x, ch]
                        row[6 + ch] += w * g
                        g_alpha += g * (ft[j, ch] * tr - behind[ch] * inv)
                        behind[ch] += w * ft[j, ch]
                    if raw > alpha_max:
                        continue  # clamped: alpha does not depend on opacity or position here
                    g_power = g_alpha * raw
                    row[5] += g_alpha * gauss
                    row[2] += -0.5 * dx * dx * g_power
                    row[3] += -dx * dy * g_power
                    row[4] += -0.5 * dy * dy * g_power
                    row[0] += -(ca[j] * dx + cb[j] * dy) * g_power
                    row[1] += -(cc[j] * dy + cb[j] * dx) * g_power
    return out


@nb.njit(parallel=True, cache=True)
def trace(  # type: ignore[no-untyped-def]
    means2d, conics, opac, tile_starts, entries, width, height, tiles_x,
    alpha_min, alpha_max, t_min, masks,
):  # fmt: skip
    """Forward-only compositing that accumulates, per tile entry, the blending weights in masks.

    masks: [K, H, W] float. Returns weights [M, K] (sum of alpha * T * mask_k),
    n_pixels [M] (pixels the splat contributes to) and n_in_mask [M, K] (those with mask_k > 0.5).
    """
    n_masks = masks.shape[0]
    weights = np.zeros((entries.shape[0], n_masks), means2d.dtype)
    n_pixels = np.zeros(entries.shape[0], np.int64)
    n_in = np.zeros((entries.shape[0], n_masks), np.int64)
    n_tiles = tile_starts.shape[0] - 1
    for t in nb.prange(n_tiles):
        s = tile_starts[t]
        e = tile_starts[t + 1]
        if s == e:
            continue
        y0 = (t // tiles_x) * _TILE
        x0 = (t % tiles_x) * _TILE
        for y in range(y0, min(y0 + _TILE, height)):
            py = y + 0.5
            for x in range(x0, min(x0 + _TILE, width)):
                px = x + 0.5
                tr = 1.0
                for j in range(e - s):
                    g = entries[s + j]
                    dx = means2d[g, 0] - px
                    dy = means2d[g, 1] - py
                    power = -0.5 * (conics[g, 0] * dx * dx + conics[g, 2] * dy * dy) - conics[g, 1] * dx * dy
                    if power > 0.0:
                        continue
                    alpha = opac[g] * math.exp(power)
                    if alpha < alpha_min:
                        continue
                    alpha = min(alpha, alpha_max)
                    next_tr = tr * (1.0 - alpha)
                    if next_tr < t_min:
                        break
                    w = alpha * tr
                    n_pixels[s + j] += 1
                    for k in range(n_masks):
                        mk = masks[k, y, x]
                        weights[s + j, k] += w * mk
                        if mk > 0.5:
                            n_in[s + j, k] += 1
                    tr = next_tr
    return weights, n_pixels, n_in


@nb.njit(cache=True)
def reduce_rows(entries, rows, n):  # type: ignore[no-untyped-def]
    """Sum per-entry rows [M, K] into per-Gaussian rows [n, K]."""
    out = np.zeros((n, rows.shape[1]), rows.dtype)
    for j in range(entries.shape[0]):
        g = entries[j]
        for k in range(rows.shape[1]):
            out[g, k] += rows[j, k]
    return out


@nb.njit(cache=True)
def reduce_any(entries, flags, n):  # type: ignore[no-untyped-def]
    """Per-Gaussian OR of per-entry flags [M] -> [n]."""
    out = np.zeros(n, np.bool_)
    for j in range(entries.shape[0]):
        if flags[j]:
            out[entries[j]] = True
    return out
