"""Prometheus metrics: jobs by state (read from the database at scrape), stage durations of
finished jobs, and request latencies by route."""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable, Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector
from sqlalchemy.orm import Session, sessionmaker
from starlette.requests import Request
from starlette.responses import Response

from service.db import crud
from service.db.models import Job

LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
STAGE_BUCKETS = (0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600, 1800, 3600)


class _JobStates(Collector):
    def __init__(self, factory: sessionmaker[Session]) -> None:
        self.factory = factory

    def collect(self) -> Iterator[GaugeMetricFamily]:
        family = GaugeMetricFamily("scar3d_jobs", "Jobs in the database by state", labels=["state"])
        try:
            with self.factory() as db:
                counts = crud.jobs_by_state(db)
        except Exception:  # the database is down: /readyz says so; the scrape still works
            counts = {}
        for state, n in counts.items():
            family.add_metric([state], n)
        yield family


class Metrics:
    def __init__(self, factory: sessionmaker[Session]) -> None:
        self.registry = CollectorRegistry()
        self.requests = Histogram(
            "scar3d_request_seconds",
            "HTTP request latency",
            ["method", "route", "status"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.stages = Histogram("scar3d_job_stage_seconds", "Seconds spent per stage of finished jobs",
                                ["kind", "stage"], buckets=STAGE_BUCKETS, registry=self.registry)  # fmt: skip
        self.finished = Counter("scar3d_jobs_finished", "Jobs finished by this process", ["kind", "state"],
                                registry=self.registry)  # fmt: skip
        self.registry.register(_JobStates(factory))

    def job_finished(self, job: Job) -> None:
        self.finished.labels(job.kind, job.state).inc()
        for stage, seconds in (job.stage_seconds or {}).items():
            self.stages.labels(job.kind, stage).observe(float(seconds))

    async def middleware(
        self, request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        start = time.perf_counter()
        status = 500
        try:
            response = await call_next(request)
            status = response.status_code
            return response
        finally:
            route: Any = request.scope.get("route")
            # Routers stay nested under /v1, so a route's path is relative to that prefix.
            path = getattr(route, "path", None)
            path = (
                "unmatched"
                if path is None
                else ("/v1" + path if request.url.path.startswith("/v1/") else path)
            )
            self.requests.labels(request.method, path, str(status)).observe(time.perf_counter() - start)
