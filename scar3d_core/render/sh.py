"""Real spherical harmonics up to degree 3, in the basis and sign convention of the reference 3DGS."""

from __future__ import annotations

import torch
from torch import Tensor

from scar3d_core.scene.gaussians import SH_C0

SH_C1 = 0.4886025119029199
SH_C2 = (
    1.0925484305920792,
    -1.0925484305920792,
    0.31539156525252005,
    -1.0925484305920792,
    0.5462742152960396,
)
SH_C3 = (
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
)


def sh_basis(dirs: Tensor, degree: int) -> Tensor:
    """Evaluate the SH basis functions.

    Args:
        dirs: [N, 3] unit view directions (camera centre -> Gaussian).
        degree: 0..3.
    Returns:
        [N, (degree + 1) ** 2]
    """
    x, y, z = dirs.unbind(-1)
    out = [torch.full_like(x, SH_C0)]
    if degree >= 1:
        out += [-SH_C1 * y, SH_C1 * z, -SH_C1 * x]
    if degree >= 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out += [
            SH_C2[0] * xy,
            SH_C2[1] * yz,
            SH_C2[2] * (2.0 * zz - xx - yy),
            SH_C2[3] * xz,
            SH_C2[4] * (xx - yy),
        ]
    if degree >= 3:
        out += [
            SH_C3[0] * y * (3.0 * xx - yy),
            SH_C3[1] * xy * z,
            SH_C3[2] * y * (4.0 * zz - xx - yy),
            SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
            SH_C3[4] * x * (4.0 * zz - xx - yy),
            SH_C3[5] * z * (xx - yy),
            SH_C3[6] * x * (xx - 3.0 * yy),
        ]
    return torch.stack(out, dim=-1)


def sh_to_rgb(sh: Tensor, means: Tensor, camera_center: Tensor) -> Tensor:
    """View-dependent colour of each Gaussian seen from `camera_center`, clamped at 0 as the reference.

    Args:
        sh: [N, K, 3], means: [N, 3], camera_center: [3].
    Returns:
        [N, 3]
    """
    k = sh.shape[1]
    degree = round(k**0.5) - 1
    if degree == 0:
        rgb = SH_C0 * sh[:, 0, :]
    else:
        dirs = means - camera_center
        dirs = dirs / dirs.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(dirs.dtype).tiny)
        rgb = torch.einsum("nk,nkc->nc", sh_basis(dirs, degree), sh)
    return torch.clamp_min(rgb + 0.5, 0.0)
