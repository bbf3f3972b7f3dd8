"""The Celery executor: the API enqueues job ids, `scar3d worker` runs them. The queue only carries
ids; the database decides who runs what and in which order (service.jobs.queue).

- Long jobs are safe: late acknowledgement, re-delivery when a worker is lost, prefetch 1, and a
  visibility timeout longer than the longest job. A redelivered or duplicate message finds its job
  running under another lease or finished, and is dropped.
- Per-site order: a message for a job whose site is busy with an earlier job is dropped; the worker
  that finishes a job sends the site's next queued job.
- Each worker runs a sweeper: jobs whose heartbeat stopped (their worker died) are re-queued and
  sent again, runnable jobs whose message got lost are re-sent, webhooks are delivered.
"""

from __future__ import annotations

import logging
import threading
from datetime import timedelta

from celery import Celery
from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session, configure_mappers, sessionmaker

from service.config import Settings
from service.db.models import Job, utcnow
from service.db.session import make_engine, make_sessionmaker, transaction
from service.gc import ScheduledCollection
from service.jobs.queue import claim_job, recover, runnable
from service.jobs.webhooks import send_webhooks
from service.logs import log_event

log = logging.getLogger("scar3d.celery")

TASK = "scar3d.run_job"


def make_celery(settings: Settings) -> Celery:
    app = Celery("scar3d", broker=settings.broker_url)
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_default_queue=settings.queue,
        broker_transport_options={"visibility_timeout": int(settings.visibility_timeout_s)},
        broker_connection_retry_on_startup=True,
        task_ignore_result=True,
        worker_hijack_root_logger=False,
    )

    @app.task(name=TASK)
    def run_job(public_id: str) -> str:
        return _run(settings, public_id)

    return app


_factories: dict[str, sessionmaker[Session]] = {}


def _factory(settings: Settings) -> sessionmaker[Session]:
    url = settings.resolved_database_url
    if url not in _factories:  # one engine per worker process, made after the fork
        _factories[url] = make_sessionmaker(make_engine(url))
    return _factories[url]


def _run(settings: Settings, public_id: str) -> str:
    import scar3d_core.colmap_import  # noqa: F401 - cv2 before pycolmap (see that module)
    from service.jobs.runner import run_claim

    factory = _factory(settings)
    claim, state = claim_job(factory, public_id, settings.max_attempts)
    if claim is None:
        log.info(log_event("message_dropped", job=public_id, state=state))
        return state
    log.info(log_event("job_claimed", job=public_id, attempt=claim.attempts, executor="celery"))
    try:
        run_claim(settings, claim)
    finally:
        dispatch_next(settings, factory, claim.job_id)
    return "done"


def dispatch_next(settings: Settings, factory: sessionmaker[Session], job_id: int) -> None:
    """Send the next queued job of the finished job's site."""
    with transaction(factory) as db:
        site_id = db.scalar(select(Job.site_id).where(Job.id == job_id))
        row = db.execute(
            select(Job.public_id, Job.kind)
            .where(Job.site_id == site_id, runnable())
            .order_by(Job.id)
            .limit(1)
        ).first()
    if row is not None:
        CeleryDispatcher(settings, factory)(*row)


class CeleryDispatcher:
    """Sends a job id to the queue its kind belongs to and records when."""

    def __init__(self, settings: Settings, factory: sessionmaker[Session]) -> None:
        self.settings, self.factory = settings, factory
        self.app = make_celery(settings)

    def queue_for(self, kind: str) -> str:
        return self.settings.gpu_queue if kind in self.settings.gpu_job_kinds else self.settings.queue

    def __call__(self, public_id: str, kind: str) -> None:
        try:
            self.app.send_task(TASK, args=[public_id], queue=self.queue_for(kind))
        except Exception as exc:  # the broker is down: the job stays queued; a sweeper sends it later
            log.warning(log_event("enqueue_failed", job=public_id, error=type(exc).__name__))
            return
        with transaction(self.factory) as db:
            db.execute(update(Job).where(Job.public_id == public_id).values(dispatched_at=utcnow()))


def sweep(settings: Settings, factory: sessionmaker[Session], dispatch: CeleryDispatcher) -> None:
    """One round of the worker's housekeeping (see the module docstring)."""
    for job in recover(factory, settings.stale_after_s):
        log.warning(log_event("job_requeued", job=job, reason="no heartbeat"))
    cutoff = utcnow() - timedelta(seconds=settings.redispatch_s)
    with transaction(factory) as db:
        lost = db.execute(
            select(Job.public_id, Job.kind).where(
                runnable(), or_(Job.dispatched_at.is_(None), Job.dispatched_at < cutoff)
            )
        ).all()
    for public_id, kind in lost:
        dispatch(public_id, kind)
    send_webhooks(settings, factory)


def prepare_fork(settings: Settings | None = None) -> None:
    """Finish what a thread of the worker's main process could be doing, under a lock, when the
    prefork pool forks a child: the child inherits the lock held, by a thread it does not have.

    SQLAlchemy configures the ORM mappers on their first use, under a process-wide lock. Seen: the
    sweeper's first query configured them while the pool forked; the child's first query then
    waited on that lock for ever, and its job never ran. Configured here, before the sweeper
    starts, no later query takes the lock. `Settings.pipeline` is a cached property, computed
    under a lock shared by every instance (Python 3.11): computed here too, which also makes a bad
    SCAR3D_PIPELINE_CONFIG fail at start rather than at the first job."""
    configure_mappers()
    if settings is not None:
        _ = settings.pipeline


def start_sweeper(settings: Settings) -> threading.Event:
    """Run `sweep` every `settings.sweep_s` in a daemon thread; set the returned event to stop it."""
    prepare_fork(settings)
    stop = threading.Event()
    factory = make_sessionmaker(make_engine(settings.resolved_database_url))
    dispatch = CeleryDispatcher(settings, factory)

    collection = ScheduledCollection(settings, factory)

    def loop() -> None:
        while not stop.wait(settings.sweep_s):
            try:
                sweep(settings, factory, dispatch)
                collection.due()
            except Exception:
                log.exception(log_event("sweep_failed"))

    threading.Thread(target=loop, name="scar3d-sweeper", daemon=True).start()
    return stop
