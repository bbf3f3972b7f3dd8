"""Turning a multipart upload into a stored batch: every file checked first, then stored, then one
transaction adds the batch and its job. Nothing is stored for a refused upload."""

from __future__ import annotations

import json
import math
import re
import tempfile
import uuid
from pathlib import Path
from typing import Any

from fastapi import UploadFile
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.api.errors import ApiError
from service.config import Settings
from service.db import crud
from service.db.models import BatchImage, Job, Site
from service.images import CheckedImage, UploadError, check_image, content_hash
from service.storage import Storage

MAX_CAMERA_SIDE = 100_000
"""Largest image side a given camera may claim (pixels)."""
CONTROL_CHARACTERS = re.compile(r"[\x00-\x1f\x7f]")
"""Refused in an uploaded file's name (a NUL cannot even be stored in a PostgreSQL text column)."""
COLMAP_FILES = {
    f"{stem}.{ext}" for stem in ("cameras", "images", "points3D", "rigs", "frames") for ext in ("bin", "txt")
}


async def read_images(
    files: list[UploadFile], settings: Settings, limit: int, what: str
) -> list[CheckedImage]:
    """Decode and check each upload; 422 (naming the file) on the first bad one, 413 when too many."""
    if not files:
        raise ApiError(422, "no-images", f"the upload has no images; send {what} as multipart field 'images'")
    if len(files) > limit:
        raise ApiError(
            413, "too-many-images", f"{len(files)} images is more than the {limit} allowed for {what}"
        )
    taken: set[str] = set()
    checked = []
    for index, upload in enumerate(files):
        if CONTROL_CHARACTERS.search(upload.filename or ""):
            raise ApiError(422, "invalid-file-name", f"file #{index + 1} ({upload.filename!r}) has control "
                           "characters in its name; rename it", file=f"#{index + 1}")  # fmt: skip
        data = await upload.read()
        try:
            checked.append(check_image(upload.filename or "", data, settings.max_image_pixels, taken, index))
        except UploadError as exc:
            status = {"unsupported-media-type": 415, "image-too-large": 413}.get(exc.type, 422)
            raise ApiError(status, exc.type, str(exc), file=upload.filename or f"#{index + 1}") from exc
    return checked


async def read_json(upload: UploadFile | None, field: str) -> Any:
    if upload is None:
        return None
    try:
        return json.loads(await upload.read())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ApiError(422, "invalid-json", f"field {field!r}: not valid JSON ({exc})", file=field) from exc


TARGET_NAME = re.compile(r"^[A-Za-z0-9._-]{1,200}$")


def check_camera_entries(raw: Any, field: str, names: set[str] | None, limit: int | None = None) -> None:
    """A cameras.json (list or {name: entry}) whose entries parse as cameras.

    `names`: the file stems the entries must name (the uploaded images); None for cameras of their
    own (extra targets), whose names must then be distinct, file-safe stems. `limit`: most entries."""
    from scar3d_core.errors import Scar3dError
    from scar3d_core.scene.camera import Camera

    if raw is None:
        return
    if not isinstance(raw, (list, dict)):
        raise ApiError(422, "invalid-cameras", f"field {field!r}: expected a list or an object of cameras")
    entries = raw.items() if isinstance(raw, dict) else ((e.get("name", "") if isinstance(e, dict) else "", e)
                                                         for e in raw)  # fmt: skip
    if limit is not None and len(raw) > limit:
        raise ApiError(422, "invalid-cameras", f"field {field!r}: {len(raw)} cameras; at most {limit}")
    stems: set[str] = set()
    for name, entry in entries:
        if not isinstance(entry, dict):
            raise ApiError(422, "invalid-cameras", f"field {field!r}: camera {name!r} is not an object")
        stem = Path(str(name)).stem
        if names is not None and stem not in names:
            raise ApiError(
                422, "invalid-cameras", f"field {field!r}: camera {name!r} names no uploaded image"
            )
        if names is None and (not TARGET_NAME.match(str(name)) or stem in stems or stem in (".", "..", "")):
            raise ApiError(422, "invalid-cameras", f"field {field!r}: camera name {name!r} is empty, "
                           "repeated or not made of letters, digits, '.', '_' and '-'")  # fmt: skip
        stems.add(stem)
        try:
            camera = Camera.from_dict(entry, str(name))
        except (Scar3dError, ValueError, TypeError, RuntimeError, OverflowError) as exc:
            raise ApiError(422, "invalid-cameras", f"field {field!r}: {exc}") from exc
        numbers = [camera.fx, camera.fy, camera.cx, camera.cy]
        if not (0 < camera.width <= MAX_CAMERA_SIDE and 0 < camera.height <= MAX_CAMERA_SIDE):
            raise ApiError(422, "invalid-cameras", f"field {field!r}: camera {name!r}: image size "
                           f"{camera.width}x{camera.height} is not a photo's size")  # fmt: skip
        if not (all(math.isfinite(v) for v in numbers) and bool(camera.cam_from_world.isfinite().all())):
            raise ApiError(422, "invalid-cameras", f"field {field!r}: camera {name!r}: intrinsics and pose "
                           "must be finite numbers")  # fmt: skip


def store_batch(
    db: Session,
    storage: Storage,
    site: Site,
    kind: str,
    job_kind: str,
    images: list[CheckedImage],
    options: dict[str, Any],
    idempotency_key: str | None,
    webhook_url: str | None,
    extra_files: dict[str, bytes] | None = None,
) -> tuple[Job, bool]:
    """Store the files, then add the batch and its job; returns (job, created).

    With an Idempotency-Key, a repeat of the same content returns the first job (created False) and
    different content under the same key is refused with 422.
    """
    extra_files = extra_files or {}
    digest = content_hash(
        [kind, json.dumps(options, sort_keys=True)]
        + [f"{i.client_name}:{i.sha256}" for i in images]
        + [f"{k}:{_sha(v)}" for k, v in sorted(extra_files.items())]
    )
    if idempotency_key is not None:
        existing = crud.batch_by_idempotency_key(db, site.id, idempotency_key)
        if existing is not None:
            return _repeat(db, existing.id, existing.content_hash, digest, idempotency_key)
    location = f"sites/{site.id}/batches/{uuid.uuid4().hex}"
    written: list[str] = []
    try:
        rows = []
        for image in images:
            key = f"{location}/images/{image.sha256[:24]}{image.suffix}"
            if key not in written:
                storage.put_bytes(key, image.data)
                written.append(key)
            rows.append(BatchImage(name=image.name, client_name=image.client_name[:500], sha256=image.sha256,
                                   width=image.width, height=image.height, format=image.format,
                                   bytes=len(image.data), key=key))  # fmt: skip
        for rel, data in extra_files.items():
            storage.put_bytes(f"{location}/{rel}", data)
            written.append(f"{location}/{rel}")
        total = sum(len(i.data) for i in images) + sum(len(v) for v in extra_files.values())
        batch = crud.add_batch(db, site.id, kind, digest, location, idempotency_key, rows, total, options)
        job = crud.add_job(db, site.id, job_kind, batch.id, webhook_url)
        db.commit()  # the job is durable before the 202 goes out
    except IntegrityError:
        db.rollback()
        storage.delete(location)
        if idempotency_key is None:
            raise
        existing = crud.batch_by_idempotency_key(db, site.id, idempotency_key)  # a concurrent twin won
        assert existing is not None
        return _repeat(db, existing.id, existing.content_hash, digest, idempotency_key)
    except Exception:
        storage.delete(location)
        raise
    return job, True


def _repeat(db: Session, batch_id: int, stored: str, digest: str, key: str) -> tuple[Job, bool]:
    if stored != digest:
        raise ApiError(
            422,
            "idempotency-key-reused",
            f"Idempotency-Key {key!r} was used for a different upload; use a new key for new content",
        )
    job = crud.job_for_batch(db, batch_id)
    assert job is not None
    return job, False


def _sha(data: bytes) -> str:
    import hashlib

    return hashlib.sha256(data).hexdigest()


def check_ply(data: bytes) -> None:
    """A PLY our reader accepts (reference 3DGS layout); 422 with the reader's reason otherwise."""
    from scar3d_core.scene.ply import read_ply

    with tempfile.NamedTemporaryFile(suffix=".ply") as tmp:
        tmp.write(data)
        tmp.flush()
        try:
            read_ply(tmp.name)
        except Exception as exc:
            raise ApiError(422, "invalid-ply", f"scene.ply: {exc}", file="ply") from exc


def check_colmap(files: dict[str, bytes], image_names: set[str]) -> None:
    """A COLMAP model (cameras, images, points3D; binary or text) whose images were uploaded."""
    import scar3d_core.colmap_import  # noqa: F401 - cv2 before pycolmap
    from scar3d_core.sfm.model import read_sfm_model

    with tempfile.TemporaryDirectory() as tmp:
        for name, data in files.items():
            (Path(tmp) / name).write_bytes(data)
        try:
            model = read_sfm_model(tmp)
        except Exception as exc:
            raise ApiError(
                422, "invalid-colmap", f"the COLMAP model could not be read: {exc}", file="colmap"
            ) from exc
    missing = sorted({c.name for c in model.cameras} - image_names)
    if not model.cameras:
        raise ApiError(422, "invalid-colmap", "the COLMAP model has no registered images", file="colmap")
    if missing:
        raise ApiError(
            422,
            "missing-images",
            f"{len(missing)} images of the COLMAP model were not uploaded "
            f"(e.g. {missing[:3]}); send them in 'images' with the same file names",
            file="images",
        )
