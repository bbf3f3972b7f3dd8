"""An exact ray caster for analytic primitives, with procedural solid textures and Lambertian light.

Compiled with numba, parallel over image rows. Primitives ("parts") live in flat arrays: each has
a kind, a world pose, shape parameters, a bounding sphere, a material and the object it belongs
to. Textures are evaluated in the coordinates of that object, so they move with it.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

ROOM, BOX, ELLIPSOID, CYLINDER, CONE, TORUS, BLOB = 0, 1, 2, 3, 4, 5, 6
"""Part kinds. ROOM is a box seen from inside (its walls, floor and ceiling)."""

NOISE, TILES, WOOD, CHECKER, MARBLE = 0, 1, 2, 3, 4
"""Texture kinds."""

_EPS = 1e-6
_MARCH_STEPS = 160
_MARCH_HIT = 1e-5


# ---------------------------------------------------------------------------------------------
# Procedural noise


@nb.njit(cache=True, inline="always")
def _hash(ix, iy, iz, seed):
    h = (ix * 374761393 + iy * 668265263 + iz * 1274126177 + seed * 1442695041) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF) / 16777216.0


@nb.njit(cache=True, inline="always")
def _smooth(t):
    return t * t * (3.0 - 2.0 * t)


@nb.njit(cache=True)
def value_noise(x, y, z, seed):
    """Trilinear value noise in [0, 1) on the integer lattice."""
    fx = math.floor(x)
    fy = math.floor(y)
    fz = math.floor(z)
    ix = int(fx)
    iy = int(fy)
    iz = int(fz)
    tx = _smooth(x - fx)
    ty = _smooth(y - fy)
    tz = _smooth(z - fz)
    c000 = _hash(ix, iy, iz, seed)
    c100 = _hash(ix + 1, iy, iz, seed)
    c010 = _hash(ix, iy + 1, iz, seed)
    c110 = _hash(ix + 1, iy + 1, iz, seed)
    c001 = _hash(ix, iy, iz + 1, seed)
    c101 = _hash(ix + 1, iy, iz + 1, seed)
    c011 = _hash(ix, iy + 1, iz + 1, seed)
    c111 = _hash(ix + 1, iy + 1, iz + 1, seed)
    a = c000 + tx * (c100 - c000)
    b = c010 + tx * (c110 - c010)
    c = c001 + tx * (c101 - c001)
    d = c011 + tx * (c111 - c011)
    e = a + ty * (b - a)
    f = c + ty * (d - c)
    return e + tz * (f - e)


@nb.njit(cache=True)
def fbm(x, y, z, seed, octaves):
    """Fractal sum of value noise, normalised to [0, 1)."""
    total = 0.0
    amp = 0.5
    norm = 0.0
    freq = 1.0
    for i in range(octaves):
        total += amp * value_noise(x * freq, y * freq, z * freq, seed + 17 * i)
        norm += amp
        amp *= 0.5
        freq *= 2.03
    return total / norm


@nb.njit(cache=True)
def albedo(kind, x, y, z, scale, seed, colors, o):
    """Surface colour (r, g, b) at object-space point (x, y, z), mixing colors[o, 0] and colors[o, 1]."""
    sx = x / scale
    sy = y / scale
    sz = z / scale
    detail = fbm(sx * 6.0, sy * 6.0, sz * 6.0, seed + 101, 4)
    if kind == TILES:
        gx = sx - math.floor(sx)
        gy = sy - math.floor(sy)
        grout = min(min(gx, 1.0 - gx), min(gy, 1.0 - gy)) < 0.04
        cell = _hash(int(math.floor(sx)), int(math.floor(sy)), int(math.floor(sz)), seed)
        m = 0.15 if grout else 0.35 + 0.65 * cell
    elif kind == WOOD:
        ring = math.sin(6.0 * (sx + 2.5 * fbm(sx * 0.5, sy * 3.0, sz * 3.0, seed, 3))) * 0.5 + 0.5
        m = ring
    elif kind == CHECKER:
        parity = (int(math.floor(sx)) + int(math.floor(sy)) + int(math.floor(sz))) & 1
        m = 0.2 + 0.6 * parity + 0.2 * fbm(sx, sy, sz, seed, 3)
    elif kind == MARBLE:
        m = math.sin(3.0 * sx + 8.0 * fbm(sx, sy, sz, seed, 5)) * 0.5 + 0.5
    else:
        m = fbm(sx, sy, sz, seed, 5)
    shade = 0.55 + 0.9 * detail
    r = min(max((colors[o, 0, 0] + m * (colors[o, 1, 0] - colors[o, 0, 0])) * shade, 0.0), 1.0)
    g = min(max((colors[o, 0, 1] + m * (colors[o, 1, 1] - colors[o, 0, 1])) * shade, 0.0), 1.0)
    b = min(max((colors[o, 0, 2] + m * (colors[o, 1, 2] - colors[o, 0, 2])) * shade, 0.0), 1.0)
    return r, g, b


# ---------------------------------------------------------------------------------------------
# Intersections in a part's local frame (ray origin o, direction d; d need not be unit)


@nb.njit(cache=True)
def _hit_box(ox, oy, oz, dx, dy, dz, hx, hy, hz, inside):
    """Slab test. Returns (t, axis, sign of the outward normal) or t = inf."""
    t0 = -np.inf
    t1 = np.inf
    ax0 = 0
    ax1 = 0
    o = (ox, oy, oz)
    d = (dx, dy, dz)
    h = (hx, hy, hz)
    for a in range(3):
        if abs(d[a]) < 1e-12:
            if o[a] < -h[a] or o[a] > h[a]:
                return np.inf, 0, 0.0
            continue
        ta = (-h[a] - o[a]) / d[a]
        tb = (h[a] - o[a]) / d[a]
        if ta > tb:
            ta, tb = tb, ta
        if ta > t0:
            t0 = ta
            ax0 = a
        if tb < t1:
            t1 = tb
            ax1 = a
    if t1 < max(t0, _EPS):
        return np.inf, 0, 0.0
    if inside:
        # Seen from inside, the surface is the exit; the normal points back into the room.
        return t1, ax1, -1.0 if d[ax1] > 0 else 1.0
    if t0 < _EPS:
        return np.inf, 0, 0.0
    return t0, ax0, -1.0 if d[ax0] > 0 else 1.0


@nb.njit(cache=True)
def _quadratic(a, b, c, lo):
    """Smallest root > lo of a t^2 + b t + c, and the other root (inf when none)."""
    if abs(a) < 1e-14:
        if abs(b) < 1e-14:
            return np.inf, np.inf
        t = -c / b
        return (t, np.inf) if t > lo else (np.inf, np.inf)
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return np.inf, np.inf
    s = math.sqrt(disc)
    r0 = (-b - s) / (2.0 * a)
    r1 = (-b + s) / (2.0 * a)
    if r0 > r1:
        r0, r1 = r1, r0
    if r0 > lo:
        return r0, r1
    if r1 > lo:
        return r1, np.inf
    return np.inf, np.inf


@nb.njit(cache=True)
def _torus_sdf(x, y, z, big_r, small_r):
    q = math.sqrt(x * x + y * y) - big_r
    return math.sqrt(q * q + z * z) - small_r


@nb.njit(cache=True)
def _blob_sdf(x, y, z, rx, ry, rz, amp, seed):
    # A lumpy ellipsoid: not rotation-symmetric, smooth, bounded by the ellipsoid grown by amp.
    k = math.sqrt((x / rx) ** 2 + (y / ry) ** 2 + (z / rz) ** 2)
    base = (k - 1.0) * min(rx, min(ry, rz))
    f = 2.0 * math.pi / max(rx, max(ry, rz))
    ph = seed * 0.37
    bump = math.sin(f * x * 1.3 + ph) * math.sin(f * y * 1.1 + 2.0 * ph) * math.sin(f * z * 0.9 + 3.0 * ph)
    return base + amp * bump


@nb.njit(cache=True)
def _march(kind, ox, oy, oz, dx, dy, dz, s0, s1, s2, s3, seed, t_lo, t_hi):
    """Sphere tracing of TORUS or BLOB between t_lo and t_hi; d must be unit length."""
    t = t_lo
    for _ in range(_MARCH_STEPS):
        x = ox + t * dx
        y = oy + t * dy
        z = oz + t * dz
        if kind == TORUS:
            dist = _torus_sdf(x, y, z, s0, s1)
        else:
            dist = 0.6 * _blob_sdf(x, y, z, s0, s1, s2, s3, seed)  # not a true SDF: shorter steps
        if dist < _MARCH_HIT:
            return t
        t += dist
        if t > t_hi:
            return np.inf
    return np.inf


@nb.njit(cache=True)
def intersect_local(kind, ox, oy, oz, dx, dy, dz, s0, s1, s2, s3, seed, t_lo, t_hi):
    """Nearest hit of a unit-direction ray with a canonical part.

    Returns (t, nx, ny, nz): distance and local normal (not normalised); t = inf on a miss.
    """
    if kind == ROOM or kind == BOX:
        t, ax, sg = _hit_box(ox, oy, oz, dx, dy, dz, s0, s1, s2, kind == ROOM)
        if t == np.inf:
            return np.inf, 0.0, 0.0, 1.0
        n = [0.0, 0.0, 0.0]
        n[ax] = sg
        return t, n[0], n[1], n[2]
    if kind == ELLIPSOID:
        px, py, pz = ox / s0, oy / s1, oz / s2
        qx, qy, qz = dx / s0, dy / s1, dz / s2
        t, _ = _quadratic(qx * qx + qy * qy + qz * qz, 2.0 * (px * qx + py * qy + pz * qz),
                          px * px + py * py + pz * pz - 1.0, _EPS)  # fmt: skip
        if t == np.inf:
            return np.inf, 0.0, 0.0, 1.0
        x, y, z = ox + t * dx, oy + t * dy, oz + t * dz
        return t, x / (s0 * s0), y / (s1 * s1), z / (s2 * s2)
    if kind == CYLINDER or kind == CONE:
        r = s0
        h = s1
        best = np.inf
        nx = 0.0
        ny = 0.0
        nz = 1.0
        if kind == CYLINDER:
            a = dx * dx + dy * dy
            b = 2.0 * (ox * dx + oy * dy)
            c = ox * ox + oy * oy - r * r
            k2 = 0.0
        else:  # apex at z = +h, base of radius r at z = -h
            k2 = (r / (2.0 * h)) ** 2
            w = h - oz
            a = dx * dx + dy * dy - k2 * dz * dz
            b = 2.0 * (ox * dx + oy * dy + k2 * w * dz)
            c = ox * ox + oy * oy - k2 * w * w
        r0, r1 = _quadratic(a, b, c, _EPS)
        for t in (r0, r1):
            if t < best:
                z = oz + t * dz
                if -h <= z <= h:
                    best = t
                    x, y = ox + t * dx, oy + t * dy
                    nx, ny, nz = x, y, k2 * (h - z)
                    break
        caps = (-h, h) if kind == CYLINDER else (-h, -h)
        for zc in caps:
            if abs(dz) > 1e-12:
                t = (zc - oz) / dz
                if _EPS < t < best:
                    x, y = ox + t * dx, oy + t * dy
                    if x * x + y * y <= r * r:
                        best = t
                        nx, ny, nz = 0.0, 0.0, 1.0 if zc > 0 else -1.0
        return best, nx, ny, nz
    # TORUS and BLOB: sphere tracing inside the bounding sphere
    if kind == TORUS:
        bound = s0 + s1
    else:
        bound = max(s0, max(s1, s2)) + abs(s3)
    b = ox * dx + oy * dy + oz * dz
    c = ox * ox + oy * oy + oz * oz - bound * bound
    disc = b * b - c
    if disc < 0.0:
        return np.inf, 0.0, 0.0, 1.0
    sq = math.sqrt(disc)
    lo = max(-b - sq, max(t_lo, _EPS))
    hi = min(-b + sq, t_hi)
    if hi <= lo:
        return np.inf, 0.0, 0.0, 1.0
    t = _march(kind, ox, oy, oz, dx, dy, dz, s0, s1, s2, s3, seed, lo, hi)
    if t == np.inf:
        return np.inf, 0.0, 0.0, 1.0
    x, y, z = ox + t * dx, oy + t * dy, oz + t * dz
    if kind == TORUS:
        rho = max(math.sqrt(x * x + y * y), 1e-9)
        q = rho - s0
        return t, q * x / rho, q * y / rho, z
    e = 1e-4
    gx = _blob_sdf(x + e, y, z, s0, s1, s2, s3, seed) - _blob_sdf(x - e, y, z, s0, s1, s2, s3, seed)
    gy = _blob_sdf(x, y + e, z, s0, s1, s2, s3, seed) - _blob_sdf(x, y - e, z, s0, s1, s2, s3, seed)
    gz = _blob_sdf(x, y, z + e, s0, s1, s2, s3, seed) - _blob_sdf(x, y, z - e, s0, s1, s2, s3, seed)
    return t, gx, gy, gz


# ---------------------------------------------------------------------------------------------
# Scene queries


@nb.njit(cache=True)
def cast(ox, oy, oz, dx, dy, dz, t_max, kinds, rots, poss, sizes, seeds, bounds, skip_room):
    """Nearest hit of a world ray (unit d) among all parts.

    Returns (t, part index or -1, world normal nx, ny, nz (unit)).
    """
    best = t_max
    hit = -1
    bnx = 0.0
    bny = 0.0
    bnz = 1.0
    for p in range(kinds.shape[0]):
        k = kinds[p]
        if k == ROOM and skip_room:
            continue
        cx = poss[p, 0] - ox
        cy = poss[p, 1] - oy
        cz = poss[p, 2] - oz
        if k != ROOM:
            # Bounding-sphere rejection.
            along = cx * dx + cy * dy + cz * dz
            r = bounds[p]
            dist2 = cx * cx + cy * cy + cz * cz - along * along
            if dist2 > r * r or along + r < 0.0 or along - r > best:
                continue
        # Ray into the part's frame: local = R^T (world - pos).
        lx = -(rots[p, 0, 0] * cx + rots[p, 1, 0] * cy + rots[p, 2, 0] * cz)
        ly = -(rots[p, 0, 1] * cx + rots[p, 1, 1] * cy + rots[p, 2, 1] * cz)
        lz = -(rots[p, 0, 2] * cx + rots[p, 1, 2] * cy + rots[p, 2, 2] * cz)
        ex = rots[p, 0, 0] * dx + rots[p, 1, 0] * dy + rots[p, 2, 0] * dz
        ey = rots[p, 0, 1] * dx + rots[p, 1, 1] * dy + rots[p, 2, 1] * dz
        ez = rots[p, 0, 2] * dx + rots[p, 1, 2] * dy + rots[p, 2, 2] * dz
        t, nx, ny, nz = intersect_local(
            k, lx, ly, lz, ex, ey, ez, sizes[p, 0], sizes[p, 1], sizes[p, 2], sizes[p, 3], seeds[p], 0.0, best
        )
        if t < best:
            best = t
            hit = p
            bnx = rots[p, 0, 0] * nx + rots[p, 0, 1] * ny + rots[p, 0, 2] * nz
            bny = rots[p, 1, 0] * nx + rots[p, 1, 1] * ny + rots[p, 1, 2] * nz
            bnz = rots[p, 2, 0] * nx + rots[p, 2, 1] * ny + rots[p, 2, 2] * nz
    if hit >= 0:
        norm = math.sqrt(bnx * bnx + bny * bny + bnz * bnz)
        if norm > 0.0:
            bnx /= norm
            bny /= norm
            bnz /= norm
        # Face the viewer: a ray never sees the back of a surface.
        if bnx * dx + bny * dy + bnz * dz > 0.0:
            bnx, bny, bnz = -bnx, -bny, -bnz
    return best, hit, bnx, bny, bnz


@nb.njit(cache=True)
def _lit(hx, hy, hz, nx, ny, nz, lights, li, shadows, kinds, rots, poss, sizes, seeds, bounds):
    """Whether light `li` reaches the surface point (hx, hy, hz) with normal n (facing, unshadowed)."""
    lx = lights[li, 0] - hx
    ly = lights[li, 1] - hy
    lz = lights[li, 2] - hz
    dist = math.sqrt(lx * lx + ly * ly + lz * lz)
    lx /= dist
    ly /= dist
    lz /= dist
    if nx * lx + ny * ly + nz * lz <= 0.0:
        return False
    if not shadows:
        return True
    _, sp, _, _, _ = cast(hx + 1e-4 * nx, hy + 1e-4 * ny, hz + 1e-4 * nz, lx, ly, lz, dist,
                          kinds, rots, poss, sizes, seeds, bounds, True)  # fmt: skip
    return sp < 0


@nb.njit(parallel=True, cache=True)
def render(
    world_from_cam, fx, fy, cx, cy, width, height, supersample, shade,
    kinds, rots, poss, sizes, seeds, bounds, part_obj,
    obj_rot, obj_pos, tex_kind, tex_scale, tex_seed, colors,
    lights, ambient, falloff, shadows,
):  # fmt: skip
    """Ray-cast one view.

    lights [L, 4] are point lights (x, y, z, intensity); each falls off as 1 / (1 + falloff d^2).
    Returns rgb [H, W, 3] (linear, averaged over supersample^2 samples per pixel; zeros when
    not `shade`), ids [H, W] (object id at the pixel centre, -1 for none) and depth [H, W]
    (camera-space z at the pixel centre).
    """
    rgb = np.zeros((height, width, 3))
    ids = np.full((height, width), -1, np.int32)
    depth = np.zeros((height, width))
    rot = world_from_cam[:3, :3]
    ox = world_from_cam[0, 3]
    oy = world_from_cam[1, 3]
    oz = world_from_cam[2, 3]
    n_sub = supersample if shade else 0
    n_lights = lights.shape[0]
    for v in nb.prange(height):
        centre_lit = np.zeros(n_lights, np.bool_)
        for u in range(width):
            centre_part = -1
            for s in range(n_sub * n_sub + 1):
                if s == 0:
                    px, py = u + 0.5, v + 0.5  # the pixel centre: ids, depth and the shadow test
                else:
                    px = u + ((s - 1) % n_sub + 0.5) / n_sub
                    py = v + ((s - 1) // n_sub + 0.5) / n_sub
                xc = (px - cx) / fx
                yc = (py - cy) / fy
                inv = 1.0 / math.sqrt(xc * xc + yc * yc + 1.0)
                dx = (rot[0, 0] * xc + rot[0, 1] * yc + rot[0, 2]) * inv
                dy = (rot[1, 0] * xc + rot[1, 1] * yc + rot[1, 2]) * inv
                dz = (rot[2, 0] * xc + rot[2, 1] * yc + rot[2, 2]) * inv
                t, p, nx, ny, nz = cast(
                    ox, oy, oz, dx, dy, dz, np.inf, kinds, rots, poss, sizes, seeds, bounds, False
                )
                if p < 0:
                    continue
                hx = ox + t * dx
                hy = oy + t * dy
                hz = oz + t * dz
                if s == 0:
                    ids[v, u] = part_obj[p]
                    depth[v, u] = t * inv
                    if n_sub == 0:
                        continue
                    centre_part = p
                    for li in range(n_lights):
                        centre_lit[li] = _lit(hx, hy, hz, nx, ny, nz, lights, li, shadows,
                                              kinds, rots, poss, sizes, seeds, bounds)  # fmt: skip
                    continue
                o = part_obj[p]
                # Texture in object coordinates: local = R^T (world - pos).
                rx = hx - obj_pos[o, 0]
                ry = hy - obj_pos[o, 1]
                rz = hz - obj_pos[o, 2]
                lx = obj_rot[o, 0, 0] * rx + obj_rot[o, 1, 0] * ry + obj_rot[o, 2, 0] * rz
                ly = obj_rot[o, 0, 1] * rx + obj_rot[o, 1, 1] * ry + obj_rot[o, 2, 1] * rz
                lz = obj_rot[o, 0, 2] * rx + obj_rot[o, 1, 2] * ry + obj_rot[o, 2, 2] * rz
                cr, cg, cb = albedo(tex_kind[p], lx, ly, lz, tex_scale[p], tex_seed[p], colors, p)
                light = ambient
                for li in range(n_lights):
                    lx2 = lights[li, 0] - hx
                    ly2 = lights[li, 1] - hy
                    lz2 = lights[li, 2] - hz
                    dist = math.sqrt(lx2 * lx2 + ly2 * ly2 + lz2 * lz2)
                    cos = (nx * lx2 + ny * ly2 + nz * lz2) / dist
                    if cos <= 0.0:
                        continue
                    # Samples on the centre's surface share its shadow test (one shadow ray per pixel).
                    if p == centre_part:
                        if not centre_lit[li]:
                            continue
                    elif not _lit(
                        hx, hy, hz, nx, ny, nz, lights, li, shadows, kinds, rots, poss, sizes, seeds, bounds
                    ):
                        continue
                    light += lights[li, 3] * cos / (1.0 + falloff * dist * dist)
                rgb[v, u, 0] += cr * light
                rgb[v, u, 1] += cg * light
                rgb[v, u, 2] += cb * light
            if n_sub > 0:
                for k in range(3):
                    rgb[v, u, k] /= n_sub * n_sub
    return rgb, ids, depth
