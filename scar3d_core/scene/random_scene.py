"""Random Gaussian scenes shaped like trained ones, for demos, benchmarks and tests.

Gaussians are flat discs lying on the walls, floor and ceiling of a box room, placed where the
camera's pixels see those surfaces, sized to a chosen screen footprint, with opacities spread
over (0, 1) and view-dependent colour. This is what a trained 3DGS looks like to a rasterizer:
the view is filled, several splats overlap at every pixel, most are a few pixels wide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from scar3d_core.scene.camera import Camera, look_at
from scar3d_core.scene.gaussians import SH_C0, GaussianModel, num_sh_bases


@dataclass(frozen=True)
class SurfaceSceneConfig:
    """Shape of a random surface scene."""

    room_half_extent: float = 2.0
    """The room spans [-e, e] in x and y (metres)."""
    room_height: float = 2.5
    """The room spans [0, height] in z."""
    screen_sigma_px: float = 0.5
    """Standard deviation of a splat across the surface, in pixels of the reference camera
    (with the 0.3 px^2 low-pass and opacity-aware culling this gives a median radius of 3 px)."""
    footprint_spread: float = 1.0
    """Log-normal spread of the splat size (standard deviation of the log)."""
    thickness_ratio: float = 0.1
    """Thickness of a splat along the surface normal relative to its width."""
    view_margin: float = 0.1
    """Fraction of the image size by which the sampled area extends past each border."""
    opacity_range: tuple[float, float] = (0.05, 0.99)
    """Opacities are uniform in this range."""
    sh_degree: int = 3
    """Degree of the SH colour; higher-order coefficients are small."""
    sh_rest_scale: float = 0.05
    """Standard deviation of the higher-order SH coefficients."""
    texture_period: float = 0.25
    """Period (metres) of the colour pattern on the surfaces."""


def default_camera(width: int = 320, height: int = 240, fov_x_deg: float = 70.0) -> Camera:
    """A camera standing in the room, looking at a corner from eye height."""
    pose = look_at(torch.tensor([-0.8, -0.6, 1.5]), torch.tensor([2.0, 1.6, 0.9]))
    return Camera.from_fov(width, height, fov_x_deg, pose, name="view")


def surface_scene(
    n: int, camera: Camera, seed: int = 0, config: SurfaceSceneConfig | None = None
) -> GaussianModel:
    """`n` Gaussians on the room surfaces seen by `camera` (the camera must be inside the room).

    Returns a float32 model; the same seed gives the same scene.
    """
    cfg = config or SurfaceSceneConfig()
    gen = torch.Generator().manual_seed(seed)
    dt = torch.float64

    def rand(*shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=gen, dtype=dt)

    margin = cfg.view_margin
    u = (rand(n) * (1 + 2 * margin) - margin) * camera.width
    v = (rand(n) * (1 + 2 * margin) - margin) * camera.height
    rays_cam = torch.stack(
        [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, torch.ones(n, dtype=dt)], 1
    )
    world_from_cam = camera.world_from_cam.to(dt)
    dirs = rays_cam @ world_from_cam[:3, :3].T
    origin = world_from_cam[:3, 3]
    lo = torch.tensor([-cfg.room_half_extent, -cfg.room_half_extent, 0.0], dtype=dt)
    hi = torch.tensor([cfg.room_half_extent, cfg.room_half_extent, cfg.room_height], dtype=dt)
    # Exit distance of each ray from the box along each axis; the nearest one is the wall it hits.
    safe = torch.where(dirs.abs() < 1e-12, torch.full_like(dirs, 1e-12), dirs)
    t_axis = torch.where(dirs > 0, (hi - origin) / safe, (lo - origin) / safe)
    t_axis = torch.where(dirs.abs() < 1e-12, torch.full_like(t_axis, math.inf), t_axis)
    t_hit, axis = t_axis.min(dim=1)
    points = origin + dirs * t_hit[:, None]
    normals = torch.zeros(n, 3, dtype=dt)
    normals[torch.arange(n), axis] = 1.0

    depth = rays_cam[:, 2] * t_hit  # camera-space z of the hit
    sigma = cfg.screen_sigma_px * depth / camera.fx * torch.exp(cfg.footprint_spread * _randn(gen, n))
    log_scales = torch.log(torch.stack([sigma, sigma * (0.5 + rand(n)), sigma * cfg.thickness_ratio], 1))
    points = points - normals * (sigma * cfg.thickness_ratio * _randn(gen, n))[:, None].abs()

    quats = _quat_z_to(normals, rand(n) * 2 * math.pi)
    lo_o, hi_o = cfg.opacity_range
    opac = lo_o + (hi_o - lo_o) * rand(n)
    logits = torch.log(opac / (1 - opac))

    phase = points / cfg.texture_period * 2 * math.pi
    base = 0.5 + 0.35 * torch.stack(
        [
            torch.sin(phase[:, 0]) * torch.cos(phase[:, 1]),
            torch.sin(phase[:, 1] + phase[:, 2]),
            torch.cos(phase[:, 2]),
        ],
        dim=1,
    )
    base = (base + 0.1 * (rand(n, 3) - 0.5)).clamp(0.02, 0.98)
    k = num_sh_bases(cfg.sh_degree)
    sh = torch.zeros(n, k, 3, dtype=dt)
    sh[:, 0] = (base - 0.5) / SH_C0
    if k > 1:
        sh[:, 1:] = cfg.sh_rest_scale * _randn(gen, n, k - 1, 3)
    model = GaussianModel(points, quats, log_scales, logits, sh)
    return model.to(dtype=torch.float32)


def _randn(gen: torch.Generator, *shape: int) -> torch.Tensor:
    return torch.randn(*shape, generator=gen, dtype=torch.float64)


def _quat_z_to(normals: torch.Tensor, spin: torch.Tensor) -> torch.Tensor:
    """wxyz quaternions [N, 4] rotating local z onto `normals` [N, 3], then by `spin` [N] about it."""
    z = torch.tensor([0.0, 0.0, 1.0], dtype=normals.dtype)
    axis = torch.linalg.cross(z.expand_as(normals), normals)
    s = axis.norm(dim=1)
    c = normals[:, 2]
    angle = torch.atan2(s, c)
    fallback = torch.tensor([1.0, 0.0, 0.0], dtype=normals.dtype).expand_as(normals)
    axis = torch.where(s[:, None] > 1e-9, axis / s.clamp_min(1e-12)[:, None], fallback)
    align = torch.cat([torch.cos(angle / 2)[:, None], axis * torch.sin(angle / 2)[:, None]], 1)
    twist = torch.stack([torch.cos(spin / 2), 0 * spin, 0 * spin, torch.sin(spin / 2)], 1)
    return _quat_mul(align, twist)


def _quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(1)
    bw, bx, by, bz = b.unbind(1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        1,
    )
