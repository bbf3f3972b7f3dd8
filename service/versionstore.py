"""Scene versions in content-addressed storage: a version is one `files.json` listing its files as
chunks named by their SHA-256, and the chunks live once per site under `sites/<id>/blobs/`. A new
version writes only the chunks its base version does not have, so a site's storage grows with what
changed: the images and SfM model carried over are shared, and `scene.ply` is cut into chunks at
content-defined boundaries between its Gaussians, so removing an object or appending new Gaussians
touches only the chunks around them. That needs an object's Gaussians to be near each other in the
file: training and import store them in space order (`scar3d_core.scene.gaussians.spatial_order`).

Versions stored before this layout (a plain folder with the bundle's files) are still read.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from service.storage import Storage

FILES = "files.json"
FORMAT = "scar3d-version-files"
FORMAT_VERSION = 1
PLY_END = b"end_header\n"
PLY_HEADER_MAX_BYTES = 64 * 1024
"""A PLY whose header is not found in its first bytes is chunked as an ordinary file."""


@dataclass(frozen=True)
class ChunkConfig:
    """How files are cut into stored chunks."""

    records_per_chunk: int = 128
    """Average Gaussians per chunk of a PLY (a boundary follows a record whose hash is 0 modulo
    this): ~32 KB chunks for the reference layout's 248-byte records. 128 since the thirty-third
    session (512 before): replayed on a 20-version chain (`benchmarks/bench_chunking.py`) the PLY
    chunks the later versions wrote fell 23.6 -> 13.3 MB and the store 80.3 -> 71.2 MB (64: 70.3
    MB with twice the chunks). A store made with another value stays readable; its next version
    writes its PLY once more in full."""
    max_records_per_chunk: int = 1024
    """A chunk of a PLY is cut after this many records even without a content boundary."""
    piece_bytes: int = 16 * 1024 * 1024
    """Other files: one chunk up to this size, fixed-size pieces beyond it."""


CHUNKS = ChunkConfig()
_HASH_SEED = 0x5CA23D
"""Seed of the per-word weights of the record hash (fixed: boundaries must not change)."""


@dataclass
class StoreReport:
    """What storing a version wrote."""

    files: int
    chunks: int
    new_chunks: int
    new_bytes: int


THUMBS = "thumbs"
"""Prefix of the dashboard's thumbnails: `thumbs/<version location>/...` (deleted with the version)."""


def site_blobs(site_folder: str) -> str:
    """Where the chunks of the site stored under `site_folder` (`sites/<id>`) live."""
    return f"{site_folder}/blobs"


def blob_root(location: str) -> str:
    """`sites/<id>/blobs` for a version location `sites/<id>/versions/<name>`."""
    site, sep, _ = location.partition("/versions/")
    if not sep:
        raise ValueError(f"not a version location: {location!r}")
    return site_blobs(site)


def blob_key(root: str, digest: str) -> str:
    return f"{root}/{digest[:2]}/{digest}"


def read_files(storage: Storage, location: str) -> dict[str, Any] | None:
    """The version's file list ({path: {size, sha256, chunks: [[sha256, size], ...]}}), or None for a
    version stored as a plain folder."""
    key = f"{location}/{FILES}"
    if not storage.exists(key):
        return None
    doc = json.loads(storage.read_bytes(key))
    if doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{key}: not a {FORMAT} v{FORMAT_VERSION} file list")
    return doc["files"]  # type: ignore[no-any-return]


def _ply_records(path: Path) -> tuple[int, int] | None:
    """(header bytes, record bytes) of a binary little-endian PLY of one element of float
    properties (the 3DGS layout), else None."""
    with open(path, "rb") as fh:
        head = fh.read(PLY_HEADER_MAX_BYTES)
    end = head.find(PLY_END)
    if not head.startswith(b"ply\n") or end < 0:
        return None
    lines = head[:end].decode("ascii", errors="replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        return None
    elements = [line for line in lines if line.startswith("element ")]
    properties = [line for line in lines if line.startswith("property ")]
    if len(elements) != 1 or not properties or any(p.split()[1] != "float" for p in properties):
        return None
    header = end + len(PLY_END)
    record = 4 * len(properties)
    count = int(elements[0].split()[2])
    if header + count * record != path.stat().st_size:
        return None
    return header, record


def ply_boundaries(records: np.ndarray, config: ChunkConfig = CHUNKS) -> list[int]:
    """Record indices where chunks end (exclusive), content-defined.

    records: [N, R] uint8 (R a multiple of 4). A chunk ends after a record whose hash is 0 modulo
    `records_per_chunk`, or after `max_records_per_chunk` records; so deleting or inserting records
    changes only the chunks around them."""
    n = len(records)
    if n == 0:
        return []
    words = np.ascontiguousarray(records).view("<u4").astype(np.uint64)
    weights = np.random.default_rng(_HASH_SEED).integers(1, 2**63, size=words.shape[1], dtype=np.uint64) | 1
    with np.errstate(over="ignore"):
        mixed = (words * weights).sum(axis=1, dtype=np.uint64)
        mixed ^= mixed >> np.uint64(29)
        mixed *= np.uint64(0xBF58476D1CE4E5B9)
        mixed ^= mixed >> np.uint64(32)
    natural = np.nonzero(mixed % np.uint64(config.records_per_chunk) == 0)[0] + 1
    ends, start = [], 0
    for end in [*natural.tolist(), n]:
        while end - start > config.max_records_per_chunk:
            start += config.max_records_per_chunk
            ends.append(start)
        if end > start:
            ends.append(end)
            start = end
    return ends


def _pieces(path: Path, config: ChunkConfig) -> Iterator[bytes]:
    """The file's chunks, in order."""
    layout = _ply_records(path) if path.suffix.lower() == ".ply" else None
    if layout is None:
        with open(path, "rb") as fh:
            while piece := fh.read(config.piece_bytes):
                yield piece
        return
    header, record = layout
    data = np.memmap(path, dtype=np.uint8, mode="r")
    yield bytes(data[:header])
    records = data[header:].reshape(-1, record)
    start = 0
    for end in ply_boundaries(records, config):
        yield records[start:end].tobytes()
        start = end


def store_version(storage: Storage, local: Path, location: str, base: dict[str, Any] | None,
                  config: ChunkConfig = CHUNKS) -> StoreReport:  # fmt: skip
    """Store the bundle folder `local` as the version at `location`; `base` is the file list of the
    version it was made from (its chunks are not written again). The file list is written last, so
    an interrupted store leaves only unreferenced chunks (collected by `scar3d gc`)."""
    root = blob_root(location)
    known = {digest for entry in (base or {}).values() for digest, _ in entry["chunks"]}
    files: dict[str, Any] = {}
    written: set[str] = set()
    report = StoreReport(0, 0, 0, 0)
    for path in sorted(p for p in local.rglob("*") if p.is_file()):
        rel = path.relative_to(local).as_posix()
        if rel.startswith(".") or "/." in rel:
            continue
        whole, chunks = hashlib.sha256(), []
        for piece in _pieces(path, config):
            whole.update(piece)
            digest = hashlib.sha256(piece).hexdigest()
            chunks.append([digest, len(piece)])
            # A chunk the base does not have is always written, also when a blob of that name
            # exists: its fresh time protects it from a collection running now (service/gc.py).
            if digest not in known and digest not in written:
                storage.put_bytes(blob_key(root, digest), piece)
                written.add(digest)
                report.new_chunks += 1
                report.new_bytes += len(piece)
        files[rel] = {"size": path.stat().st_size, "sha256": whole.hexdigest(), "chunks": chunks}
        report.files += 1
        report.chunks += len(chunks)
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "files": files}
    storage.put_bytes(f"{location}/{FILES}", json.dumps(doc, separators=(",", ":")).encode())
    return report


@dataclass
class StoredVersion:
    """One version's files, its file list read once (None: a version stored as a plain folder)."""

    storage: Storage
    location: str
    files: dict[str, Any] | None

    @classmethod
    def open(cls, storage: Storage, location: str) -> StoredVersion:
        return cls(storage, location, read_files(storage, location))

    def listing(self) -> dict[str, int]:
        """{path: size} of the version's files."""
        if self.files is None:
            return {
                rel: self.storage.size(f"{self.location}/{rel}") for rel in self.storage.list(self.location)
            }
        return {rel: int(entry["size"]) for rel, entry in self.files.items()}

    def iter_file(self, rel: str) -> Iterator[bytes]:
        """A file's bytes in chunks (never the whole file in memory). KeyError when absent."""
        if self.files is None:
            key = f"{self.location}/{rel}"
            if not self.storage.exists(key):
                raise KeyError(rel)
            yield from self.storage.iter_bytes(key)
            return
        root = blob_root(self.location)
        for digest, _ in self.files[rel]["chunks"]:
            yield self.storage.read_bytes(blob_key(root, digest))


def listing(storage: Storage, location: str) -> dict[str, int]:
    """{path: size} of the version's files (either layout)."""
    return StoredVersion.open(storage, location).listing()


def iter_file(storage: Storage, location: str, rel: str) -> Iterator[bytes]:
    """A version file's bytes in chunks (never the whole file in memory). KeyError when absent."""
    return StoredVersion.open(storage, location).iter_file(rel)


def materialize(storage: Storage, location: str, folder: Path) -> Path:
    """Write the version's bundle into `folder` (created; atomically renamed into place)."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    version = StoredVersion.open(storage, location)
    try:
        for rel in version.listing():
            target = tmp / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            with open(target, "wb") as out:
                for piece in version.iter_file(rel):
                    out.write(piece)
        os.replace(tmp, folder)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if not folder.is_dir():
            raise
    return folder


def referenced(files: dict[str, Any]) -> set[str]:
    """The chunk hashes a file list uses."""
    return {digest for entry in files.values() for digest, _ in entry["chunks"]}
