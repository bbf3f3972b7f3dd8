"""Scene version bundles as local folders: read in place from a local store, else downloaded once
into the scratch cache (versions never change after their commit)."""

from __future__ import annotations

import shutil
import threading
import zipfile
from collections import OrderedDict
from pathlib import Path
from tempfile import SpooledTemporaryFile
from typing import IO, Any

from service.config import Settings
from service.storage import Storage

SPOOL_BYTES = 32 * 1024 * 1024
"""A bundle.zip is built in memory up to this size, on disk beyond it."""
LOADED_BUNDLES = 4
"""Bundles kept loaded in the API process for renders."""
STORED_SUFFIXES = {".png", ".jpg", ".jpeg", ".webp", ".npz"}
"""Already compressed: stored in the zip as they are."""

_lock = threading.Lock()
_loaded: OrderedDict[str, Any] = OrderedDict()


def local_bundle(settings: Settings, storage: Storage, location: str) -> Path:
    local = storage.local_path(location)
    if local is not None:
        return local
    cache = Path(settings.scratch_dir) / "bundles" / location.replace("/", "_")
    if not (cache / ".complete").is_file():
        shutil.rmtree(cache, ignore_errors=True)
        storage.get_dir(location, cache)
        (cache / ".complete").touch()
    return cache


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
        for rel in storage.list(location):
            if rel.startswith(".") or "/." in rel:
                continue
            info = zipfile.ZipInfo(f"{folder}/{rel}")
            info.compress_type = (
                zipfile.ZIP_STORED if Path(rel).suffix.lower() in STORED_SUFFIXES else zipfile.ZIP_DEFLATED
            )
            with storage.open(f"{location}/{rel}") as src, archive.open(info, "w", force_zip64=True) as dst:
                shutil.copyfileobj(src, dst)
    out.seek(0)
    return out
