"""Database rows as the API's public bodies, with links."""

from __future__ import annotations

from sqlalchemy.orm import Session

from service.api.schemas import JobPublic, KeyPublic, SitePublic, VersionPublic
from service.db import crud
from service.db.models import ApiKey, Job, SceneVersion, Site


def site_public(db: Session, site: Site) -> SitePublic:
    latest = crud.latest_version(db, site.id)
    base = f"/v1/sites/{site.name}"
    return SitePublic(
        name=site.name, description=site.description, created_at=site.created_at,
        latest_version=latest.number if latest else None, versions=crud.count_versions(db, site.id),
        retention=site.retention,
        links={"self": base, "versions": f"{base}/versions", "latest": f"{base}/versions/latest",
               "jobs": f"{base}/jobs", "batches": f"{base}/batches", "baseline": f"{base}/baseline",
               "changes": f"{base}/changes", "retention": f"{base}/retention"},
    )  # fmt: skip


def version_public(site: Site, version: SceneVersion) -> VersionPublic:
    base = f"/v1/sites/{site.name}/versions/{version.number}"
    links = {
        "self": base,
        "scene": f"{base}/scene.ply",
        "cameras": f"{base}/cameras.json",
        "bundle": f"{base}/bundle.zip",
        "render": f"{base}/render?camera=<name from cameras.json>",
    }
    if version.job_id:
        links["job"] = f"/v1/jobs/{version.job_id}"
    return VersionPublic(
        site=site.name, number=version.number, parent=version.parent, state=version.state,
        created_at=version.created_at, gaussians=version.gaussians, cameras=version.cameras,
        images=version.images, job=version.job_id, pinned=version.pinned,
        stored_bytes=(version.info or {}).get("stored", {}).get("new_bytes"), links=links,
    )  # fmt: skip


def job_public(db: Session, job: Job) -> JobPublic:
    site = crud.site_by_id(db, job.site_id)
    name = site.name if site else ""
    base = f"/v1/jobs/{job.public_id}"
    links = {"self": base, "cancel": f"{base}/cancel", "site": f"/v1/sites/{name}"}
    if job.state == "succeeded" and job.result_location:
        links["result"] = f"{base}/result"
    if job.result_version is not None:
        links["version"] = f"/v1/sites/{name}/versions/{job.result_version}"
    return JobPublic(
        id=job.public_id, site=name, kind=job.kind, state=job.state, stage=job.stage,  # type: ignore[arg-type]
        progress=round(job.progress, 4), attempts=job.attempts, error=job.error, error_type=job.error_type,
        created_at=job.created_at, started_at=job.started_at, finished_at=job.finished_at,
        base_version=job.base_version, result_version=job.result_version,
        cancel_requested=job.cancel_requested, webhook=job.webhook_state,
        stage_seconds={k: float(v) for k, v in (job.stage_seconds or {}).items()},
        summary=job.summary or {}, links=links,
    )  # fmt: skip


def key_public(db: Session, key: ApiKey) -> KeyPublic:
    site = crud.site_by_id(db, key.site_id)
    return KeyPublic(
        id=key.id,
        prefix=key.prefix,
        site=site.name if site else "",
        scope=key.scope,
        name=key.name,
        created_at=key.created_at,
        revoked=key.revoked_at is not None,
    )
