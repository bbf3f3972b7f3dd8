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
_PAD = 0.01  # pixels added to every splat box; the boxes are exact up to float rounding


@nb.njit(cache=True)
def bin_gaussians(means2d, extents, order, width, height, tiles_x, tiles_y):
    """Tile lists: returns tile_starts [T+1] and entries [M] (Gaussian ids, front to back).

    `order` [V] holds the ids of the surviving Gaussians sorted by depth.
    """
    n_tiles = tiles_x * tiles_y
    counts = np.zeros(n_tiles + 1, np.int64)
    rects = np.zeros((order.shape[0], 4), np.int64)
    for k in range(order.shape[0]):
        i = order[k]
        u = means2d[i, 0]
        v = means2d[i, 1]
        # Pixel x has its centre at x + 0.5 (see _splat_box).
        x0f = max(u - extents[i, 0] - 0.5 - _PAD, -1.0)
        x1f = min(u + extents[i, 0] - 0.5 + _PAD, width + 1.0)
        y0f = max(v - extents[i, 1] - 0.5 - _PAD, -1.0)
        y1f = min(v + extents[i, 1] - 0.5 + _PAD, height + 1.0)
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
def _splat_box(u, v, ex, ey, x0, y0, width, height):
    """Pixels of the tile at (x0, y0) whose centres may lie within (ex, ey) of (u, v).

    Pixel x has its centre at x + 0.5, so it is inside when u - ex - 0.5 <= x <= u + ex - 0.5;
    the box is widened by _PAD against rounding. Returns bx0, bx1, by0, by1 (inclusive; empty
    when bx0 > bx1 or by0 > by1).
    """
    x_hi = min(x0 + _TILE - 1, width - 1)
    y_hi = min(y0 + _TILE - 1, height - 1)
    lo_x = max(u - ex - 0.5 - _PAD, x0 - 1.0)
    hi_x = min(u + ex - 0.5 + _PAD, x_hi + 1.0)
    lo_y = max(v - ey - 0.5 - _PAD, y0 - 1.0)
    hi_y = min(v + ey - 0.5 + _PAD, y_hi + 1.0)
    bx0 = max(int(math.ceil(lo_x)), x0)
    bx1 = min(int(math.floor(hi_x)), x_hi)
    by0 = max(int(math.ceil(lo_y)), y0)
    by1 = min(int(math.floor(hi_y)), y_hi)
    return bx0, bx1, by0, by1


@nb.njit(parallel=True, cache=True)
def forward(
    means2d, conics, opac, feats, extents, tile_starts, entries, width, height, tiles_x,
    alpha_min, alpha_max, t_min, masks, median_ch,
):  # fmt: skip
    """Composite features front to back, and trace the blending weights inside masks.

    Each tile walks its Gaussians front to back and visits only the pixels of each splat's
    box, keeping per-pixel transmittance; a pixel is finished at the first splat that would
    bring its transmittance below t_min, and the tile stops when all its pixels are.

    masks: [K, H, W] float (K may be 0). Returns acc [H, W, C] (sum of w * feature), trans
    [H, W] (final transmittance), n_contrib [H, W] (index within the tile list after the last
    splat used), and per tile entry: touched [M] (contributes to some pixel), and when K > 0
    n_pixels [M] (pixels it contributes to), weights [M, K] (sum of w * mask_k) and n_in_mask
    [M, K] (contributing pixels with mask_k > 0.5); median [H, W]: when median_ch >= 0, the
    feature median_ch (the depth) of the splat at which the transmittance first falls to 0.5 or
    below (0 where it never does) -- a depth that faint splats in front do not pull forward.
    """
    n_ch = feats.shape[1]
    n_masks = masks.shape[0]
    dtype = feats.dtype
    acc = np.zeros((height, width, n_ch), dtype)
    trans = np.ones((height, width), dtype)
    n_contrib = np.zeros((height, width), np.int32)
    touched = np.zeros(entries.shape[0], np.bool_)
    n_pixels = np.zeros(entries.shape[0], np.int64)
    weights = np.zeros((entries.shape[0], n_masks), np.float64)
    n_in = np.zeros((entries.shape[0], n_masks), np.int64)
    median = np.zeros((height, width), dtype)
    n_tiles = tile_starts.shape[0] - 1
    for t in nb.prange(n_tiles):
        s = tile_starts[t]
        e = tile_starts[t + 1]
        if s == e:
            continue
        y0 = (t // tiles_x) * _TILE
        x0 = (t % tiles_x) * _TILE
        n_pix = (min(x0 + _TILE, width) - x0) * (min(y0 + _TILE, height) - y0)
        tr = np.ones(_TILE * _TILE, np.float64)
        acc_t = np.zeros((_TILE * _TILE, n_ch), np.float64)
        last = np.zeros(_TILE * _TILE, np.int32)
        med_t = np.zeros(_TILE * _TILE, np.float64)
        done = np.zeros(_TILE * _TILE, np.bool_)
        n_done = 0
        for j in range(e - s):
            g = entries[s + j]
            u = means2d[g, 0]
            v = means2d[g, 1]
            ca = conics[g, 0]
            cb = conics[g, 1]
            cc = conics[g, 2]
            o = opac[g]
            bx0, bx1, by0, by1 = _splat_box(u, v, extents[g, 0], extents[g, 1], x0, y0, width, height)
            hit = False
            for y in range(by0, by1 + 1):
                dy = v - (y + 0.5)
                for x in range(bx0, bx1 + 1):
                    p = (y - y0) * _TILE + (x - x0)
                    if done[p]:
                        continue
                    dx = u - (x + 0.5)
                    power = -0.5 * (ca * dx * dx + cc * dy * dy) - cb * dx * dy
                    if power > 0.0:
                        continue
                    alpha = o * math.exp(power)
                    if alpha < alpha_min:
                        continue
                    alpha = min(alpha, alpha_max)
                    next_tr = tr[p] * (1.0 - alpha)
                    if next_tr < t_min:
                        done[p] = True
                        n_done += 1
                        continue
                    w = alpha * tr[p]
                    for ch in range(n_ch):
                        acc_t[p, ch] += w * feats[g, ch]
                    if median_ch >= 0 and tr[p] > 0.5 and next_tr <= 0.5:
                        med_t[p] = feats[g, median_ch]
                    if n_masks > 0:  # tracing: per-entry statistics (rendering skips them)
                        n_pixels[s + j] += 1
                        for k in range(n_masks):
                            mk = masks[k, y, x]
                            weights[s + j, k] += w * mk
                            if mk > 0.5:
                                n_in[s + j, k] += 1
                    tr[p] = next_tr
                    last[p] = j + 1
                    hit = True
            touched[s + j] = hit
            if n_done == n_pix:
                break
        for y in range(y0, min(y0 + _TILE, height)):
            for x in range(x0, min(x0 + _TILE, width)):
                p = (y - y0) * _TILE + (x - x0)
                trans[y, x] = tr[p]
                n_contrib[y, x] = last[p]
                median[y, x] = med_t[p]
                for ch in range(n_ch):
                    acc[y, x, ch] = acc_t[p, ch]
    return acc, trans, n_contrib, touched, n_pixels, weights, n_in, median


@nb.njit(parallel=True, cache=True)
def backward(
    means2d, conics, opac, feats, extents, tile_starts, entries, width, height, tiles_x,
    alpha_min, alpha_max, trans, n_contrib, grad_acc, grad_trans,
):  # fmt: skip
    """Gradients per tile entry: returns [M, 6 + C] = (d means2d [2], d conic [3], d opacity, d feats [C]).

    Walks each tile's list back to front over the same splat boxes as `forward`, recovering
    the transmittance in front of each splat by division (alpha <= alpha_max < 1).
    """
    n_ch = feats.shape[1]
    out = np.zeros((entries.shape[0], 6 + n_ch), feats.dtype)
    n_tiles = tile_starts.shape[0] - 1
    for t in nb.prange(n_tiles):
        s = tile_starts[t]
        e = tile_starts[t + 1]
        if s == e:
            continue
        y0 = (t // tiles_x) * _TILE
        x0 = (t % tiles_x) * _TILE
        tr = np.ones(_TILE * _TILE, np.float64)
        t_final = np.ones(_TILE * _TILE, np.float64)
        g_tr = np.zeros(_TILE * _TILE, np.float64)
        g_acc = np.zeros((_TILE * _TILE, n_ch), np.float64)
        behind = np.zeros((_TILE * _TILE, n_ch), np.float64)
        last = np.zeros(_TILE * _TILE, np.int32)
        max_last = 0
        for y in range(y0, min(y0 + _TILE, height)):
            for x in range(x0, min(x0 + _TILE, width)):
                p = (y - y0) * _TILE + (x - x0)
                tr[p] = trans[y, x]
                t_final[p] = trans[y, x]
                g_tr[p] = grad_trans[y, x]
                last[p] = n_contrib[y, x]
                max_last = max(max_last, last[p])
                for ch in range(n_ch):
                    g_acc[p, ch] = grad_acc[y, x, ch]
        for j in range(max_last - 1, -1, -1):
            g = entries[s + j]
            u = means2d[g, 0]
            v = means2d[g, 1]
            ca = conics[g, 0]
            cb = conics[g, 1]
            cc = conics[g, 2]
            o = opac[g]
            bx0, bx1, by0, by1 = _splat_box(u, v, extents[g, 0], extents[g, 1], x0, y0, width, height)
            d_u = 0.0
            d_v = 0.0
            d_a = 0.0
            d_b = 0.0
            d_c = 0.0
            d_o = 0.0
            row = out[s + j]
            for y in range(by0, by1 + 1):
                dy = v - (y + 0.5)
                for x in range(bx0, bx1 + 1):
                    p = (y - y0) * _TILE + (x - x0)
                    if j >= last[p]:
                        continue
                    dx = u - (x + 0.5)
                    power = -0.5 * (ca * dx * dx + cc * dy * dy) - cb * dx * dy
                    if power > 0.0:
                        continue
                    gauss = math.exp(power)
                    raw = o * gauss
                    if raw < alpha_min:
                        continue
                    alpha = min(raw, alpha_max)
                    inv = 1.0 / (1.0 - alpha)
                    tr[p] *= inv  # transmittance in front of splat j
                    w = alpha * tr[p]
                    g_alpha = -g_tr[p] * t_final[p] * inv
                    for ch in range(n_ch):
                        f = feats[g, ch]
                        row[6 + ch] += w * g_acc[p, ch]
                        g_alpha += g_acc[p, ch] * (f * tr[p] - behind[p, ch] * inv)
                        behind[p, ch] += w * f
                    if raw > alpha_max:
                        continue  # clamped: alpha does not depend on opacity or shape here
                    g_power = g_alpha * raw
                    d_o += g_alpha * gauss
                    d_a += -0.5 * dx * dx * g_power
                    d_b += -dx * dy * g_power
                    d_c += -0.5 * dy * dy * g_power
                    d_u += -(ca * dx + cb * dy) * g_power
                    d_v += -(cc * dy + cb * dx) * g_power
            row[0] += d_u
            row[1] += d_v
            row[2] += d_a
            row[3] += d_b
            row[4] += d_c
            row[5] += d_o
    return out


@nb.njit(cache=True)
def reduce_any(entries, flags, n):
    """Per-Gaussian OR of per-entry flags [M] -> [n]."""
    out = np.zeros(n, np.bool_)
    for j in range(entries.shape[0]):
        if flags[j]:
            out[entries[j]] = True
    return out


@nb.njit(cache=True)
def reduce_rows(entries, rows, n):
    """Sum per-entry rows [M, K] into per-Gaussian rows [n, K]."""
    out = np.zeros((n, rows.shape[1]), rows.dtype)
    for j in range(entries.shape[0]):
        g = entries[j]
        for k in range(rows.shape[1]):
            out[g, k] += rows[j, k]
    return out
