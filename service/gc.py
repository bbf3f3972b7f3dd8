"""Retention and garbage collection of scene versions (`scar3d gc`, and on a schedule in the
service): versions a site's policy does not keep are deleted, then every stored chunk no kept
version uses is deleted. With `results_days` > 0 the stored change results of jobs that finished
longer ago are deleted too (masks, renders, the recording, the fold's SIFT features: ~10 MB per
batch of 8 photos); the job row keeps its summary, so the site's change history still lists them.

Safe while jobs run: the latest version (the base of every queued job), the base version of every
running job and pinned versions are always kept; a chunk or version folder is deleted only when it
is older than `grace_s` (a job writing a new version writes its new chunks fresh, so they are
protected until its version row exists; see service/versionstore.py).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Collection
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from service.config import Settings
from service.db.models import Job, SceneVersion, Site
from service.db.session import transaction
from service.logs import log_event
from service.storage import Storage
from service.versionstore import THUMBS, blob_key, read_files, referenced, site_blobs

log = logging.getLogger("scar3d.gc")

DAYS_PER_WEEK = 7


@dataclass(frozen=True)
class RetentionPolicy:
    """Which versions of a site are kept: the union of these rules, plus pinned versions, the latest
    and the base versions of running jobs."""

    keep_last: int = 10
    """The newest versions kept whatever their age."""
    daily_days: int = 14
    """For this many days back, the newest version of each day (UTC) is kept."""
    weekly_weeks: int = 8
    """For this many weeks back, the newest version of each ISO week is kept."""
    monthly_months: int = 12
    """For this many calendar months back (this month included), the newest version of each month."""

    @classmethod
    def from_dict(cls, raw: dict[str, Any] | None) -> RetentionPolicy:
        """A policy from JSON; unknown fields or negative counts raise ValueError."""
        raw = dict(raw or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - names)
        if unknown:
            raise ValueError(f"unknown retention fields {unknown}; expected some of {sorted(names)}")
        for name, value in raw.items():
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"retention {name}: a whole number >= 0, not {value!r}")
        return cls(**raw)

    def to_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class VersionStamp:
    number: int
    created_at: datetime
    pinned: bool = False


def versions_to_keep(versions: list[VersionStamp], policy: RetentionPolicy, now: datetime,
                     protected: Collection[int] = ()) -> set[int]:  # fmt: skip
    """The numbers of the versions the policy keeps (the latest and `protected` always)."""
    if not versions:
        return set()
    newest = sorted(versions, key=lambda v: v.number, reverse=True)
    keep = {v.number for v in newest[: policy.keep_last]} | {newest[0].number} | set(protected)
    keep |= {v.number for v in versions if v.pinned}
    seen: set[tuple[str, Any]] = set()
    for v in newest:  # newest first: the first version met in a bucket is that bucket's newest
        at = v.created_at.astimezone(UTC)
        buckets: list[tuple[str, Any]] = []
        if at >= now - timedelta(days=policy.daily_days):
            buckets.append(("day", at.date()))
        if at >= now - timedelta(days=DAYS_PER_WEEK * policy.weekly_weeks):
            buckets.append(("week", at.isocalendar()[:2]))
        if (now.year - at.year) * 12 + now.month - at.month < policy.monthly_months:
            buckets.append(("month", (at.year, at.month)))
        for bucket in buckets:
            if bucket not in seen:
                seen.add(bucket)
                keep.add(v.number)
    return keep


@dataclass
class GcReport:
    """What one collection of one site did (or would do, with dry_run)."""

    site: str
    kept: list[int] = field(default_factory=list)
    deleted_versions: list[int] = field(default_factory=list)
    deleted_chunks: int = 0
    freed_bytes: int = 0
    deleted_folders: int = 0
    stored_bytes: int = 0
    """Bytes of chunks left under the site's blobs (after the collection)."""
    expired_results: list[str] = field(default_factory=list)
    """Public ids of the jobs whose stored change results were deleted (`results_days`)."""
    expired_bytes: int = 0
    """Bytes of those results."""
    stale_attempts: int = 0
    """Folders of earlier attempts of succeeded jobs (an attempt that stopped before its end) deleted."""
    stale_attempt_bytes: int = 0
    """Bytes of those folders."""


FINISHED = ("succeeded", "failed", "cancelled")
RESULT_EXPIRED = "result_expired_at"
"""Summary entry of a job whose stored change result the retention rule deleted: when (ISO 8601)."""


def collect_site(factory: sessionmaker[Session], storage: Storage, site_name: str, default: RetentionPolicy,
                 grace_s: float, dry_run: bool = False, now: datetime | None = None,
                 results_days: float = 0.0) -> GcReport:  # fmt: skip
    """Apply the site's retention policy, then delete the chunks and version folders nothing uses,
    and the stored change results of jobs finished more than `results_days` ago (0: none)."""
    now = now or datetime.now(UTC)
    report = GcReport(site_name)
    with transaction(factory) as db:
        site = db.scalar(select(Site).where(Site.name == site_name))
        if site is None:
            raise KeyError(site_name)
        policy = RetentionPolicy.from_dict(site.retention) if site.retention is not None else default
        rows = db.scalars(select(SceneVersion).where(SceneVersion.site_id == site.id)).all()
        running = db.scalars(select(Job.base_version).where(Job.site_id == site.id, Job.state == "running"))
        protected = {n for n in running if n is not None}
        stamps = [VersionStamp(v.number, v.created_at, v.pinned) for v in rows]
        keep = versions_to_keep(stamps, policy, now, protected)
        gone = [v for v in rows if v.number not in keep]
        report.kept = sorted(keep & {v.number for v in rows})
        report.deleted_versions = sorted(v.number for v in gone)
        gone_locations = [v.location for v in gone]
        kept_locations = [v.location for v in rows if v.number in keep]
        site_id = site.id
        if not dry_run:
            for v in gone:
                db.delete(v)
    if not dry_run:
        for location in gone_locations:  # after the rows: no answer points at a deleted folder
            storage.delete(location)
            storage.delete(f"{THUMBS}/{location}")
    _sweep(storage, site_id, kept_locations, time.time() - grace_s, dry_run, report)  # file times: the clock
    _sweep_attempts(factory, storage, site_id, time.time() - grace_s, dry_run, report)
    if results_days > 0:
        _expire_results(factory, storage, site_id, now - timedelta(days=results_days), now, dry_run, report)
    log.info(log_event("gc_done", site=site_name, deleted_versions=len(report.deleted_versions),
                       deleted_chunks=report.deleted_chunks, freed_bytes=report.freed_bytes,
                       expired_results=len(report.expired_results),
                       expired_bytes=report.expired_bytes,
                       stale_attempts=report.stale_attempts))  # fmt: skip
    return report


def _sweep(storage: Storage, site_id: int, kept: list[str], before: float, dry_run: bool,
           report: GcReport) -> None:  # fmt: skip
    """Delete chunks no kept version uses and version folders no row points at, older than `before`."""
    versions = f"sites/{site_id}/versions"
    root = site_blobs(f"sites/{site_id}")
    used: set[str] = set()
    for location in kept:
        files = read_files(storage, location)
        if files is not None:
            used |= referenced(files)
    for rel, size, mtime in storage.entries(root):
        digest = rel.rsplit("/", 1)[-1]
        if digest in used:
            report.stored_bytes += size
        elif mtime < before:
            if not dry_run:
                storage.delete(blob_key(root, digest))
            report.deleted_chunks += 1
            report.freed_bytes += size
        else:
            report.stored_bytes += size
    live = {location.rsplit("/", 1)[-1] for location in kept}
    folders: dict[str, float] = {}
    for rel, _, mtime in storage.entries(versions):
        name = rel.split("/", 1)[0]
        folders[name] = max(folders.get(name, 0.0), mtime)
    for name, newest in folders.items():
        if name not in live and newest < before:  # a crashed attempt's or a deleted version's
            if not dry_run:
                storage.delete(f"{versions}/{name}")
            report.deleted_folders += 1


def job_folder(public_id: str) -> str:
    """The storage folder of a job's change results, every attempt's (service/jobs/runner.py)."""
    return f"jobs/{public_id}"


def _sweep_attempts(factory: sessionmaker[Session], storage: Storage, site_id: int, before: float,
                    dry_run: bool, report: GcReport) -> None:  # fmt: skip
    """Delete the attempt folders (`jobs/<id>/a<k>/`) of the site's succeeded jobs that do not hold
    the job's result and were last written before `before` (a clock time): what an attempt that
    stopped part-way (a lost worker) left. The result's own attempt folder stays."""
    with transaction(factory) as db:
        jobs = db.execute(
            select(Job.public_id, Job.result_location).where(
                Job.site_id == site_id, Job.state == "succeeded", Job.result_location.is_not(None)
            )  # fmt: skip
        ).all()
    for public_id, location in jobs:
        root = job_folder(public_id)
        keep = str(location).removeprefix(f"{root}/").split("/", 1)[0]
        folders: dict[str, tuple[float, int]] = {}
        for rel, size, mtime in storage.entries(root):
            name = rel.split("/", 1)[0]
            newest, total = folders.get(name, (0.0, 0))
            folders[name] = (max(newest, mtime), total + size)
        for name, (newest, total) in folders.items():
            if name != keep and newest < before:
                if not dry_run:
                    storage.delete(f"{root}/{name}")
                report.stale_attempts += 1
                report.stale_attempt_bytes += total


def _expire_results(factory: sessionmaker[Session], storage: Storage, site_id: int, before: datetime,
                    now: datetime, dry_run: bool, report: GcReport) -> None:  # fmt: skip
    """Delete the stored change results of the site's jobs that finished before `before`.

    The row goes first (its result link disappears, its summary records when), then the files: an
    answer never points at a deleted result. A job that is retried later computes its result
    again."""
    with transaction(factory) as db:
        jobs = db.scalars(
            select(Job).where(
                Job.site_id == site_id,
                Job.state.in_(FINISHED),
                Job.finished_at.is_not(None),
                Job.finished_at < before,
            )  # fmt: skip
        ).all()
        expired = [j for j in jobs if not (j.summary or {}).get(RESULT_EXPIRED)]
        for job in expired:
            report.expired_results.append(job.public_id)
            report.expired_bytes += sum(size for _, size, _ in storage.entries(job_folder(job.public_id)))
            if not dry_run:
                job.summary = {**(job.summary or {}), RESULT_EXPIRED: now.isoformat()}
                job.result_location = None
    if not dry_run:
        for public_id in report.expired_results:
            storage.delete(job_folder(public_id))


def collect(factory: sessionmaker[Session], storage: Storage, default: RetentionPolicy, grace_s: float,
            dry_run: bool = False, site: str | None = None,
            results_days: float = 0.0) -> list[GcReport]:  # fmt: skip
    """Collect one site or every site (`collect_site`)."""
    with transaction(factory) as db:
        names = [site] if site is not None else list(db.scalars(select(Site.name).order_by(Site.id)))
    started = time.perf_counter()
    reports = [collect_site(factory, storage, name, default, grace_s, dry_run, results_days=results_days)
               for name in names]  # fmt: skip
    log.info(log_event("gc_finished", sites=len(reports), seconds=round(time.perf_counter() - started, 3)))
    return reports


class ScheduledCollection:
    """Runs `collect` for every site every `settings.gc_every_s` in a background thread (one at a
    time); `due()` is called from a service's housekeeping loop."""

    def __init__(self, settings: Settings, factory: sessionmaker[Session]) -> None:
        self.settings, self.factory = settings, factory
        self._last = time.monotonic()
        self._running = threading.Lock()

    def due(self) -> None:
        every = self.settings.gc_every_s
        if not every or time.monotonic() - self._last < every or self._running.locked():
            return
        self._last = time.monotonic()
        threading.Thread(target=self._run, name="scar3d-gc", daemon=True).start()

    def _run(self) -> None:
        with self._running:
            try:
                collect(self.factory, self.settings.storage(), self.settings.retention_policy(),
                        self.settings.gc_grace_s, results_days=self.settings.job_results_days)  # fmt: skip
            except Exception:
                log.exception(log_event("gc_failed"))
