"""Job state in the database: claiming in per-site order, progress, cancellation, recovery, and
the one transaction that commits a job's new version.

A job is claimed with a compare-and-set on its state and gets a fresh `lease` token; every later
write of that attempt (progress, commit, failure) names the lease, so an attempt that was given up
(its worker lost, the job re-queued) can never commit a version next to its successor.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

from sqlalchemy import and_, exists, select, update
from sqlalchemy.orm import Session, aliased, sessionmaker

from service.db.crud import latest_version
from service.db.models import Job, SceneVersion, utcnow
from service.db.session import transaction


class LeaseLost(RuntimeError):
    """This attempt no longer owns the job (it was re-queued, cancelled or finished elsewhere)."""


class JobCancelled(RuntimeError):
    """A cancel was requested for the job; the attempt stops at the next progress report."""


@dataclass(frozen=True)
class Claim:
    job_id: int
    public_id: str
    lease: str
    attempts: int


def runnable():  # type: ignore[no-untyped-def]
    """SQL condition: the job is queued and no earlier job of its site is queued or running."""
    other = aliased(Job)
    blocked = exists().where(
        and_(other.site_id == Job.site_id, other.id < Job.id, other.state.in_(("queued", "running")))
    )
    running = exists().where(and_(other.site_id == Job.site_id, other.state == "running"))
    return and_(Job.state == "queued", ~blocked, ~running)


def _take(factory: sessionmaker[Session], job_id: int, max_attempts: int) -> Claim | None:
    """Compare-and-set one queued job to running under a fresh lease (None: someone else took it)."""
    lease = secrets.token_hex(8)
    now = utcnow()
    with transaction(factory) as db:
        done = db.execute(
            update(Job)
            .where(Job.id == job_id, Job.state == "queued")
            .values(
                state="running",
                lease=lease,
                attempts=Job.attempts + 1,
                started_at=now,
                heartbeat_at=now,
                stage="starting",
                error=None,
                error_type=None,
            )  # fmt: skip
        )
        if done.rowcount != 1:  # type: ignore[attr-defined]
            return None
        job = db.get(Job, job_id)
        assert job is not None
        if job.attempts > max_attempts:
            job.state, job.finished_at, job.lease = "failed", now, None
            job.error_type = "too-many-attempts"
            job.error = f"the job was interrupted {job.attempts - 1} times; giving up (max_attempts)"
            return None
        return Claim(job_id, job.public_id, lease, job.attempts)


def claim_next(factory: sessionmaker[Session], max_attempts: int) -> Claim | None:
    """Take the oldest runnable queued job: no earlier job of its site is queued or running."""
    with transaction(factory) as db:
        candidates = db.scalars(select(Job.id).where(runnable()).order_by(Job.id).limit(8)).all()
    for job_id in candidates:
        claim = _take(factory, job_id, max_attempts)
        if claim is not None:
            return claim
    return None


def claim_job(factory: sessionmaker[Session], public_id: str, max_attempts: int) -> tuple[Claim | None, str]:
    """Take one named job if it may run now; else (None, its state: 'queued' when it must wait its
    turn, 'running' when another attempt holds it, a finished state, or 'missing')."""
    with transaction(factory) as db:
        row = db.execute(select(Job.id, Job.state).where(Job.public_id == public_id)).first()
        if row is None:
            return None, "missing"
        job_id, state = row
        may_run = db.scalar(select(Job.id).where(Job.id == job_id, runnable())) is not None
    if not may_run:
        return None, state
    claim = _take(factory, job_id, max_attempts)
    if claim is not None:
        return claim, "running"
    with transaction(factory) as db:
        return None, db.scalar(select(Job.state).where(Job.id == job_id)) or "missing"


def report(factory: sessionmaker[Session], claim: Claim, stage: str, progress: float,
           stage_seconds: dict[str, float] | None = None) -> None:  # fmt: skip
    """Progress and heartbeat of a running attempt; raises JobCancelled or LeaseLost."""
    values: dict[str, Any] = {"stage": stage[:500], "progress": max(0.0, min(1.0, progress)),
                              "heartbeat_at": utcnow()}  # fmt: skip
    if stage_seconds is not None:
        values["stage_seconds"] = stage_seconds
    with transaction(factory) as db:
        done = db.execute(update(Job).where(Job.id == claim.job_id, Job.lease == claim.lease,
                                            Job.state == "running").values(**values))  # fmt: skip
        if done.rowcount != 1:  # type: ignore[attr-defined]
            raise LeaseLost(f"job {claim.public_id}: this attempt no longer owns it")
        if db.scalar(select(Job.cancel_requested).where(Job.id == claim.job_id)):
            raise JobCancelled(f"job {claim.public_id} was cancelled")


def finish(
    factory: sessionmaker[Session],
    claim: Claim,
    state: str,
    error: str | None = None,
    error_type: str | None = None,
    summary: dict[str, Any] | None = None,
    result_location: str | None = None,
    stage_seconds: dict[str, float] | None = None,
) -> bool:
    """End an attempt without a new version; False when the lease was lost."""
    values: dict[str, Any] = {"state": state, "finished_at": utcnow(), "lease": None, "error": error,
                              "error_type": error_type, "stage": state}  # fmt: skip
    if state == "succeeded":
        values["progress"] = 1.0
    if summary is not None:
        values["summary"] = summary
    if result_location is not None:
        values["result_location"] = result_location
    if stage_seconds is not None:
        values["stage_seconds"] = stage_seconds
    with transaction(factory) as db:
        done = db.execute(update(Job).where(Job.id == claim.job_id, Job.lease == claim.lease,
                                            Job.state == "running").values(**values))  # fmt: skip
        return bool(done.rowcount == 1)  # type: ignore[attr-defined]


def commit_version(
    factory: sessionmaker[Session],
    claim: Claim,
    version: SceneVersion,
    summary: dict[str, Any],
    result_location: str | None,
    stage_seconds: dict[str, float],
) -> None:
    """The one transaction that makes a job's new version visible and marks the job succeeded.

    The bundle must already be written completely at `version.location`. Refused (LeaseLost) when
    the attempt lost its lease, or when the site's latest version is no longer the version's parent.
    """
    with transaction(factory) as db:
        job = db.get(Job, claim.job_id, with_for_update=True)
        if job is None or job.lease != claim.lease or job.state != "running":
            raise LeaseLost(f"job {claim.public_id}: this attempt no longer owns it")
        latest = latest_version(db, job.site_id)
        if (latest.number if latest else None) != version.parent:
            raise LeaseLost(
                f"job {claim.public_id}: the site moved to version {latest.number if latest else None} "
                f"while the job computed on top of {version.parent}"
            )
        version.site_id, version.job_id = job.site_id, job.public_id
        db.add(version)
        job.state, job.stage, job.progress, job.finished_at, job.lease = (
            "succeeded",
            "succeeded",
            1.0,
            utcnow(),
            None,
        )
        kept = {k: v for k, v in (job.summary or {}).items() if k in KEPT_SUMMARY}
        job.result_version, job.stage_seconds = version.number, stage_seconds
        job.summary = {**kept, **summary}
        job.result_location = result_location


STORED_RESULT = "stored_result"
"""Summary entry of a job whose change result an attempt stored completely: {key, base_version}."""
STORED_UPDATE = "stored_update"
"""Summary entry of a batch job whose updated bundle an attempt stored completely (its version row
not yet committed): {location, base_version, result_key, update}."""
JOB_OPTIONS = "options"
"""Summary entry of the settings a job was submitted with (a re-fit's iterations)."""
KEPT_SUMMARY = ("retry_of", JOB_OPTIONS)
"""Summary entries a job keeps when its attempt writes the final summary."""


def note_stored(factory: sessionmaker[Session], claim: Claim, entry: str, stored: dict[str, Any]) -> None:
    """Record that this attempt stored a stage's output (`entry`: STORED_RESULT or STORED_UPDATE),
    so a later attempt of the job reuses it."""
    with transaction(factory) as db:
        job = db.get(Job, claim.job_id, with_for_update=True)
        if job is None or job.lease != claim.lease or job.state != "running":
            raise LeaseLost(f"job {claim.public_id}: this attempt no longer owns it")
        job.summary = {**(job.summary or {}), entry: stored}


def recover(factory: sessionmaker[Session], stale_after_s: float | None = None) -> list[str]:
    """Re-queue running jobs (all of them, or those without a heartbeat for `stale_after_s`).

    The attempt count is kept, so a job that keeps crashing its worker ends failed in `claim_next`.
    Returns the public ids re-queued.
    """
    with transaction(factory) as db:
        query = select(Job).where(Job.state == "running")
        if stale_after_s is not None:
            query = query.where(Job.heartbeat_at < utcnow() - timedelta(seconds=stale_after_s))
        jobs = db.scalars(query).all()
        for job in jobs:
            if job.cancel_requested:
                job.state, job.finished_at, job.stage = "cancelled", utcnow(), "cancelled"
            else:
                job.state, job.stage = "queued", "re-queued after an interrupted attempt"
            job.lease, job.dispatched_at = None, None
        return [j.public_id for j in jobs]


def cancel(db: Session, job: Job) -> None:
    """Cancel a queued job now; ask a running one to stop at its next progress report."""
    if job.state == "queued":
        job.state, job.stage, job.finished_at = "cancelled", "cancelled", utcnow()
    job.cancel_requested = True


def retry(db: Session, job: Job) -> Job:
    """A new job for a failed or cancelled job's batch (the old one stays, for its history)."""
    from service.db.crud import add_job

    again = add_job(db, job.site_id, job.kind, job.batch_id, job.webhook_url)
    options = (job.summary or {}).get(JOB_OPTIONS)
    again.summary = {"retry_of": job.public_id, **({JOB_OPTIONS: options} if options else {})}
    job.summary = {**(job.summary or {}), "retried_as": again.public_id}
    return again
