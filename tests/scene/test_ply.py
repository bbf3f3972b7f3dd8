from pathlib import Path

import numpy as np
import pytest
import torch

from scar3d_core.errors import PlyFormatError
from scar3d_core.scene import GaussianModel, read_ply, write_ply


def _model(n: int, degree: int, seed: int = 0) -> GaussianModel:
    gen = torch.Generator().manual_seed(seed)
    k = (degree + 1) ** 2
    return GaussianModel(
        torch.randn(n, 3, generator=gen),
        torch.randn(n, 4, generator=gen),
        torch.randn(n, 3, generator=gen),
        torch.randn(n, generator=gen),
        torch.randn(n, k, 3, generator=gen),
    )


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_round_trip_is_lossless(tmp_path: Path, degree: int) -> None:
    model = _model(50, degree)
    write_ply(model, tmp_path / "s.ply")
    back = read_ply(tmp_path / "s.ply")
    assert back.sh_degree == degree
    for name, value in model.parameters().items():
        assert torch.equal(back.parameters()[name], value), name


def _reference_ply(path: Path, fields: dict[str, np.ndarray], fmt: str = "binary_little_endian") -> None:
    """A PLY laid out as the reference 3DGS `save_ply` does (plyfile, float32 vertex properties)."""
    names = list(fields)
    n = len(next(iter(fields.values())))
    header = ["ply", f"format {fmt} 1.0", f"element vertex {n}"]
    header += [f"property float {name}" for name in names] + ["end_header"]
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode())
        if fmt == "ascii":
            for i in range(n):
                f.write((" ".join(repr(float(fields[name][i])) for name in names) + "\n").encode())
        else:
            order = "<" if fmt == "binary_little_endian" else ">"
            table = np.empty(n, dtype=[(name, order + "f4") for name in names])
            for name in names:
                table[name] = fields[name]
            f.write(table.tobytes())


def _reference_fields(n: int) -> dict[str, np.ndarray]:
    # The published field list: x y z nx ny nz f_dc_0..2 f_rest_0..44 opacity scale_0..2 rot_0..3.
    # f_rest_i holds coefficient 1 + i % 15 of channel i // 15 (features_rest transposed to [N, 3, 15]).
    idx = np.arange(n, dtype=np.float32)
    fields = {"x": idx, "y": idx + 0.25, "z": -idx, "nx": 0 * idx, "ny": 0 * idx, "nz": 0 * idx}
    for c in range(3):
        fields[f"f_dc_{c}"] = idx * 0 + c
    for i in range(45):
        channel, coeff = divmod(i, 15)
        fields[f"f_rest_{i}"] = idx * 0 + 100 * channel + coeff + 1
    fields["opacity"] = idx * 0 - 0.5
    for i in range(3):
        fields[f"scale_{i}"] = idx * 0 - 3.0 - i
    for i in range(4):
        fields[f"rot_{i}"] = idx * 0 + (1.0 if i == 0 else 0.1 * i)
    return fields


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_reads_a_reference_3dgs_file(tmp_path: Path, fmt: str) -> None:
    _reference_ply(tmp_path / "ref.ply", _reference_fields(4), fmt)
    model = read_ply(tmp_path / "ref.ply")
    assert len(model) == 4 and model.sh_degree == 3
    assert torch.equal(model.means[2], torch.tensor([2.0, 2.25, -2.0]))
    assert torch.equal(model.sh[0, 0], torch.tensor([0.0, 1.0, 2.0]))
    # coefficient 5 of green is f_rest_{15 + 4}
    assert model.sh[1, 5, 1].item() == 105.0 and model.sh[3, 15, 2].item() == 215.0
    assert model.opacity_logits[0].item() == -0.5
    assert torch.equal(model.log_scales[0], torch.tensor([-3.0, -4.0, -5.0]))
    assert torch.allclose(model.quats[0], torch.tensor([1.0, 0.1, 0.2, 0.3]))


def test_our_file_has_the_reference_layout(tmp_path: Path) -> None:
    model = _model(3, 3)
    write_ply(model, tmp_path / "ours.ply")
    raw = (tmp_path / "ours.ply").read_bytes()
    header = raw[: raw.index(b"end_header")].decode().splitlines()
    props = [line.split()[2] for line in header if line.startswith("property")]
    expected = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    expected += [f"f_rest_{i}" for i in range(45)] + ["opacity", "scale_0", "scale_1", "scale_2"]
    expected += ["rot_0", "rot_1", "rot_2", "rot_3"]
    assert props == expected
    body = np.frombuffer(raw[raw.index(b"end_header") + len(b"end_header\n") :], dtype="<f4").reshape(3, -1)
    # Channel-major f_rest: f_rest_0 is red coefficient 1, f_rest_15 green coefficient 1.
    assert body[1, 9] == model.sh[1, 1, 0].item() and body[1, 9 + 15] == model.sh[1, 1, 1].item()


def test_extra_properties_and_other_order_load(tmp_path: Path) -> None:
    fields = _reference_fields(2)
    shuffled = {"red": np.ones(2, np.float32), **dict(reversed(list(fields.items())))}
    _reference_ply(tmp_path / "odd.ply", shuffled)
    assert torch.equal(read_ply(tmp_path / "odd.ply").sh, read_ply_from(tmp_path, fields).sh)


def read_ply_from(tmp_path: Path, fields: dict[str, np.ndarray]) -> GaussianModel:
    _reference_ply(tmp_path / "plain.ply", fields)
    return read_ply(tmp_path / "plain.ply")


def test_not_a_3dgs_file_is_a_clear_error(tmp_path: Path) -> None:
    mesh = tmp_path / "mesh.ply"
    _reference_ply(
        mesh,
        {"x": np.zeros(3, np.float32), "y": np.zeros(3, np.float32), "z": np.zeros(3, np.float32)},
    )
    with pytest.raises(PlyFormatError, match="not a 3D Gaussian Splatting file: missing f_dc_0"):
        read_ply(mesh)
    (tmp_path / "img.png").write_bytes(b"\x89PNG\r\n\x1a\n....")
    with pytest.raises(PlyFormatError, match="not a PLY file"):
        read_ply(tmp_path / "img.png")
    good = tmp_path / "good.ply"
    write_ply(_model(10, 1), good)
    (tmp_path / "cut.ply").write_bytes(good.read_bytes()[:-7])
    with pytest.raises(PlyFormatError, match="truncated"):
        read_ply(tmp_path / "cut.ply")
    with pytest.raises(PlyFormatError, match="cannot read"):
        read_ply(tmp_path / "missing.ply")
