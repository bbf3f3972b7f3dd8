"""A slow, obviously-correct rasterizer: every Gaussian against every pixel, in plain PyTorch.

Used only by the tests to check the fast kernels. Written independently of `projection.py`:
rotations come from the quaternion sandwich product, the projection Jacobian from autograd.
"""

from __future__ import annotations

import torch
from torch import Tensor

from scar3d_core.render.config import RasterConfig
from scar3d_core.render.sh import sh_to_rgb
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


def _quat_rotate(q: Tensor, v: Tensor) -> Tensor:
    """Rotate vectors v [N, 3] by unit quaternions q [N, 4] (wxyz): q v q*."""
    w, xyz = q[:, :1], q[:, 1:]
    t = 2.0 * torch.linalg.cross(xyz, v)
    return v + w * t + torch.linalg.cross(xyz, t)


def _dense_weights(
    model: GaussianModel, camera: Camera, config: RasterConfig
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Blending weights w [N, P] (alpha * T of included splats), contribution flags [N, P],
    camera-space depths [N] and screen centres [N, 2]; pixels P in row-major order."""
    dtype = model.dtype
    pose = camera.cam_from_world.to(dtype)
    n = len(model)
    q = model.quats / model.quats.norm(dim=1, keepdim=True)
    scales = torch.exp(model.log_scales)
    eye = torch.eye(3, dtype=dtype).expand(n, 3, 3)
    # Columns of the Gaussian's rotation: the rotated basis vectors.
    rot_g = torch.stack([_quat_rotate(q, eye[:, :, k]) for k in range(3)], dim=2)
    cov3d = rot_g @ torch.diag_embed(scales**2) @ rot_g.transpose(1, 2)

    p_cam = model.means @ pose[:3, :3].T + pose[:3, 3]
    z = p_cam[:, 2]
    in_front = z > config.near_plane
    zs = torch.where(in_front, z, torch.ones_like(z))
    fx, fy, cx, cy, w_img, h_img = (
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        camera.width,
        camera.height,
    )

    def pinhole(p: Tensor) -> Tensor:
        return torch.stack([fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy])

    m = config.frustum_margin - 1.0
    lim_x = (cx / fx + m * w_img / (2 * fx), (w_img - cx) / fx + m * w_img / (2 * fx))
    lim_y = (cy / fy + m * h_img / (2 * fy), (h_img - cy) / fy + m * h_img / (2 * fy))
    clamped = torch.stack(
        [
            torch.clamp(p_cam[:, 0] / zs, -lim_x[0], lim_x[1]) * zs,
            torch.clamp(p_cam[:, 1] / zs, -lim_y[0], lim_y[1]) * zs,
            zs,
        ],
        dim=1,
    )
    jac = torch.func.vmap(torch.func.jacrev(pinhole))(clamped)  # [N, 2, 3]
    rot_c = pose[:3, :3]
    cov2d = jac @ rot_c @ cov3d @ rot_c.T @ jac.transpose(1, 2) + config.eps2d * torch.eye(2, dtype=dtype)
    det = torch.linalg.det(cov2d)
    opac = torch.sigmoid(model.opacity_logits)
    valid = in_front & (det > 0) & (opac > config.alpha_min)
    cov_safe = torch.where(valid[:, None, None], cov2d, torch.eye(2, dtype=dtype).expand(n, 2, 2))
    inv = torch.linalg.inv(cov_safe)
    center = (
        torch.stack([pinhole(p) for p in torch.where(in_front[:, None], p_cam, clamped)])
        if n
        else p_cam[:, :2]
    )

    ys, xs = torch.meshgrid(torch.arange(h_img, dtype=dtype), torch.arange(w_img, dtype=dtype), indexing="ij")
    pix = torch.stack([xs.flatten() + 0.5, ys.flatten() + 0.5], dim=1)  # [P, 2]
    d = center[:, None, :] - pix[None, :, :]  # [N, P, 2]
    power = -0.5 * torch.einsum("npi,nij,npj->np", d, inv, d)
    raw = opac[:, None] * torch.exp(torch.clamp_max(power, 0.0))
    passes = valid[:, None] & (power <= 0) & (raw >= config.alpha_min)
    alpha = torch.where(passes, torch.clamp_max(raw, config.alpha_max), torch.zeros_like(raw))

    order = torch.argsort(torch.where(valid, z, torch.full_like(z, float("inf"))), stable=True)
    alpha_s = alpha[order]
    t_incl = torch.cumprod(1.0 - alpha_s, dim=0)
    t_excl = torch.cat([torch.ones_like(t_incl[:1]), t_incl[:-1]], dim=0)
    include = t_incl >= config.transmittance_min
    w_sorted = torch.where(include, alpha_s * t_excl, torch.zeros_like(alpha_s))
    inverse = torch.argsort(order)
    return w_sorted[inverse], (include & passes[order])[inverse], z, center


def rasterize_reference(
    model: GaussianModel,
    camera: Camera,
    background: Tensor | None = None,
    config: RasterConfig | None = None,
) -> dict[str, Tensor]:
    """Render with the dense reference. Returns color [H, W, 3], depth [H, W], alpha [H, W], visible [N]."""
    config = config or RasterConfig()
    w, contrib, z, _ = _dense_weights(model, camera, config)
    h_img, w_img = camera.height, camera.width
    bg = torch.zeros(3, dtype=model.dtype) if background is None else background.to(model.dtype)
    rgb = sh_to_rgb(model.sh, model.means, camera.center.to(model.dtype))
    alpha = w.sum(0)
    color = w.T @ rgb + (1.0 - alpha)[:, None] * bg
    acc_depth = w.T @ z
    covered = alpha > config.depth_alpha_eps
    depth = torch.where(covered, acc_depth / torch.where(covered, alpha, torch.ones_like(alpha)), 0.0)
    return {
        "color": color.reshape(h_img, w_img, 3),
        "depth": depth.reshape(h_img, w_img),
        "alpha": alpha.reshape(h_img, w_img),
        "visible": contrib.any(dim=1),
    }


def trace_reference(
    model: GaussianModel, camera: Camera, mask: Tensor, config: RasterConfig | None = None
) -> dict[str, Tensor]:
    """Per-Gaussian sums of alpha * T * mask [N], contributing pixels [N], of them in mask [N]."""
    config = config or RasterConfig()
    with torch.no_grad():
        w, contrib, _, _ = _dense_weights(model, camera, config)
        m = mask.reshape(-1).to(model.dtype)
        return {
            "weights": w @ m,
            "n_pixels": contrib.sum(1),
            "n_in_mask": (contrib & (m > 0.5)[None]).sum(1),
        }
