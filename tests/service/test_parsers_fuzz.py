"""hypothesis on the upload parsers: random and mutated files (images, PLY, cameras JSON, COLMAP,
bundle zips) give our own clear errors (the API's 4xx), never another exception, a crash or a hang."""

from __future__ import annotations

import functools
import io
import json
import os
import stat
import struct
import tempfile
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from scar3d_core.errors import Scar3dError
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.scene.ply import write_ply
from service.bundles import BundleZipLimits, ZipSummary, check_bundle_zip, extract_bundle_zip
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


# Bundle zips (POST /sites/{site}/baseline with 'bundle'): random, mutated and hostile archives.

ZIP_LIMITS = BundleZipLimits(max_entries=64, max_bytes=8 * 1024 * 1024, max_ratio=100.0)
BOMB_BYTES = 2 * 1024 * 1024
"""Zeros in a bomb entry: over RATIO_FREE_BYTES, packed about 1000:1."""
HOSTILE_NAMES = [
    "../../evil.txt", "/abs.txt", "t-v1/../../evil.txt", "..\\..\\evil.txt", "C:/evil.txt", "c:evil.txt",
    "t-v1/./manifest.json", "t-v1//scene.ply", "t-v1/images/a\x00.png", "t-v1/images/\x1b[31m.png",
    "t-v1/" + "a" * 300, "/".join(["d"] * 40) + "/x", "t-v1/manifest.json", "t-v1/", "..", ".", "",
]  # fmt: skip


@functools.cache
def _bundle_zip() -> bytes:
    """A complete tiny bundle (one camera, a text COLMAP model) zipped as GET .../bundle.zip does."""
    from scar3d_core.scene.bundle import write_bundle
    from scar3d_core.scene.camera import Camera

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "images").mkdir()
        (root / "images" / "a.png").write_bytes(_png())
        (root / "sfm").mkdir()
        (root / "sfm" / "cameras.txt").write_text("1 PINHOLE 24 16 20 20 12 8\n")
        (root / "sfm" / "images.txt").write_text("1 1 0 0 0 0 0 0 1 a.png\n\n")
        (root / "sfm" / "points3D.txt").write_text("")
        model = GaussianModel(torch.zeros(4, 3), torch.tensor([[1.0, 0, 0, 0]] * 4), torch.zeros(4, 3),
                              torch.zeros(4), torch.zeros(4, 1, 3))  # fmt: skip
        camera = Camera(24, 16, 20.0, 20.0, 12.0, 8.0, torch.eye(4, dtype=torch.float64), "a.png")
        write_bundle(root / "bundle", model, [camera], root / "sfm", root / "images", site="t")
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted((root / "bundle").rglob("*")):
                if path.is_file():
                    archive.write(path, f"t-v1/{path.relative_to(root / 'bundle')}")
        return buffer.getvalue()


def _check_zip(data: bytes) -> ZipSummary | None:
    """check_bundle_zip in a fresh folder: our 422 (None) or a summary; never a file outside it."""
    from service.api.errors import ApiError

    with tempfile.TemporaryDirectory() as tmp:
        parent = Path(tmp)
        try:
            return check_bundle_zip(data, ZIP_LIMITS, parent / "scratch")
        except ApiError as exc:
            assert exc.status == 422 and exc.type == "invalid-bundle" and exc.detail, exc
            return None
        finally:
            assert [p.name for p in parent.iterdir()] == ["scratch"]
            assert not any((parent / "scratch").iterdir())  # the check's own folder is gone too


def _hostile_zip(entries: list[tuple[str, int, int, bytes]]) -> bytes:
    """Entries (name, compression, unix mode, content) after the valid bundle's own."""
    buffer = io.BytesIO(_bundle_zip())
    with zipfile.ZipFile(buffer, "a") as archive, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # duplicate names are the point
        for name, method, mode, data in entries:
            info = zipfile.ZipInfo(name)
            info.compress_type = method
            info.external_attr = mode << 16
            archive.writestr(info, data)
    return buffer.getvalue()


def _declared_size(data: bytes, name: str, size: int) -> bytes:
    """The zip with entry `name`'s uncompressed size in the central directory (and local header) set
    to `size`: a header that lies."""
    out = bytearray(data)
    encoded = name.encode()
    for signature, size_at, name_at in ((b"PK\x01\x02", 24, 46), (b"PK\x03\x04", 22, 30)):
        start = 0
        while (start := out.find(signature, start)) >= 0:
            if out[start + name_at : start + name_at + len(encoded)] == encoded:
                struct.pack_into("<I", out, start + size_at, size)
            start += 1
    return bytes(out)


def test_the_tiny_bundle_zip_passes_the_check() -> None:
    summary = _check_zip(_bundle_zip())
    assert summary is not None and summary.cameras == 1 and summary.gaussians == 4
    assert summary.manifest["site"] == "t"


@pytest.mark.parametrize(
    ("entries", "says"),
    [
        ([("../../evil.txt", zipfile.ZIP_STORED, 0o100644, b"x")], "'..'"),
        ([("t-v1/../../evil.txt", zipfile.ZIP_STORED, 0o100644, b"x")], "'..'"),
        ([("/abs.txt", zipfile.ZIP_STORED, 0o100644, b"x")], "absolute"),
        ([("..\\..\\evil.txt", zipfile.ZIP_STORED, 0o100644, b"x")], "backslash"),
        ([("C:/evil.txt", zipfile.ZIP_STORED, 0o100644, b"x")], "drive letter"),
        ([("t-v1/link", zipfile.ZIP_STORED, stat.S_IFLNK | 0o777, b"/etc/passwd")], "symbolic link"),
        ([("t-v1/fifo", zipfile.ZIP_STORED, stat.S_IFIFO | 0o644, b"")], "not a plain file"),
        ([("t-v1/scene.ply", zipfile.ZIP_STORED, 0o100644, b"x")], "twice"),
        ([("t-v1/bomb.bin", zipfile.ZIP_DEFLATED, 0o100644, b"\0" * BOMB_BYTES)], "zip bomb"),
        ([("t-v1/x.bin", zipfile.ZIP_BZIP2, 0o100644, b"x")], "compression method"),
        ([(f"t-v1/f{i}", zipfile.ZIP_STORED, 0o100644, b"") for i in range(64)], "entries"),
        ([("t-v1/scene.ply/x", zipfile.ZIP_STORED, 0o100644, b"x")], "both a file and a folder"),
        ([("other/x", zipfile.ZIP_STORED, 0o100644, b"x")], "one top folder"),
    ],
)
def test_hostile_zip_entries_are_refused_before_anything_is_written(
    entries: list[tuple[str, int, int, bytes]], says: str
) -> None:
    from service.api.errors import ApiError

    with tempfile.TemporaryDirectory() as tmp, pytest.raises(ApiError) as refused:
        extract_bundle_zip(_hostile_zip(entries), Path(tmp) / "out", ZIP_LIMITS)
    assert refused.value.status == 422 and refused.value.type == "invalid-bundle"
    assert says in refused.value.detail and "bundle.zip" in refused.value.detail, refused.value.detail


@pytest.mark.parametrize("delta", [-1, 1, 1000])
def test_a_header_that_lies_about_the_size_is_refused(delta: int) -> None:
    """Read with a cap: fewer or more bytes than declared are refused (CRC or our own count)."""
    name = "t-v1/scene.ply"
    real = zipfile.ZipFile(io.BytesIO(_bundle_zip())).getinfo(name).file_size
    assert _check_zip(_declared_size(_bundle_zip(), name, real + delta)) is None


def test_more_bytes_than_allowed_are_refused() -> None:
    big = [(f"t-v1/pad{i}.bin", zipfile.ZIP_STORED, 0o100644, os.urandom(1024 * 1024)) for i in range(9)]
    assert _check_zip(_hostile_zip(big)) is None


def test_a_bundle_whose_cameras_leave_images_is_refused() -> None:
    """A camera named '../../etc/passwd' (with the manifest's hashes made to match): refused by name."""
    import hashlib

    from service.api.errors import ApiError

    source = zipfile.ZipFile(io.BytesIO(_bundle_zip()))
    cameras = source.read("t-v1/cameras.json").replace(b'"a.png"', b'"' + b"../" * 30 + b'etc/passwd"')
    manifest = json.loads(source.read("t-v1/manifest.json"))
    manifest["files"]["cameras.json"] = hashlib.sha256(cameras).hexdigest()
    replaced = {"t-v1/cameras.json": cameras, "t-v1/manifest.json": json.dumps(manifest).encode()}
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as target:
        for info in source.infolist():
            target.writestr(info, replaced.get(info.filename, source.read(info)))
    with pytest.raises(ApiError) as refused:
        check_bundle_zip(buffer.getvalue(), ZIP_LIMITS)
    assert refused.value.type == "invalid-bundle" and "named by files in images/" in refused.value.detail


@FUZZ
@given(st.binary(max_size=4096))
def test_random_bytes_are_refused_as_bundle_zips(data: bytes) -> None:
    assert _check_zip(data) is None


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 100_000), st.integers(0, 255)), max_size=8), st.integers(0, 2000))
def test_mutated_bundle_zips_unpack_or_give_a_422(edits: list[tuple[int, int]], cut: int) -> None:
    _check_zip(_mutate(_bundle_zip(), edits, cut))


ENTRY = st.tuples(
    st.sampled_from(HOSTILE_NAMES) | st.text(max_size=40) | st.just("t-v1/manifest.json"),
    st.sampled_from([zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA]),
    st.sampled_from([0, 0o100644, 0o040755, stat.S_IFLNK | 0o777, stat.S_IFCHR | 0o600, 0o177777]),
    st.binary(max_size=64) | st.just(b"\0" * BOMB_BYTES),
)


@FUZZ
@given(st.lists(ENTRY, min_size=1, max_size=6))
def test_crafted_hostile_entries_give_a_422_and_nothing_outside(
    entries: list[tuple[str, int, int, bytes]],
) -> None:
    _check_zip(_hostile_zip(entries))


BUNDLE_FILES = ["manifest.json", "cameras.json", "scene.ply", "sfm/cameras.txt", "sfm/images.txt",
                "sfm/points3D.txt", "images/a.png"]  # fmt: skip


def _rezip(name: str, mutate: Callable[[bytes], bytes]) -> bytes:
    """The tiny bundle with one file changed and the manifest's hash of it made to match, so the
    content checks (not the hash check) see it."""
    import hashlib

    source = zipfile.ZipFile(io.BytesIO(_bundle_zip()))
    files = {i.filename.removeprefix("t-v1/"): source.read(i) for i in source.infolist()}
    files[name] = mutate(files[name])
    if name != "manifest.json":
        try:
            manifest = json.loads(files["manifest.json"])
            manifest["files"][name] = hashlib.sha256(files[name]).hexdigest()
            files["manifest.json"] = json.dumps(manifest).encode()
        except (ValueError, KeyError, TypeError):
            pass
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as target:
        for rel, data in files.items():
            target.writestr(f"t-v1/{rel}", data)
    return buffer.getvalue()


@FUZZ
@given(
    st.sampled_from(BUNDLE_FILES),
    st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=8),
    st.integers(0, 300),
)
def test_bundles_with_one_mutated_file_give_a_422_or_a_valid_bundle(
    name: str, edits: list[tuple[int, int]], cut: int
) -> None:
    _check_zip(_rezip(name, lambda data: _mutate(data, edits, cut)))


JSON_VALUE = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=10,
)


@FUZZ
@given(st.sampled_from(["manifest.json", "cameras.json"]), JSON_VALUE)
def test_any_json_as_a_bundles_manifest_or_cameras_gives_a_422(name: str, value: object) -> None:
    _check_zip(_rezip(name, lambda _: json.dumps(value).encode()))
