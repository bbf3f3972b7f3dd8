"""Jobs: state and progress for polling, the change result, mask images, cancellation."""

from __future__ import annotations

import hashlib
import hmac
import json
import re
import time
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import quote

from fastapi import APIRouter, Query, Request, Response

from service.api.deps import ReadJob, ReadSite, SessionDep, StateDep, WriteJob, get_principal, readable_job
from service.api.errors import ApiError
from service.api.present import job_public
from service.api.responses import stored_file
from service.api.schemas import JobPublic
from service.db import crud
from service.db.models import Job
from service.gc import RESULT_EXPIRED
from service.jobs.queue import cancel, retry
from service.security import sign, verify

router = APIRouter(tags=["jobs"])

VIEW_NAME = re.compile(r"^[A-Za-z0-9._-]{1,200}$")
MaskKind = Literal["change", "addition", "removal", "photo", "render"]
TargetKind = Literal["change", "addition", "removal", "render"]


def _polling_headers(state: StateDep, job: Job, response: Response) -> None:
    if job.state in ("queued", "running"):
        response.headers["Retry-After"] = str(state.settings.retry_after_s)


def _recording_links(state: StateDep, job: Job, request: Request) -> dict[str, str]:
    """A signed link to the job's rerun recording (no key needed) and the web viewer opening it."""
    if job.state != "succeeded" or not job.result_location or not _secret(state):
        return {}
    import rerun

    expires = int(time.time() + state.settings.recording_link_s)
    path = f"/v1/jobs/{job.public_id}/recording.rrd?token={sign(_secret(state), job.public_id, expires)}"
    base = state.settings.public_url.rstrip("/") or str(request.base_url).rstrip("/")
    viewer = f"https://app.rerun.io/version/{rerun.__version__}/?url={quote(base + path, safe='')}"
    return {"recording": path, "viewer": viewer}


def _secret(state: StateDep) -> str:
    admin = state.settings.admin_key_value()
    return (
        hmac.new((admin or "").encode(), b"scar3d recording links", hashlib.sha256).hexdigest()
        if admin
        else ""
    )


@router.get("/jobs/{job_id}", response_model=JobPublic)
def get_job(job: ReadJob, db: SessionDep, state: StateDep, response: Response, request: Request) -> JobPublic:
    """State, stage and progress; `Retry-After` while the job has not finished."""
    _polling_headers(state, job, response)
    public = job_public(db, job)
    public.links.update(_recording_links(state, job, request))
    return public


@router.post("/jobs/{job_id}/cancel", status_code=202, response_model=JobPublic)
def cancel_job(job: WriteJob, db: SessionDep, state: StateDep, response: Response) -> JobPublic:
    """Cancel a queued job now; a running one stops at its next progress report."""
    if job.state in ("succeeded", "failed", "cancelled"):
        raise ApiError(409, "job-finished", f"job {job.public_id} has already {job.state}; nothing to cancel")
    cancel(db, job)
    db.flush()
    _polling_headers(state, job, response)
    return job_public(db, job)


@router.post("/jobs/{job_id}/retry", status_code=202, response_model=JobPublic)
def retry_job(job: WriteJob, db: SessionDep, state: StateDep, response: Response) -> JobPublic:
    """Run a failed or cancelled job's upload again as a new job (its `Location`); the old job stays."""
    if job.state not in ("failed", "cancelled"):
        raise ApiError(409, "job-not-retryable", f"job {job.public_id} is {job.state}; only a failed or "
                       "cancelled job can be retried")  # fmt: skip
    if job.kind in ("build", "import") and crud.latest_version(db, job.site_id) is not None:
        raise ApiError(409, "baseline-exists", "the site has a baseline now; a baseline job cannot run again")
    again = retry(db, job)
    db.commit()
    state.dispatch(again.public_id, again.kind)
    response.headers["Location"] = f"/v1/jobs/{again.public_id}"
    return job_public(db, again)


@router.get("/sites/{site}/jobs", response_model=list[JobPublic])
def list_jobs(
    site: ReadSite,
    db: SessionDep,
    state: Annotated[Literal["queued", "running", "succeeded", "failed", "cancelled"] | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> list[JobPublic]:
    """The site's jobs, newest first."""
    return [job_public(db, j) for j in crud.list_jobs(db, site.id, state, limit)]


def _require_result(job: Job) -> str:
    """The storage key of a succeeded job's change result (409/404 otherwise)."""
    if job.state != "succeeded":
        detail = f"job {job.public_id} is {job.state}"
        detail += f" ({job.error})" if job.error else "; poll it until it has succeeded"
        raise ApiError(
            409, "job-not-finished" if job.state in ("queued", "running") else "job-has-no-result", detail
        )
    if not job.result_location:
        expired = (job.summary or {}).get(RESULT_EXPIRED)
        if expired:
            raise ApiError(410, "result-expired",
                           f"job {job.public_id}'s change result was deleted on {expired} by the server's "
                           "retention rule (SCAR3D_JOB_RESULTS_DAYS); the job's summary, its change objects "
                           "(GET /v1/sites/{site}/changes) and its version remain")  # fmt: skip
        raise ApiError(404, "job-has-no-result", f"a {job.kind} job has no change result; see its version")
    return job.result_location


def _result_doc(state: StateDep, job: Job) -> dict[str, Any]:
    return json.loads(state.storage.read_bytes(f"{_require_result(job)}/result.json"))  # type: ignore[no-any-return]


@router.get("/jobs/{job_id}/result")
def job_result(job: ReadJob, db: SessionDep, state: StateDep) -> dict[str, Any]:
    """Per view: registration status, pose, mask URLs, labelled regions; change objects; the masks at the
    batch's extra target cameras; the new version."""
    doc = _result_doc(state, job)
    base = f"/v1/jobs/{job.public_id}"
    views = []
    for entry in doc.get("views", []):
        view = {k: v for k, v in entry.items() if k != "masks"}
        masks = entry.get("masks") or {}
        view["masks"] = {
            kind: f"{base}/views/{Path(rel).parent.name}/{kind}.png" for kind, rel in masks.items()
        }
        views.append(view)
    targets = []
    for entry in doc.get("targets", []):
        target = {k: v for k, v in entry.items() if k != "masks"}
        target["masks"] = {
            kind: f"{base}/targets/{Path(rel).parent.name}/{kind}.png" for kind, rel in entry["masks"].items()
        }
        targets.append(target)
    site = crud.site_by_id(db, job.site_id)
    name = site.name if site else ""
    new_version = job.result_version
    return {
        "job": job.public_id,
        "site": name,
        "base_version": doc.get("base_version", job.base_version),
        "new_version": new_version,
        "version": None if new_version is None else f"/v1/sites/{name}/versions/{new_version}",
        "views": views,
        "objects": doc.get("objects", []),
        "targets": targets,
        "seconds": doc.get("seconds", {}),
    }


CORS = {"Access-Control-Allow-Origin": "*", "Access-Control-Expose-Headers": "Content-Length"}


@router.get("/jobs/{job_id}/recording.rrd", response_class=Response,
            responses={200: {"content": {"application/octet-stream": {}}}})  # fmt: skip
def recording(
    job_id: str,
    db: SessionDep,
    state: StateDep,
    request: Request,
    token: Annotated[str | None, Query(description="Signed link token from the job's links.")] = None,
) -> Response:
    """The job's rerun recording; with the signed `token` of the job's links no key is needed (the
    rerun web viewer opens it by URL), and CORS allows any origin."""
    if token is not None:
        job = crud.get_job(db, job_id)
        if job is None or not _secret(state) or not verify(_secret(state), job_id, token, time.time()):
            raise ApiError(
                403, "forbidden", "the recording link is invalid or expired; GET the job for a new one"
            )
    else:
        job = readable_job(job_id, db, get_principal(request, state, db))
    key = f"{_require_result(job)}/recording.rrd"
    if not state.storage.exists(key):
        raise ApiError(404, "no-recording", f"job {job.public_id} has no recording (recordings were off)")
    return stored_file(state.storage, key, "application/octet-stream", CORS)


@router.get("/jobs/{job_id}/views/{name}/{kind}.png", response_class=Response,
            responses={200: {"content": {"image/png": {}}}})  # fmt: skip
def view_image(job: ReadJob, state: StateDep, name: str, kind: MaskKind) -> Response:
    """A view's change, addition or removal mask (PNG 0/255), the photo it was computed on, or the
    baseline render it was compared with."""
    location = _require_result(job)
    key = f"{location}/views/{name}/{kind}.png"
    if not VIEW_NAME.match(name) or name in (".", "..") or not state.storage.exists(key):
        raise ApiError(404, "view-not-found", f"job {job.public_id} has no {kind} image for view {name!r}; "
                       "GET .../result lists the views")  # fmt: skip
    return stored_file(state.storage, key, "image/png")


@router.get("/jobs/{job_id}/targets/{name}/{kind}.png", response_class=Response,
            responses={200: {"content": {"image/png": {}}}})  # fmt: skip
def target_image(job: ReadJob, state: StateDep, name: str, kind: TargetKind) -> Response:
    """The change, addition or removal mask (PNG 0/255) at one of the batch's extra target cameras, or
    the baseline rendered there."""
    location = _require_result(job)
    key = f"{location}/targets/{name}/{kind}.png"
    if not VIEW_NAME.match(name) or name in (".", "..") or not state.storage.exists(key):
        raise ApiError(404, "target-not-found", f"job {job.public_id} has no {kind} image for target "
                       f"{name!r}; GET .../result lists the targets")  # fmt: skip
    return stored_file(state.storage, key, "image/png")
