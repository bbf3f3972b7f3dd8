"""Database access as plain functions (route bodies call these, not the ORM directly)."""

from __future__ import annotations

import secrets
from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.db.models import ApiKey, Batch, BatchImage, Job, SceneVersion, Site, utcnow
from service.security import new_key

FINISHED = ("succeeded", "failed", "cancelled")
JOB_STATES = ("queued", "running", *FINISHED)


def get_site(db: Session, name: str) -> Site | None:
    return db.scalar(select(Site).where(Site.name == name))


def site_by_id(db: Session, site_id: int) -> Site | None:
    return db.get(Site, site_id)


def list_sites(db: Session, site_id: int | None = None) -> Sequence[Site]:
    query = select(Site).order_by(Site.id)
    if site_id is not None:
        query = query.where(Site.id == site_id)
    return db.scalars(query).all()


def create_site(db: Session, name: str, description: str) -> Site:
    site = Site(name=name, description=description)
    db.add(site)
    db.flush()
    return site


def latest_version(db: Session, site_id: int) -> SceneVersion | None:
    return db.scalar(
        select(SceneVersion)
        .where(SceneVersion.site_id == site_id, SceneVersion.state == "ready")
        .order_by(SceneVersion.number.desc())
        .limit(1)
    )


def get_version(db: Session, site_id: int, number: int) -> SceneVersion | None:
    return db.scalar(
        select(SceneVersion).where(
            SceneVersion.site_id == site_id, SceneVersion.number == number, SceneVersion.state == "ready"
        )
    )


def list_versions(db: Session, site_id: int) -> Sequence[SceneVersion]:
    return db.scalars(
        select(SceneVersion)
        .where(SceneVersion.site_id == site_id, SceneVersion.state == "ready")
        .order_by(SceneVersion.number)
    ).all()


def count_versions(db: Session, site_id: int) -> int:
    return int(db.scalar(select(func.count()).where(SceneVersion.site_id == site_id)) or 0)


def create_key(db: Session, site_id: int, scope: str, name: str) -> tuple[ApiKey, str]:
    """A new site key; the secret is returned once and only its hash is stored."""
    key, prefix, hashed = new_key()
    row = ApiKey(prefix=prefix, hash=hashed, site_id=site_id, scope=scope, name=name)
    db.add(row)
    db.flush()
    return row, key


def key_by_prefix(db: Session, prefix: str) -> ApiKey | None:
    return db.scalar(select(ApiKey).where(ApiKey.prefix == prefix, ApiKey.revoked_at.is_(None)))


def list_keys(db: Session) -> Sequence[ApiKey]:
    return db.scalars(select(ApiKey).order_by(ApiKey.id)).all()


def revoke_key(db: Session, key_id: int) -> ApiKey | None:
    row = db.get(ApiKey, key_id)
    if row is not None and row.revoked_at is None:
        row.revoked_at = utcnow()
    return row


def batch_by_idempotency_key(db: Session, site_id: int, key: str) -> Batch | None:
    return db.scalar(select(Batch).where(Batch.site_id == site_id, Batch.idempotency_key == key))


def add_batch(db: Session, site_id: int, kind: str, content: str, location: str, key: str | None,
              images: list[BatchImage], total: int, options: dict[str, object]) -> Batch:  # fmt: skip
    batch = Batch(site_id=site_id, kind=kind, content_hash=content, location=location, idempotency_key=key,
                  total_bytes=total, options=options)  # fmt: skip
    batch.images = images
    db.add(batch)
    db.flush()
    return batch


def add_job(db: Session, site_id: int, kind: str, batch_id: int | None, webhook_url: str | None) -> Job:
    job = Job(public_id=secrets.token_hex(12), site_id=site_id, kind=kind, batch_id=batch_id,
              webhook_url=webhook_url)  # fmt: skip
    db.add(job)
    db.flush()
    return job


def get_job(db: Session, public_id: str) -> Job | None:
    return db.scalar(select(Job).where(Job.public_id == public_id))


def job_for_batch(db: Session, batch_id: int) -> Job | None:
    return db.scalar(select(Job).where(Job.batch_id == batch_id).order_by(Job.id.desc()).limit(1))


def list_jobs(db: Session, site_id: int, state: str | None = None, limit: int = 100) -> Sequence[Job]:
    query = select(Job).where(Job.site_id == site_id).order_by(Job.id.desc()).limit(limit)
    if state is not None:
        query = query.where(Job.state == state)
    return db.scalars(query).all()


def jobs_by_state(db: Session) -> dict[str, int]:
    rows = db.execute(select(Job.state, func.count()).group_by(Job.state)).all()
    counts = dict.fromkeys(JOB_STATES, 0)
    counts.update({state: int(n) for state, n in rows})
    return counts


def has_unfinished_baseline_job(db: Session, site_id: int) -> bool:
    return (
        db.scalar(
            select(func.count()).where(
                Job.site_id == site_id,
                Job.kind.in_(("build", "import")),
                Job.state.in_(("queued", "running")),
            )
        )
        or 0
    ) > 0


def change_jobs(db: Session, site_id: int, since: int) -> Sequence[Job]:
    """The site's succeeded batch jobs that committed a version after `since`, in version order."""
    return db.scalars(
        select(Job)
        .where(
            Job.site_id == site_id, Job.kind == "batch", Job.state == "succeeded", Job.result_version > since
        )
        .order_by(Job.result_version)
    ).all()
