"""The embedded worker pool of `scar3d serve`: a thread that claims queued jobs from the database
and runs each in its own spawned process (the heavy work never runs in the event loop)."""

from __future__ import annotations

import logging
import multiprocessing
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess
from pathlib import Path

from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from service.config import Settings
from service.db.models import Job, utcnow
from service.db.session import transaction
from service.gc import ScheduledCollection
from service.jobs.queue import Claim, claim_next, recover
from service.jobs.runner import run_in_process
from service.jobs.webhooks import send_webhooks
from service.logs import log_event

log = logging.getLogger("scar3d.executor")

STALE_CHECK_EVERY_S = 10.0
"""How often running jobs are checked for a lost heartbeat."""

Finished = Callable[[Job], None]


@dataclass
class _Running:
    claim: Claim
    process: BaseProcess
    cancel_seen: float | None = None
    started: float = field(default_factory=time.monotonic)


class LocalExecutor:
    """Runs up to `settings.workers` jobs at once, one process per job."""

    def __init__(
        self, settings: Settings, factory: sessionmaker[Session], on_finished: Finished | None = None
    ):
        self.settings, self.factory, self.on_finished = settings, factory, on_finished
        self.ctx = multiprocessing.get_context("spawn")
        self.running: dict[int, _Running] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_stale_check = 0.0
        self._gc = ScheduledCollection(settings, factory)

    def start(self) -> None:
        """Re-queue jobs a previous process left running, then start claiming."""
        requeued = recover(self.factory)
        for job in requeued:
            log.info(log_event("job_requeued", job=job, reason="left running by an earlier process"))
        self._thread = threading.Thread(target=self._loop, name="scar3d-executor", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop claiming; running jobs are stopped and re-queued (they resume on the next start)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        for run in self.running.values():
            run.process.terminate()
        for run in self.running.values():
            run.process.join(timeout=10)
        if self.running:
            with transaction(self.factory) as db:
                db.execute(
                    update(Job)
                    .where(Job.id.in_(list(self.running)), Job.state == "running")
                    .values(state="queued", lease=None, stage="re-queued at shutdown")
                )
        self.running.clear()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._tick()
            except Exception:  # the database may be restarting: keep going
                log.exception(log_event("executor_tick_failed"))
            self._stop.wait(self.settings.poll_interval_s)

    def _tick(self) -> None:
        self._reap()
        now = time.monotonic()
        if now - self._last_stale_check > STALE_CHECK_EVERY_S:
            self._last_stale_check = now
            for job in recover(self.factory, self.settings.stale_after_s):
                log.warning(log_event("job_requeued", job=job, reason="no heartbeat"))
        while len(self.running) < self.settings.workers:
            claim = claim_next(self.factory, self.settings.max_attempts)
            if claim is None:
                break
            process = self.ctx.Process(target=run_in_process, args=(self.settings, claim),
                                       name=f"scar3d-job-{claim.public_id}", daemon=True)  # fmt: skip
            process.start()
            self.running[claim.job_id] = _Running(claim, process)
            log.info(log_event("job_claimed", job=claim.public_id, attempt=claim.attempts, pid=process.pid))
        self._enforce_cancels()
        send_webhooks(self.settings, self.factory)
        self._gc.due()

    def _reap(self) -> None:
        for job_id, run in list(self.running.items()):
            if run.process.is_alive():
                continue
            run.process.join()
            del self.running[job_id]
            with transaction(self.factory) as db:
                job = db.get(Job, job_id)
                assert job is not None
                if job.state == "running" and job.lease == run.claim.lease:
                    # The process died without finishing (killed, out of memory): run it again.
                    job.state, job.lease = "queued", None
                    job.stage = f"re-queued: worker exited with code {run.process.exitcode}"
                    log.warning(log_event("job_requeued", job=job.public_id, exitcode=run.process.exitcode))
                    _clean_scratch(self.settings, job.public_id)
                elif self.on_finished is not None and job.state in ("succeeded", "failed", "cancelled"):
                    self.on_finished(job)

    def _enforce_cancels(self) -> None:
        if not self.running:
            return
        with transaction(self.factory) as db:
            wanted = set(
                db.scalars(select(Job.id).where(Job.id.in_(list(self.running)), Job.cancel_requested)).all()
            )
        now = time.monotonic()
        for job_id in wanted:
            run = self.running[job_id]
            run.cancel_seen = run.cancel_seen or now
            if now - run.cancel_seen >= self.settings.cancel_grace_s and run.process.is_alive():
                run.process.terminate()
                run.process.join(timeout=10)
                with transaction(self.factory) as db:
                    db.execute(
                        update(Job)
                        .where(Job.id == job_id, Job.lease == run.claim.lease, Job.state == "running")
                        .values(state="cancelled", stage="cancelled", lease=None, finished_at=utcnow())
                    )
                log.info(log_event("job_terminated", job=run.claim.public_id, reason="cancel grace elapsed"))


def _clean_scratch(settings: Settings, public_id: str) -> None:
    """Delete the work folders a dead attempt of the job left behind (it could not clean up)."""
    for folder in Path(settings.scratch_dir).glob(f"job_{public_id}_*"):
        shutil.rmtree(folder, ignore_errors=True)
