"""EWA projection of 3D Gaussians to screen-space 2D Gaussians (differentiable, pure PyTorch)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera


@dataclass
class Projection:
    """Screen-space Gaussians; entries of culled Gaussians are finite but meaningless."""

    means2d: Tensor  # [N, 2] pixel coordinates (COLMAP convention)
    conics: Tensor  # [N, 3] inverse 2D covariance (a, b, c) of [[a, b], [b, c]]
    depths: Tensor  # [N] camera-space z
    radii: Tensor  # [N] float, pixel radius outside which alpha < alpha_min; 0 = culled
    extents: Tensor  # [N, 2] float, half-width and half-height of the box outside which alpha < alpha_min
    valid: Tensor  # [N] bool, not culled


def quat_to_rotmat(quats: Tensor) -> Tensor:
    """Rotation matrices from wxyz quaternions of any norm.  quats: [N, 4] -> [N, 3, 3]."""
    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(quats.dtype).tiny)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(-1, 3, 3)  # fmt: skip


def project_gaussians(
    means: Tensor,  # [N, 3]
    quats: Tensor,  # [N, 4]
    log_scales: Tensor,  # [N, 3]
    opacities: Tensor,  # [N] activated
    camera: Camera,
    config: RasterConfig,
) -> Projection:
    """Project Gaussians with the local affine (EWA) approximation of the pinhole camera.

    The radius is opacity-aware: beyond `radius` pixels from the centre, `opacity * G` is below
    `alpha_min` (for the largest eigenvalue of the 2D covariance), so tile culling drops no
    contribution the per-pixel test would keep. Differentiable in the Gaussian parameters and in
    `camera.cam_from_world`.
    """
    dtype = means.dtype
    pose = camera.cam_from_world.to(device=means.device, dtype=dtype)
    rot, trans = pose[:3, :3], pose[:3, 3]
    p_cam = means @ rot.T + trans
    x, y, z = p_cam.unbind(-1)
    in_front = z > config.near_plane
    z_safe = torch.where(in_front, z, torch.ones_like(z))

    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    u = fx * x / z_safe + cx
    v = fy * y / z_safe + cy

    # Jacobian of the perspective map at the (clamped) centre, as the reference rasterizer:
    # J = [[fx/z, 0, -fx tx/z^2], [0, fy/z, -fy ty/z^2]], tx, ty = clamped x/z, y/z times z.
    extra_x = (config.frustum_margin - 1.0) * 0.5 * camera.width / fx
    extra_y = (config.frustum_margin - 1.0) * 0.5 * camera.height / fy
    tx = torch.clamp(x / z_safe, -(cx / fx + extra_x), (camera.width - cx) / fx + extra_x)
    ty = torch.clamp(y / z_safe, -(cy / fy + extra_y), (camera.height - cy) / fy + extra_y)
    # Columns of (camera rotation @ Gaussian rotation) scaled by the Gaussian's scales: Sigma_cam = M M^T.
    m = (rot @ quat_to_rotmat(quats)) * torch.exp(log_scales)[:, None, :]  # [N, 3, 3]
    inv_z = 1.0 / z_safe
    rows0 = (fx * inv_z)[:, None] * (m[:, 0, :] - tx[:, None] * m[:, 2, :])  # first row of J M
    rows1 = (fy * inv_z)[:, None] * (m[:, 1, :] - ty[:, None] * m[:, 2, :])
    a = (rows0 * rows0).sum(-1) + config.eps2d
    b = (rows0 * rows1).sum(-1)
    c = (rows1 * rows1).sum(-1) + config.eps2d
    det = a * c - b * b
    valid = in_front & (det > 0) & (opacities > config.alpha_min)
    det_safe = torch.where(valid, det, torch.ones_like(det))
    conics = torch.stack([c / det_safe, -b / det_safe, a / det_safe], dim=-1)

    with torch.no_grad():
        # alpha >= alpha_min  <=>  d^T Sigma^-1 d <= level, an ellipse; bound it by its box and circle.
        level = 2.0 * torch.log(torch.clamp_min(opacities / config.alpha_min, 1.0))
        mid = 0.5 * (a + c)
        lambda_max = mid + torch.sqrt(torch.clamp_min(mid * mid - det, 0.1))
        extents = torch.sqrt(level[:, None] * torch.stack([a, c], dim=-1))
        radii = torch.sqrt(level * lambda_max)
        # A centre that is not finite (e.g. a degenerate pose) cannot be binned.
        valid = valid & torch.isfinite(u) & torch.isfinite(v) & torch.isfinite(radii) & (radii > 0)
        radii = torch.where(valid, radii, torch.zeros_like(radii))
        extents = torch.where(valid[:, None], extents, torch.zeros_like(extents))
    return Projection(torch.stack([u, v], dim=-1), conics, z, radii, extents, valid)


def tile_grid(width: int, height: int, tile: int) -> tuple[int, int]:
    """Number of tiles along x and y."""
    return math.ceil(width / tile), math.ceil(height / tile)
