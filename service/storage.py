"""Artifacts (uploads, bundles, change results) through fsspec: a local folder by default, any
fsspec URL (`s3://bucket/prefix`, `memory://`, ...) when configured. Keys are '/'-separated paths
made by the service, never by clients."""

from __future__ import annotations

import posixpath
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import fsspec
from fsspec.implementations.local import LocalFileSystem

from service.faults import failpoint

CHUNK = 1024 * 1024
STREAM_BLOCK = 5 * 1024 * 1024
"""Buffer of remote reads and writes (S3's smallest multipart part): large files are streamed
through it, never held in memory whole (fsspec's S3 default is 50 MiB)."""


class StorageError(RuntimeError):
    """The artifact store could not be read or written."""


def key_kind(key: str) -> str:
    """What a key holds: 'versions', 'batches' (under sites/<id>/), 'jobs', ... (its first folder)."""
    parts = key.strip("/").split("/")
    return parts[2] if parts[0] == "sites" and len(parts) > 2 else parts[0]


class Storage:
    """Blobs under one root of one fsspec filesystem."""

    def __init__(self, url: str, **options: Any) -> None:
        self.url = url
        self.fs, root = fsspec.core.url_to_fs(url, **options)
        self.root = root.rstrip("/")
        if self.is_local:
            Path(self.root).mkdir(parents=True, exist_ok=True)

    @property
    def is_local(self) -> bool:
        return isinstance(self.fs, LocalFileSystem)

    def path(self, key: str) -> str:
        clean = posixpath.normpath("/" + key).lstrip("/")
        if clean != key.strip("/") or clean.startswith(".."):
            raise ValueError(f"not a storage key: {key!r}")
        return f"{self.root}/{clean}"

    def local_path(self, key: str) -> Path | None:
        """The file's path when the store is a local folder (served and read in place)."""
        return Path(self.path(key)) if self.is_local else None

    def exists(self, key: str) -> bool:
        return bool(self.fs.exists(self.path(key)))

    def put_bytes(self, key: str, data: bytes) -> None:
        failpoint(f"storage.put.{key_kind(key)}")
        self._parent(key)
        with self.fs.open(self.path(key), "wb") as fh:
            fh.write(data)

    def put_file(self, local: str | Path, key: str) -> None:
        failpoint(f"storage.put.{key_kind(key)}")
        self._parent(key)
        if self.is_local:
            self.fs.put_file(str(local), self.path(key))
            return
        with open(local, "rb") as src, self.open(key, "wb") as dst:
            shutil.copyfileobj(src, dst, CHUNK)

    def put_dir(self, local: str | Path, key: str) -> list[str]:
        """Upload every file under `local` to `key/<relative path>`; returns the keys written."""
        written = []
        base = Path(local)
        for file in sorted(p for p in base.rglob("*") if p.is_file()):
            rel = file.relative_to(base).as_posix()
            self.put_file(file, f"{key}/{rel}")
            written.append(f"{key}/{rel}")
        return written

    def get_dir(self, key: str, local: str | Path) -> Path:
        """Download `key/...` into `local` (created); returns `local`."""
        out = Path(local)
        prefix = self.path(key)
        for remote in self.fs.find(prefix):
            rel = posixpath.relpath(remote, prefix)
            target = out / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            with self.fs.open(remote, "rb", block_size=STREAM_BLOCK) as src, open(target, "wb") as dst:
                shutil.copyfileobj(src, dst, CHUNK)
        return out

    def open(self, key: str, mode: str = "rb") -> IO[bytes]:
        if self.is_local:
            return self.fs.open(self.path(key), mode)  # type: ignore[no-any-return]
        return self.fs.open(self.path(key), mode, block_size=STREAM_BLOCK)  # type: ignore[no-any-return]

    def read_bytes(self, key: str) -> bytes:
        with self.open(key) as fh:
            return fh.read()

    def iter_bytes(self, key: str) -> Iterator[bytes]:
        """The file in chunks, for streaming responses (never the whole file in memory)."""
        with self.open(key) as fh:
            while chunk := fh.read(CHUNK):
                yield chunk

    def size(self, key: str) -> int:
        return int(self.fs.size(self.path(key)))

    def list(self, key: str) -> list[str]:
        """Keys of every file under `key`, relative to it."""
        prefix = self.path(key)
        if not self.fs.exists(prefix):
            return []
        return sorted(posixpath.relpath(p, prefix) for p in self.fs.find(prefix))

    def entries(self, key: str) -> Sequence[tuple[str, int, float]]:
        """(key relative to `key`, size, modification time in unix seconds) of every file under it."""
        prefix = self.path(key)
        if not self.fs.exists(prefix):
            return []
        out = []
        for path, info in self.fs.find(prefix, detail=True).items():
            stamp = info.get("mtime", info.get("LastModified", info.get("last_modified", 0.0)))
            seconds = stamp.timestamp() if hasattr(stamp, "timestamp") else float(stamp or 0.0)
            out.append((posixpath.relpath(path, prefix), int(info.get("size") or 0), seconds))
        return sorted(out)

    def delete(self, key: str) -> None:
        path = self.path(key)
        if self.fs.exists(path):
            self.fs.rm(path, recursive=True)

    def ping(self) -> None:
        """Raise StorageError when the store cannot be reached."""
        try:
            self.fs.ls(self.root)
        except FileNotFoundError:
            if not self.is_local:
                return  # an empty bucket prefix does not exist until written
            raise StorageError(f"{self.url}: the artifact folder is missing") from None
        except Exception as exc:
            raise StorageError(f"{self.url}: {exc}") from exc

    def _parent(self, key: str) -> None:
        if self.is_local:
            Path(self.path(key)).parent.mkdir(parents=True, exist_ok=True)
