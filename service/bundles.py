"""Scene version bundles as local folders: read in place from a local store, else downloaded once
into the scratch cache (versions never change after their commit); as zips: written for download,
checked and unpacked safely for an import."""

from __future__ import annotations

import io
import json
import re
import shutil
import stat
import struct
import tempfile
import threading
import zipfile
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from tempfile import SpooledTemporaryFile
from typing import IO, Any

from service.api.errors import ApiError
from service.config import Settings
from service.storage import Storage
from service.versionstore import FILES, StoredVersion, materialize, read_files

SPOOL_BYTES = 32 * 1024 * 1024
"""A bundle.zip is built in memory up to this size, on disk beyond it."""
LOADED_BUNDLES = 4
"""Bundles kept loaded in the API process for renders."""
STORED_SUFFIXES = {".png", ".jpg", ".jpeg", ".webp", ".npz"}
"""Already compressed: stored in the zip as they are."""

_lock = threading.Lock()
_loaded: OrderedDict[str, Any] = OrderedDict()


MATERIALIZED_BUNDLES = 8
"""Bundles the API process keeps written out in its scratch folder (for renders), newest used."""


def bundle_folder(storage: Storage, location: str, folder: Path) -> Path:
    """The version's bundle as a local folder: read in place when it is a plain folder on a local
    store, else written into `folder` (its files assembled from their chunks)."""
    local = storage.local_path(location)
    if local is not None and read_files(storage, location) is None:
        return local
    if not folder.is_dir():
        materialize(storage, location, folder)
    return folder


def local_bundle(settings: Settings, storage: Storage, location: str) -> Path:
    """The version's bundle in the API's scratch cache (the least recently used ones dropped)."""
    cache = Path(settings.scratch_dir) / "bundles"
    folder = bundle_folder(storage, location, cache / location.replace("/", "_"))
    if folder.is_relative_to(cache):
        folder.touch()
        kept = sorted((p for p in cache.iterdir() if p.is_dir() and not p.name.startswith(".")),
                      key=lambda p: p.stat().st_mtime, reverse=True)  # fmt: skip
        for old in kept[MATERIALIZED_BUNDLES:]:
            shutil.rmtree(old, ignore_errors=True)
    return folder


def loaded_bundle(settings: Settings, storage: Storage, location: str) -> Any:
    """The `scar3d_core` Bundle (model and cameras loaded), a few kept in memory."""
    from scar3d_core.scene.bundle import load_bundle

    with _lock:
        if location in _loaded:
            _loaded.move_to_end(location)
            return _loaded[location]
    bundle = load_bundle(local_bundle(settings, storage, location))
    with _lock:
        _loaded[location] = bundle
        while len(_loaded) > LOADED_BUNDLES:
            _loaded.popitem(last=False)
    return bundle


def zip_bundle(storage: Storage, location: str, folder: str) -> IO[bytes]:
    """The bundle as a zip (entries under `folder/`), rewound, in a spooled temporary file."""
    out: IO[bytes] = SpooledTemporaryFile(max_size=SPOOL_BYTES)  # noqa: SIM115 - returned to the caller
    with zipfile.ZipFile(out, "w") as archive:
        version = StoredVersion.open(storage, location)
        for rel in version.listing():
            if rel.startswith(".") or "/." in rel or rel == FILES:
                continue
            info = zipfile.ZipInfo(f"{folder}/{rel}")
            info.compress_type = (
                zipfile.ZIP_STORED if Path(rel).suffix.lower() in STORED_SUFFIXES else zipfile.ZIP_DEFLATED
            )
            with archive.open(info, "w", force_zip64=True) as dst:
                for piece in version.iter_file(rel):
                    dst.write(piece)
    out.seek(0)
    return out


# Importing a bundle.zip (POST /sites/{site}/baseline with a 'bundle' field): every entry checked
# before anything is written, then read with a cap, then the unpacked folder checked as a bundle.

BUNDLE_EXPANSION = 4
"""Unset `max_bundle_bytes`: a bundle.zip may unpack to this many times `max_upload_bytes`."""
RATIO_FREE_BYTES = 1024 * 1024
"""Entries that unpack to at most this many bytes are not held to the compression-ratio limit."""
MAX_ENTRY_DEPTH = 16
"""Most folder levels of an entry's path."""
MAX_COMPONENT_BYTES = 255
"""Longest file or folder name of an entry (UTF-8 bytes; the file system's limit)."""
READ_CHUNK = 1024 * 1024
"""Entries are unpacked this many bytes at a time."""
ACCEPTED_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}
"""Compression methods an imported zip may use (what GET .../bundle.zip writes)."""
UNSAFE_CHARACTERS = re.compile(r"[\x00-\x1f\x7f\\:]")
"""Control characters, backslashes and drive-letter colons are refused in entry names."""
ENCRYPTED_FLAG = 0x1
"""General-purpose bit 0 of a zip entry: the entry is encrypted."""
UNIX_MODE_SHIFT = 16
"""A Unix zip stores the entry's st_mode in the high 16 bits of its external attributes."""
MANIFEST = "manifest.json"
BUNDLE_ZIP = "bundle.zip"
"""Name of an imported zip among its batch's files."""
WHAT_TO_SEND = "send a bundle.zip as GET /v1/sites/{site}/versions/{n}/bundle.zip gives it"


@dataclass(frozen=True)
class BundleZipLimits:
    """What an imported bundle.zip may hold (from the `max_bundle_*` settings)."""

    max_entries: int
    """Most entries (files and folders)."""
    max_bytes: int
    """Largest total unpacked size of the files."""
    max_ratio: float
    """Largest unpacked/packed ratio of an entry over RATIO_FREE_BYTES (higher: a zip bomb)."""
    max_image_pixels: int = 50_000_000
    """Largest image (width x height) in images/; checked before decoding, like an upload's."""

    @classmethod
    def from_settings(cls, settings: Settings) -> BundleZipLimits:
        max_bytes = settings.max_bundle_bytes or BUNDLE_EXPANSION * settings.max_upload_bytes
        return cls(
            settings.max_bundle_entries, max_bytes, settings.max_bundle_ratio, settings.max_image_pixels
        )


@dataclass(frozen=True)
class ZipSummary:
    """What a checked bundle.zip holds."""

    files: int
    """Files unpacked."""
    bytes: int
    """Their total size."""
    manifest: dict[str, Any]
    """The bundle's manifest.json."""
    cameras: int
    gaussians: int


def _refuse(detail: str) -> ApiError:
    return ApiError(422, "invalid-bundle", f"{detail}; {WHAT_TO_SEND}", file="bundle")


def _entry_parts(name: str) -> list[str]:
    """The path components of a zip entry's name; refuses anything that could leave the folder."""
    shown = repr(name[:200])
    if UNSAFE_CHARACTERS.search(name):
        raise _refuse(f"entry {shown} has a control character, a backslash or a drive letter in its name")
    if name.startswith("/"):
        raise _refuse(f"entry {shown} is an absolute path")
    parts = name.rstrip("/").split("/")
    if any(p in ("", ".", "..") for p in parts):
        raise _refuse(f"entry {shown} has an empty, '.' or '..' path component")
    if len(parts) > MAX_ENTRY_DEPTH or any(len(p.encode()) > MAX_COMPONENT_BYTES for p in parts):
        raise _refuse(f"entry {shown} is nested too deep or has a name over {MAX_COMPONENT_BYTES} bytes")
    return parts


def _check_entry(info: zipfile.ZipInfo, limits: BundleZipLimits) -> None:
    shown = repr(info.filename[:200])
    mode = info.external_attr >> UNIX_MODE_SHIFT
    kind = stat.S_IFMT(mode)
    if stat.S_ISLNK(mode):
        raise _refuse(f"entry {shown} is a symbolic link")
    if kind and kind not in (stat.S_IFREG, stat.S_IFDIR):
        raise _refuse(f"entry {shown} is not a plain file or folder")
    if info.flag_bits & ENCRYPTED_FLAG:
        raise _refuse(f"entry {shown} is encrypted")
    if info.compress_type not in ACCEPTED_METHODS:
        raise _refuse(f"entry {shown} uses compression method {info.compress_type}; "
                      f"only {' and '.join(ACCEPTED_METHODS.values())} are accepted")  # fmt: skip
    ratio = info.file_size / max(info.compress_size, 1)
    if info.file_size > RATIO_FREE_BYTES and ratio > limits.max_ratio:
        raise _refuse(f"entry {shown} unpacks {ratio:.0f} times its packed size (over "
                      f"{limits.max_ratio:g}): refused as a zip bomb")  # fmt: skip


def _plan(archive: zipfile.ZipFile, limits: BundleZipLimits) -> list[tuple[zipfile.ZipInfo, list[str]]]:
    """The files to unpack with their paths below the bundle root, every entry checked first."""
    infos = archive.infolist()
    if len(infos) > limits.max_entries:
        raise _refuse(f"the zip has {len(infos)} entries, more than the {limits.max_entries} allowed")
    entries: list[tuple[zipfile.ZipInfo, list[str]]] = []
    seen: set[str] = set()
    total = 0
    for info in infos:
        parts = _entry_parts(info.filename)
        _check_entry(info, limits)
        key = "/".join(parts)
        if key in seen:
            raise _refuse(f"entry {info.filename[:200]!r} is in the zip twice")
        seen.add(key)
        total += info.file_size
        if total > limits.max_bytes:
            raise _refuse(f"the zip unpacks to more than the {limits.max_bytes} bytes allowed")
        entries.append((info, parts))
    files = {"/".join(p) for i, p in entries if not i.is_dir()}
    folders = {"/".join(p[:n]) for _, p in entries for n in range(1, len(p))}
    if clash := sorted(files & folders):
        raise _refuse(f"{clash[0]!r} is both a file and a folder in the zip")
    if MANIFEST in files:
        strip = 0
    elif len({p[0] for _, p in entries}) == 1 and f"{entries[0][1][0]}/{MANIFEST}" in files:
        strip = 1  # one top folder, as GET .../bundle.zip writes it
    else:
        raise _refuse(f"no {MANIFEST} at the top of the zip or in its one top folder")
    return [(i, p[strip:]) for i, p in entries if not i.is_dir() and p[strip:]]


def _unpack(archive: zipfile.ZipFile, info: zipfile.ZipInfo, target: Path) -> int:
    """Write one entry, reading at most one byte more than its header declares; its size."""
    written = 0
    with archive.open(info) as src, open(target, "xb") as dst:
        while chunk := src.read(min(READ_CHUNK, info.file_size + 1 - written)):
            written += len(chunk)
            if written > info.file_size:
                raise _refuse(f"entry {info.filename[:200]!r} unpacks to more than the "
                              f"{info.file_size} bytes its header declares")  # fmt: skip
            dst.write(chunk)
    if written != info.file_size:
        raise _refuse(f"entry {info.filename[:200]!r} unpacks to {written} bytes, not the "
                      f"{info.file_size} its header declares")  # fmt: skip
    return written


def extract_bundle_zip(source: bytes | Path | IO[bytes], folder: Path, limits: BundleZipLimits) -> int:
    """Unpack a bundle.zip into the new folder `folder` (its one top folder stripped); bytes written.

    Every entry is checked before the first is written: 422 'invalid-bundle' for paths that could
    leave the folder, links, duplicates, too many entries, too many bytes, zip bombs, a size that
    does not match the header, or data that is not a zip. Nothing is left in `folder` on a refusal.
    """
    stream = io.BytesIO(source) if isinstance(source, bytes) else source
    folder.mkdir(parents=True)
    try:
        with zipfile.ZipFile(stream) as archive:
            total = 0
            for info, parts in _plan(archive, limits):
                target = folder.joinpath(*parts)
                if not target.resolve().is_relative_to(folder.resolve()):  # belt and braces
                    raise _refuse(f"entry {info.filename[:200]!r} leaves the bundle folder")
                target.parent.mkdir(parents=True, exist_ok=True)
                total += _unpack(archive, info, target)
        return total
    except ApiError:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError, NotImplementedError,
            RuntimeError, struct.error, zlib.error, OverflowError, KeyError) as exc:  # fmt: skip
        shutil.rmtree(folder, ignore_errors=True)
        raise _refuse(f"not a readable zip ({type(exc).__name__}: {str(exc)[:200]})") from exc


def check_bundle_folder(root: Path, limits: BundleZipLimits) -> ZipSummary:
    """An unpacked bundle our core reads: manifest, hashes, scene.ply, cameras, the COLMAP model and
    its images (each decoded as an upload is); camera names that stay inside images/. 422
    'invalid-bundle' otherwise."""
    from scar3d_core.scene.bundle import load_bundle
    from service.images import UploadError, check_image
    from service.uploads import COLMAP_FILES, check_camera_entries, check_colmap

    try:
        bundle = load_bundle(root, verify_hashes=True)
        raw = json.loads((root / "cameras.json").read_text())
        gaussians = len(bundle.model)
    except Exception as exc:  # the core raises many types for hostile content
        reason = str(exc).replace(str(root), "bundle")[:500]
        raise _refuse(f"not a valid scene bundle ({type(exc).__name__}: {reason})") from exc
    names = [c.name for c in bundle.cameras]
    if bad := [n for n in names if n != Path(n).name or n in (".", "..") or UNSAFE_CHARACTERS.search(n)]:
        raise _refuse(f"cameras.json names {bad[0][:200]!r}: cameras must be named by files in images/")
    inside = root.resolve()
    if bad := [
        r for r in bundle.manifest.get("files", {}) if not (root / r).resolve().is_relative_to(inside)
    ]:
        raise _refuse(f"{MANIFEST} lists {str(bad[0])[:200]!r}, which is outside the bundle")
    try:
        check_camera_entries(raw, "cameras.json", {Path(n).stem for n in names})
        sfm = {p.name: p.read_bytes() for p in (root / "sfm").iterdir() if p.name in COLMAP_FILES}
        images = root / "images"
        check_colmap(sfm, {p.name for p in images.iterdir()} if images.is_dir() else set())
    except ApiError as exc:
        raise _refuse(f"not a valid scene bundle: {exc.detail}") from exc
    for index, name in enumerate(names):
        try:
            check_image(name, (root / "images" / name).read_bytes(), limits.max_image_pixels, set(), index)
        except UploadError as exc:
            raise _refuse(f"images/{exc}") from exc
    files = [p for p in root.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    return ZipSummary(len(files), size, bundle.manifest, len(names), gaussians)


def check_bundle_zip(data: bytes, limits: BundleZipLimits, scratch: Path | None = None) -> ZipSummary:
    """Unpack an uploaded bundle.zip into a temporary folder (under `scratch`) and check it as a
    bundle; 422 'invalid-bundle' saying what is wrong. Nothing is kept."""
    if scratch is not None:
        scratch.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="bundle_check_", dir=scratch) as tmp:
        root = Path(tmp) / "bundle"
        extract_bundle_zip(data, root, limits)
        return check_bundle_folder(root, limits)
