"""The 3D Gaussian model: the parameters every module shares."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from scar3d_core.errors import PlyFormatError

SH_C0 = 0.28209479177387814
"""Zeroth-order real spherical harmonic constant: colour = SH_C0 * f_dc + 0.5."""


def num_sh_bases(degree: int) -> int:
    """Number of SH coefficients per channel for a degree 0..3."""
    return (degree + 1) ** 2


def sh_degree_from_bases(k: int) -> int:
    for degree in range(4):
        if num_sh_bases(degree) == k:
            return degree
    raise PlyFormatError(f"{k} SH coefficients per channel is not a degree 0..3 layout (1, 4, 9 or 16)")


@dataclass
class GaussianModel:
    """A 3DGS scene in the raw (unactivated) parametrisation of the reference implementation.

    Activations: quaternions are normalised on use, scales are exp(log_scales), opacities
    are sigmoid(opacity_logits), colours are SH_C0 * sh[:, 0] + 0.5 plus higher-order terms.
    """

    means: Tensor  # [N, 3]
    quats: Tensor  # [N, 4] wxyz, any norm
    log_scales: Tensor  # [N, 3]
    opacity_logits: Tensor  # [N]
    sh: Tensor  # [N, K, 3], K = (degree + 1) ** 2

    def __post_init__(self) -> None:
        n = self.means.shape[0]
        checks = {
            "means": (self.means, (n, 3)),
            "quats": (self.quats, (n, 4)),
            "log_scales": (self.log_scales, (n, 3)),
            "opacity_logits": (self.opacity_logits, (n,)),
        }
        for name, (tensor, shape) in checks.items():
            if tuple(tensor.shape) != shape:
                raise ValueError(f"GaussianModel.{name} must have shape {shape}, got {tuple(tensor.shape)}")
        if self.sh.ndim != 3 or self.sh.shape[0] != n or self.sh.shape[2] != 3:
            raise ValueError(f"GaussianModel.sh must have shape [{n}, K, 3], got {tuple(self.sh.shape)}")
        sh_degree_from_bases(self.sh.shape[1])

    def __len__(self) -> int:
        return self.means.shape[0]

    @property
    def sh_degree(self) -> int:
        return sh_degree_from_bases(self.sh.shape[1])

    @property
    def scales(self) -> Tensor:  # [N, 3]
        return torch.exp(self.log_scales)

    @property
    def opacities(self) -> Tensor:  # [N]
        return torch.sigmoid(self.opacity_logits)

    @property
    def dtype(self) -> torch.dtype:
        return self.means.dtype

    @property
    def device(self) -> torch.device:
        return self.means.device

    def parameters(self) -> dict[str, Tensor]:
        return {
            "means": self.means,
            "quats": self.quats,
            "log_scales": self.log_scales,
            "opacity_logits": self.opacity_logits,
            "sh": self.sh,
        }

    def map(self, fn) -> GaussianModel:
        """A new model with `fn` applied to every parameter tensor."""
        return GaussianModel(**{k: fn(v) for k, v in self.parameters().items()})

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> GaussianModel:
        return self.map(lambda t: t.to(device=device, dtype=dtype))

    def detach(self) -> GaussianModel:
        return self.map(lambda t: t.detach().clone())

    def requires_grad_(self, flag: bool = True) -> GaussianModel:
        for tensor in self.parameters().values():
            tensor.requires_grad_(flag)
        return self

    def subset(self, index: Tensor) -> GaussianModel:
        """The Gaussians selected by a bool mask [N] or an index tensor [M]."""
        return self.map(lambda t: t[index])

    def with_sh_degree(self, degree: int) -> GaussianModel:
        """Truncate or zero-pad the SH coefficients to `degree`."""
        k = num_sh_bases(degree)
        sh = self.sh[:, :k]
        if sh.shape[1] < k:
            pad = torch.zeros(len(self), k - sh.shape[1], 3, dtype=sh.dtype, device=sh.device)
            sh = torch.cat([sh, pad], dim=1)
        return GaussianModel(self.means, self.quats, self.log_scales, self.opacity_logits, sh)

    @staticmethod
    def cat(models: list[GaussianModel]) -> GaussianModel:
        degree = max(m.sh_degree for m in models)
        models = [m.with_sh_degree(degree) for m in models]
        return GaussianModel(
            **{k: torch.cat([m.parameters()[k] for m in models]) for k in models[0].parameters()}
        )


MORTON_BITS = 21
"""Bits per axis of the Morton code `spatial_order` sorts by (3 x 21 bits fit in a uint64)."""


def _spread_bits(v: Tensor) -> Tensor:
    """Each of the low 21 bits of v [N] (int64) moved to every third bit position."""
    v = v & 0x1FFFFF
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):  # fmt: skip
        v = (v | (v << shift)) & mask
    return v


def _grid_cells(means: Tensor) -> Tensor:
    """Points [N, 3] as integer cells [N, 3] of a 2^MORTON_BITS grid over their bounding box."""
    lo = means.min(dim=0).values
    span = (means.max(dim=0).values - lo).clamp_min(torch.finfo(means.dtype).tiny)
    cells = (1 << MORTON_BITS) - 1
    return ((means - lo) / span * cells).round().long().clamp(0, cells)


def morton_codes(means: Tensor) -> Tensor:
    """Morton (Z-order) codes [N] int64 of points [N, 3], quantised over their bounding box."""
    q = _grid_cells(means)
    return _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << 1) | (_spread_bits(q[:, 2]) << 2)


def morton_codes_reference(means: Tensor) -> Tensor:
    """`morton_codes` bit by bit (slow; for tests of the interleaving)."""
    codes = []
    for point in _grid_cells(means).tolist():
        code = 0
        for bit in range(MORTON_BITS):
            for axis in range(3):
                code |= ((point[axis] >> bit) & 1) << (3 * bit + axis)
        codes.append(code)
    return torch.tensor(codes, dtype=torch.int64)


def spatial_order(model: GaussianModel) -> GaussianModel:
    """The same Gaussians sorted along a Morton curve of their means, so that Gaussians near each
    other in space are near each other in the file. A local change (removing or re-fitting one
    region) then touches a few contiguous runs of a stored PLY rather than records all through it,
    and content-addressed storage (`service.versionstore`) shares the rest between versions."""
    if len(model) == 0:
        return model
    order = torch.argsort(morton_codes(model.means.detach()), stable=True)
    return model.subset(order)
