"""A job's webhook: called once when the job ends, retried with back-off; never fails the job."""

from __future__ import annotations

import logging
import threading
import time

import httpx
from sqlalchemy import and_, select, update
from sqlalchemy.orm import Session, sessionmaker

from service.config import Settings
from service.db.models import Job
from service.db.session import transaction
from service.logs import log_event

log = logging.getLogger("scar3d.webhooks")


def payload(job: Job, site: str) -> dict[str, object]:
    return {
        "id": job.public_id,
        "site": site,
        "kind": job.kind,
        "state": job.state,
        "error": job.error,
        "result_version": job.result_version,
        "links": {"self": f"/v1/jobs/{job.public_id}", "result": f"/v1/jobs/{job.public_id}/result"},
    }


def deliver(settings: Settings, factory: sessionmaker[Session], job_id: int) -> bool:
    """POST the job's outcome to its webhook URL; True when a call got a 2xx answer."""
    with transaction(factory) as db:
        job = db.get(Job, job_id)
        assert job is not None and job.webhook_url is not None
        from service.db.models import Site

        site = db.get(Site, job.site_id)
        url, body, public_id = job.webhook_url, payload(job, site.name if site else ""), job.public_id
    wait = settings.webhook_backoff_s
    ok = False
    for attempt in range(1, settings.webhook_attempts + 1):
        try:
            answer = httpx.post(url, json=body, timeout=settings.webhook_timeout_s)
            ok = 200 <= answer.status_code < 300
            reason = str(answer.status_code)
        except httpx.HTTPError as exc:
            reason = type(exc).__name__
        if ok:
            break
        log.warning(log_event("webhook_failed", job=public_id, attempt=attempt, reason=reason))
        if attempt < settings.webhook_attempts:
            time.sleep(wait)
            wait *= 2
    with transaction(factory) as db:
        row = db.get(Job, job_id)
        if row is not None:
            row.webhook_state = "delivered" if ok else "failed"
    return ok


def send_webhooks(settings: Settings, factory: sessionmaker[Session]) -> None:
    """Start delivery (one thread each) for finished jobs whose webhook was not sent yet.

    The 'sending' mark is a compare-and-set, so two processes never deliver the same webhook."""
    with transaction(factory) as db:
        due = db.scalars(
            select(Job.id).where(
                Job.webhook_url.is_not(None),
                Job.webhook_state.is_(None),
                Job.state.in_(("succeeded", "failed", "cancelled")),
            )
        ).all()
    for job_id in due:
        with transaction(factory) as db:
            unsent = and_(Job.id == job_id, Job.webhook_state.is_(None))
            taken = db.execute(update(Job).where(unsent).values(webhook_state="sending"))
            if taken.rowcount != 1:  # type: ignore[attr-defined]
                continue
        threading.Thread(target=deliver, args=(settings, factory, job_id), daemon=True).start()
