"""PLY I/O in the layout of the reference 3DGS implementation.

The reference writer stores, per vertex and as float32, in this order:
``x y z nx ny nz f_dc_0..2 f_rest_0..(3*(K-1)-1) opacity scale_0..2 rot_0..3``.
``f_rest`` is channel-major (all red coefficients 1..K-1, then green, then blue); ``opacity``
is the logit, ``scale_*`` are log-scales and ``rot_*`` a wxyz quaternion. Readers look
fields up by name, so files with extra properties (colours, normals) or another order load.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scar3d_core.errors import PlyFormatError
from scar3d_core.scene.gaussians import GaussianModel, num_sh_bases, sh_degree_from_bases

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip

_REQUIRED = (
    ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity"]
    + [f"scale_{i}" for i in range(3)]
    + [f"rot_{i}" for i in range(4)]
)


def write_ply(model: GaussianModel, path: str | os.PathLike[str]) -> None:
    """Write `model` as a binary little-endian 3DGS PLY (float32, normals zero)."""
    n, k = len(model), model.sh.shape[1]
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(3 * (k - 1))]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    sh = model.sh.detach().cpu().float()
    columns = [
        model.means.detach().cpu().float(),
        torch.zeros(n, 3),
        sh[:, 0, :],
        sh[:, 1:, :].transpose(1, 2).reshape(n, -1),  # channel-major, as the reference
        model.opacity_logits.detach().cpu().float()[:, None],
        model.log_scales.detach().cpu().float(),
        model.quats.detach().cpu().float(),
    ]
    data = torch.cat(columns, dim=1).numpy().astype("<f4")
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property float {name}" for name in names]
    header.append("end_header")
    tmp = Path(f"{os.fspath(path)}.tmp")
    with open(tmp, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(np.ascontiguousarray(data).tobytes())
    os.replace(tmp, path)


def read_ply(path: str | os.PathLike[str], dtype: torch.dtype = torch.float32) -> GaussianModel:
    """Read a 3DGS PLY written by us or by any trainer that uses the reference layout.

    Raises:
        PlyFormatError: the file is not a PLY, is truncated, or lacks the 3DGS fields.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise PlyFormatError(f"cannot read {path}: {exc.strerror}") from exc
    if not raw.startswith(b"ply"):
        raise PlyFormatError(f"{path} is not a PLY file (it does not start with 'ply')")
    end = raw.find(b"end_header")
    if end < 0:
        raise PlyFormatError(f"{path}: PLY header has no 'end_header'")
    body_start = raw.index(b"\n", end) + 1
    header = raw[:end].decode("ascii", errors="replace").splitlines()
    fmt, count, fields = _parse_header(header, path)
    values = _read_vertices(raw[body_start:], fmt, count, fields, path)

    missing = [name for name in _REQUIRED if name not in values]
    if missing:
        raise PlyFormatError(
            f"{path} is a PLY but not a 3D Gaussian Splatting file: missing {', '.join(missing)}. "
            "Export the scene from a 3DGS trainer "
            "(reference layout: x y z f_dc_* f_rest_* opacity scale_* rot_*)."
        )
    rest_names = sorted(
        (name for name in values if name.startswith("f_rest_")), key=lambda s: int(s.split("_")[-1])
    )
    if len(rest_names) % 3:
        raise PlyFormatError(f"{path}: {len(rest_names)} f_rest_* fields is not a multiple of 3")
    k = 1 + len(rest_names) // 3
    sh_degree_from_bases(k)
    if [int(s.split("_")[-1]) for s in rest_names] != list(range(len(rest_names))):
        raise PlyFormatError(f"{path}: f_rest_* fields are not numbered 0..{len(rest_names) - 1}")

    def stack(names: list[str]) -> torch.Tensor:
        return torch.from_numpy(np.stack([values[n].astype(np.float64) for n in names], axis=1)).to(dtype)

    n = count
    dc = stack(["f_dc_0", "f_dc_1", "f_dc_2"])[:, None, :]
    if k > 1:
        rest = stack(rest_names).reshape(n, 3, k - 1).transpose(1, 2)
        sh = torch.cat([dc, rest], dim=1)
    else:
        sh = dc
    model = GaussianModel(
        means=stack(["x", "y", "z"]),
        quats=stack([f"rot_{i}" for i in range(4)]),
        log_scales=stack([f"scale_{i}" for i in range(3)]),
        opacity_logits=stack(["opacity"])[:, 0],
        sh=sh.contiguous(),
    )
    if not all(torch.isfinite(t).all() for t in model.parameters().values()):
        raise PlyFormatError(f"{path}: contains NaN or infinite values")
    return model


def _parse_header(lines: list[str], path: Path) -> tuple[str, int, list[tuple[str, str]]]:
    fmt = ""
    count = -1
    fields: list[tuple[str, str]] = []
    element = None
    for line in lines[1:]:
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            element = parts[1]
            if element == "vertex":
                count = int(parts[2])
            elif count < 0:
                raise PlyFormatError(f"{path}: element {element!r} before 'vertex' is not supported")
        elif parts[0] == "property" and element == "vertex":
            if parts[1] == "list":
                raise PlyFormatError(f"{path}: list properties on vertices are not a 3DGS layout")
            if parts[1] not in _PLY_TYPES:
                raise PlyFormatError(f"{path}: unknown PLY property type {parts[1]!r}")
            fields.append((parts[2], _PLY_TYPES[parts[1]]))
    if count < 0:
        raise PlyFormatError(f"{path}: PLY has no vertex element")
    if fmt not in ("binary_little_endian", "binary_big_endian", "ascii"):
        raise PlyFormatError(f"{path}: unsupported PLY format {fmt!r}")
    return fmt, count, fields


def _read_vertices(
    body: bytes, fmt: str, count: int, fields: list[tuple[str, str]], path: Path
) -> dict[str, np.ndarray]:
    if fmt == "ascii":
        rows = re.split(rb"\s+", body.strip())
        need = count * len(fields)
        if len(rows) < need:
            raise PlyFormatError(f"{path}: ascii PLY is truncated ({len(rows)} of {need} values)")
        values = np.array(rows[:need], dtype=np.float64).reshape(count, len(fields))
        return {name: values[:, i] for i, (name, _) in enumerate(fields)}
    order = "<" if fmt == "binary_little_endian" else ">"
    dtype = np.dtype([(name, order + code) for name, code in fields])
    need = dtype.itemsize * count
    if len(body) < need:
        raise PlyFormatError(f"{path}: PLY is truncated ({len(body)} of {need} bytes of vertex data)")
    records: Any = np.frombuffer(body, dtype=dtype, count=count)
    return {name: records[name] for name, _ in fields}


__all__ = ["read_ply", "write_ply", "num_sh_bases"]
