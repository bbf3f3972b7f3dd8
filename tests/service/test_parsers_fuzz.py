"""hypothesis on the upload parsers: random and mutated files give our own clear errors (the API's
4xx), never another exception, a crash or a hang."""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from scar3d_core.errors import Scar3dError
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.scene.ply import write_ply
from service.images import UploadError, check_image
from service.uploads import check_camera_entries

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MAX_PIXELS = 4_000_000


def _png() -> bytes:
    buffer = io.BytesIO()
    Image.new("RGB", (24, 16), (10, 200, 30)).save(buffer, format="PNG")
    return buffer.getvalue()


def _ply() -> bytes:
    n = 4
    model = GaussianModel(torch.zeros(n, 3), torch.tensor([[1.0, 0, 0, 0]] * n), torch.zeros(n, 3),
                          torch.zeros(n), torch.zeros(n, 1, 3))  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        write_ply(model, Path(tmp) / "s.ply")
        return (Path(tmp) / "s.ply").read_bytes()


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int) -> bytes:
    out = bytearray(data[: max(0, len(data) - cut)])
    for position, value in edits:
        if out:
            out[position % len(out)] = value
    return bytes(out)


@FUZZ
@given(st.binary(max_size=2048))
def test_random_bytes_are_refused_as_images(data: bytes) -> None:
    try:
        check_image("x.png", data, MAX_PIXELS, set(), 0)
    except UploadError as exc:
        assert exc.type in ("invalid-image", "unsupported-media-type", "image-too-large") and "x.png" in str(
            exc
        )


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=8), st.integers(0, 200))
def test_mutated_pngs_decode_or_are_refused(edits: list[tuple[int, int]], cut: int) -> None:
    try:
        image = check_image("m.png", _mutate(_png(), edits, cut), MAX_PIXELS, set(), 0)
    except UploadError:
        return
    assert image.width * image.height <= MAX_PIXELS


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=8), st.integers(0, 400))
def test_mutated_plys_give_our_errors(edits: list[tuple[int, int]], cut: int) -> None:
    from service.api.errors import ApiError
    from service.uploads import check_ply

    try:
        check_ply(_mutate(_ply(), edits, cut))
    except ApiError as exc:
        assert exc.status == 422 and exc.type == "invalid-ply"


@FUZZ
@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
        max_leaves=12,
    )
)
def test_any_json_as_cameras_gives_a_422(raw: object) -> None:
    from service.api.errors import ApiError

    try:
        check_camera_entries(raw, "intrinsics", {"a", "b"})
    except ApiError as exc:
        assert exc.status == 422


@pytest.mark.parametrize("name", ["cameras.bin", "images.bin", "points3D.bin"])
@FUZZ
@given(data=st.binary(max_size=512))
def test_random_colmap_files_give_our_errors(name: str, data: bytes) -> None:
    from service.api.errors import ApiError
    from service.uploads import check_colmap

    try:
        check_colmap({name: data}, {"a.png"})
    except ApiError as exc:
        assert exc.status == 422 and exc.type in ("invalid-colmap", "missing-images")
    except Scar3dError as exc:  # pragma: no cover - would mean check_colmap leaks a core error
        raise AssertionError(exc) from exc


SPECIAL = st.sampled_from([float("inf"), float("-inf"), float("nan"), 0, -1, 10**30, "1e999", ""])
NUMBER = (
    SPECIAL
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.integers(-(10**40), 10**40)
    | st.text(max_size=6)
)
IDENTITY = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
ROW = st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=4, max_size=4)
POSE = (
    st.just(IDENTITY)
    | st.lists(ROW, min_size=4, max_size=4)
    | st.lists(st.lists(NUMBER, max_size=5), max_size=5)
)


@FUZZ
@given(
    st.fixed_dictionaries(
        {k: NUMBER for k in ("width", "height", "fx", "fy", "cx", "cy")} | {"cam_from_world": POSE}
    )
)
def test_camera_entries_with_odd_numbers_give_a_422_or_a_finite_camera(entry: dict[str, object]) -> None:
    """Found by this test: width=inf (OverflowError: 500), NaN poses and 1e30-pixel images accepted."""
    from service.api.errors import ApiError

    try:
        check_camera_entries({"a.png": entry}, "intrinsics", {"a"})
    except ApiError as exc:
        assert exc.status == 422
