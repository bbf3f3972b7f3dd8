"""Uploads: a site's dense baseline photos (or a trained scene or a bundle.zip to import) and
post-change batches. Both answer 202 with the `Location` of the job that processes them."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import PurePosixPath, PureWindowsPath
from typing import Annotated

from fastapi import APIRouter, File, Form, Header, Response, UploadFile
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from service.api.deps import AppState, SessionDep, StateDep, WriteSite
from service.api.errors import ApiError
from service.api.present import job_public
from service.api.schemas import JobPublic, RefitRequest
from service.bundles import BUNDLE_ZIP, BundleZipLimits, check_bundle_zip
from service.db import crud
from service.db.models import Site
from service.jobs.queue import JOB_OPTIONS
from service.uploads import (
    COLMAP_FILES,
    check_camera_entries,
    check_colmap,
    check_ply,
    read_images,
    read_json,
    store_batch,
)

router = APIRouter(prefix="/sites/{site}", tags=["batches"])

SAFE_BASENAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,199}$")
IDEMPOTENCY_KEY = re.compile(r"^[\x21-\x7e]{1,200}$")
WEBHOOK = re.compile(r"^https?://[^\s\x00-\x1f\x7f]{1,2000}$")

ImagesField = Annotated[list[UploadFile], File(description="The photos (JPEG, PNG or WebP).")]
IdempotencyHeader = Annotated[
    str | None,
    Header(alias="Idempotency-Key", description="Same key + same content: the same job; new content: 422."),
]
WebhookField = Annotated[
    str | None, Form(description="URL called (POST, JSON) once when the job ends; retried with back-off.")
]


def _accepted(response: Response, job_public_: JobPublic, created: bool) -> JobPublic:
    response.status_code = 202
    response.headers["Location"] = f"/v1/jobs/{job_public_.id}"
    response.headers["Idempotent-Replayed"] = "false" if created else "true"
    return job_public_


def _check_key(key: str | None) -> None:
    if key is not None and not IDEMPOTENCY_KEY.match(key):
        raise ApiError(
            422, "invalid-idempotency-key", "Idempotency-Key: 1-200 printable ASCII characters, no spaces"
        )


def _check_webhook(url: str | None) -> None:
    if url is not None and not WEBHOOK.match(url):
        raise ApiError(422, "invalid-webhook", "webhook_url must be an http:// or https:// URL")


@router.post("/baseline", status_code=202, response_model=JobPublic)
async def upload_baseline(
    site: WriteSite,
    db: SessionDep,
    state: StateDep,
    response: Response,
    images: Annotated[
        list[UploadFile] | None,
        File(description="The photos (JPEG, PNG or WebP): dense photos to build from, or an import's."),
    ] = None,
    ply: Annotated[
        UploadFile | None, File(description="A trained 3DGS (reference PLY layout): import it.")
    ] = None,
    colmap: Annotated[
        list[UploadFile] | None,
        File(description="With 'ply': the COLMAP model (cameras/images/points3D .bin or .txt)."),
    ] = None,
    bundle: Annotated[
        UploadFile | None,
        File(
            description="A version's bundle.zip as GET .../versions/{ref}/bundle.zip gives it: import it "
            "(instead of images, ply and colmap; moving a site between servers, restoring a backup)."
        ),
    ] = None,
    idempotency_key: IdempotencyHeader = None,
    webhook_url: WebhookField = None,
) -> JobPublic:
    """Dense photos → a build job (SfM + training); PLY + COLMAP model + photos, or one bundle.zip →
    an import job. Each makes version 1 of the site."""
    _check_key(idempotency_key)
    _check_webhook(webhook_url)
    settings = state.settings
    if crud.latest_version(db, site.id) is not None or crud.has_unfinished_baseline_job(db, site.id):
        existing = crud.batch_by_idempotency_key(db, site.id, idempotency_key) if idempotency_key else None
        if existing is None:
            raise ApiError(
                409,
                "baseline-exists",
                f"site {site.name!r} has a baseline (or one is being built); post change batches to /batches",
            )
    if bundle is not None:
        if images or ply is not None or colmap:
            raise ApiError(422, "conflicting-fields", "send either one 'bundle' zip or photos in 'images' "
                           "(with 'ply' and 'colmap' for an import), not both", file="bundle")  # fmt: skip
        return await _import_bundle(site, db, state, response, bundle, idempotency_key, webhook_url)
    if not images:
        raise ApiError(422, "no-images", "the upload has no files; send the photos in 'images' (a build), "
                       "'images' + 'ply' + 'colmap' (an import of a trained scene) or one 'bundle' zip "
                       "(an import of a downloaded version)")  # fmt: skip
    checked = await read_images(images, settings, settings.max_baseline_images, "a baseline")
    extra: dict[str, bytes] = {}
    options: dict[str, object] = {}
    if ply is not None:
        # The model names images by base name: keep only that of a path the client sent ('..\\x.png').
        checked = [replace(i, client_name=_basename(i.client_name)) for i in checked]
        names = [i.client_name for i in checked]
        bad = [n for n in names if not SAFE_BASENAME.match(n)] or [n for n in names if names.count(n) > 1]
        if bad:
            raise ApiError(
                422,
                "invalid-file-name",
                f"{bad[0]!r}: an imported scene's image names must be plain, distinct "
                "file names (letters, digits, '.', '_', '-') matching its COLMAP model",
                file=bad[0],
            )
        model = {}
        for upload in colmap or []:
            name = _basename(upload.filename or "")
            if name not in COLMAP_FILES:
                raise ApiError(
                    422,
                    "invalid-colmap",
                    f"{upload.filename!r}: expected COLMAP files named "
                    "cameras, images and points3D (.bin or .txt)",
                    file=upload.filename or "",
                )
            model[name] = await upload.read()
        if not model:
            raise ApiError(
                422, "invalid-colmap", "an import needs the COLMAP model in field 'colmap'", file="colmap"
            )
        ply_data = await ply.read()
        check_ply(ply_data)
        check_colmap(model, {i.client_name for i in checked})
        extra = {"scene.ply": ply_data, **{f"colmap/{k}": v for k, v in model.items()}}
        options = {"files": {"colmap": sorted(model)}}
    elif colmap:
        raise ApiError(
            422, "invalid-colmap", "a COLMAP model was sent without 'ply'; send both to import a scene"
        )
    job, created = store_batch(db, state.storage, site, "import" if ply is not None else "baseline",
                               "import" if ply is not None else "build", checked, options, idempotency_key,
                               webhook_url, extra)  # fmt: skip
    if created:
        state.dispatch(job.public_id, job.kind)
    return _accepted(response, job_public(db, job), created)


async def _import_bundle(site: Site, db: Session, state: AppState, response: Response, upload: UploadFile,
                         idempotency_key: str | None, webhook_url: str | None) -> JobPublic:  # fmt: skip
    """A bundle.zip checked whole (entries, sizes, the unpacked bundle) and stored as it came."""
    data = await upload.read()
    settings = state.settings
    summary = await run_in_threadpool(
        check_bundle_zip, data, BundleZipLimits.from_settings(settings), settings.scratch_dir
    )
    found = {"site": str(summary.manifest.get("site", ""))[:200], "version": summary.manifest.get("version"),
             "files": summary.files, "bytes": summary.bytes, "cameras": summary.cameras,
             "gaussians": summary.gaussians}  # fmt: skip
    options = {"files": {"bundle": BUNDLE_ZIP}, "bundle": found}
    job, created = store_batch(db, state.storage, site, "import", "import", [], options, idempotency_key,
                               webhook_url, {BUNDLE_ZIP: data})  # fmt: skip
    if created:
        state.dispatch(job.public_id, job.kind)
    return _accepted(response, job_public(db, job), created)


@router.post("/batches", status_code=202, response_model=JobPublic)
async def upload_batch(
    site: WriteSite,
    db: SessionDep,
    state: StateDep,
    response: Response,
    images: ImagesField,
    intrinsics: Annotated[
        UploadFile | None, File(description="cameras.json with the photos' intrinsics, by file name.")
    ] = None,
    priors: Annotated[
        UploadFile | None, File(description="cameras.json with pose priors, by file name.")
    ] = None,
    targets: Annotated[
        UploadFile | None,
        File(
            description="cameras.json of extra cameras (no photo) in the site's frame; the change masks "
            "at each are drawn too (the result's `targets`)."
        ),  # fmt: skip
    ] = None,
    idempotency_key: IdempotencyHeader = None,
    webhook_url: WebhookField = None,
) -> JobPublic:
    """Sparse post-change photos → a batch job: register, detect, update, commit the next version."""
    _check_key(idempotency_key)
    _check_webhook(webhook_url)
    settings = state.settings
    if crud.latest_version(db, site.id) is None and not crud.has_unfinished_baseline_job(db, site.id):
        raise ApiError(
            409, "no-baseline", f"site {site.name!r} has no baseline; upload one to /baseline first"
        )
    checked = await read_images(images, settings, settings.max_batch_images, "a batch")
    stems = {PurePosixPath(_basename(i.client_name)).stem for i in checked}
    options: dict[str, object] = {}
    for field, upload in (("intrinsics", intrinsics), ("priors", priors)):
        raw = await read_json(upload, field)
        check_camera_entries(raw, field, stems)
        if raw is not None:
            options[field] = raw
    raw_targets = await read_json(targets, "targets")
    check_camera_entries(raw_targets, "targets", None, settings.max_batch_images)
    if raw_targets is not None:
        options["targets"] = raw_targets
    job, created = store_batch(db, state.storage, site, "post", "batch", checked, options, idempotency_key,
                               webhook_url)  # fmt: skip
    if created:
        state.dispatch(job.public_id, job.kind)
    return _accepted(response, job_public(db, job), created)


@router.post("/refit", status_code=202, response_model=JobPublic)
def refit(site: WriteSite, db: SessionDep, state: StateDep, response: Response,
          request: RefitRequest | None = None) -> JobPublic:  # fmt: skip
    """A job that re-fits the whole 3DGS from all the site's current photos (the baseline's and every
    batch's, each without the regions later changes made stale) and commits it as the next version.
    For a chain of local updates that has drifted; it runs after the site's queued jobs."""
    body = request or RefitRequest()
    _check_webhook(body.webhook_url)
    if crud.latest_version(db, site.id) is None and not crud.has_unfinished_baseline_job(db, site.id):
        raise ApiError(
            409, "no-baseline", f"site {site.name!r} has no baseline; upload one to /baseline first"
        )
    job = crud.add_job(db, site.id, "refit", None, body.webhook_url)
    if body.iterations is not None:
        job.summary = {JOB_OPTIONS: {"iterations": body.iterations}}
    db.commit()
    state.dispatch(job.public_id, job.kind)
    return _accepted(response, job_public(db, job), True)


def _basename(name: str) -> str:
    return PureWindowsPath(PurePosixPath(name).name).name
