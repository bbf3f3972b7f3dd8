"""The FastAPI app: `create_app(settings)`; `scar3d serve` runs it with uvicorn."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import APIRouter, FastAPI

from scar3d_core import __version__
from service.api import dashboard, errors
from service.api.deps import AppState
from service.api.limits import BodyLimit
from service.api.routes import batches, health, jobs, keys, sites, versions
from service.api.schemas import PROBLEM_RESPONSES, Problem
from service.config import Settings
from service.db.session import make_engine, make_sessionmaker
from service.jobs.executor import LocalExecutor
from service.logs import configure_logging, log_event
from service.metrics import Metrics

log = logging.getLogger("scar3d.api")

DESCRIPTION = """Keeps 3D Gaussian Splatting models of real places up to date: upload a site's
baseline, then sparse batches of new photos; each batch job registers them, finds added and removed
objects and commits the next scene version. Errors are RFC 9457 problem+json."""


def create_app(settings: Settings | None = None, run_jobs: bool = True) -> FastAPI:
    """The app; with `run_jobs` (and settings.workers > 0) it runs the embedded worker pool, or with
    executor 'celery' it sends new jobs to `scar3d worker` processes through the broker."""
    settings = settings or Settings()
    configure_logging()
    engine = make_engine(settings.resolved_database_url)
    factory = make_sessionmaker(engine)
    storage = settings.storage()
    metrics = Metrics(factory)
    embedded = settings.executor == "local" and run_jobs and settings.workers > 0
    executor = LocalExecutor(settings, factory, metrics.job_finished) if embedded else None
    state = AppState(settings, factory, storage)
    if settings.executor == "celery":
        from service.jobs.celery_app import CeleryDispatcher

        state.dispatch = CeleryDispatcher(settings, factory)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if executor is not None:
            executor.start()
            log.info(log_event("executor_started", workers=settings.workers))
        try:
            yield
        finally:
            if executor is not None:
                executor.stop()
            engine.dispose()

    app = FastAPI(title="scar3d", version=__version__, description=DESCRIPTION, lifespan=lifespan)
    app.state.scar3d = state
    app.state.metrics = metrics
    app.state.executor = executor
    errors.install(app)
    app.middleware("http")(metrics.middleware)
    app.add_middleware(BodyLimit, max_bytes=settings.max_upload_bytes)
    v1 = APIRouter(prefix="/v1", responses=PROBLEM_RESPONSES)
    for module in (sites, versions, batches, jobs, keys, health):
        v1.include_router(module.router)
    app.include_router(v1)
    app.include_router(dashboard.router)
    _problem_schema_in_openapi(app)
    return app


SITE = "$response.body#/name"
JOB = "$response.body#/id"
LINKS: dict[tuple[str, str, str], dict[tuple[str, str], dict[str, str]]] = {
    ("post", "/v1/sites", "201"): {
        ("get", "/v1/sites/{site}"): {"site": SITE},
        ("get", "/v1/sites/{site}/versions"): {"site": SITE},
        ("get", "/v1/sites/{site}/jobs"): {"site": SITE},
        ("post", "/v1/sites/{site}/baseline"): {"site": SITE},
        ("post", "/v1/sites/{site}/batches"): {"site": SITE},
        ("post", "/v1/sites/{site}/refit"): {"site": SITE},
        ("get", "/v1/sites/{site}/changes"): {"site": SITE},
        ("put", "/v1/sites/{site}/retention"): {"site": SITE},
    },
    ("post", "/v1/keys", "201"): {("delete", "/v1/keys/{key_id}"): {"key_id": "$response.body#/id"}},
    **{
        ("post", upload, "202"): {
            ("get", "/v1/jobs/{job_id}"): {"job_id": JOB},
            ("post", "/v1/jobs/{job_id}/cancel"): {"job_id": JOB},
            ("post", "/v1/jobs/{job_id}/retry"): {"job_id": JOB},
            ("get", "/v1/jobs/{job_id}/result"): {"job_id": JOB},
        }
        for upload in (
            "/v1/sites/{site}/baseline",
            "/v1/sites/{site}/batches",
            "/v1/sites/{site}/refit",
            "/v1/jobs/{job_id}/retry",
        )  # fmt: skip
    },
    ("post", "/v1/jobs/{job_id}/cancel", "202"): {
        ("get", "/v1/jobs/{job_id}"): {"job_id": JOB},
        ("post", "/v1/jobs/{job_id}/retry"): {"job_id": JOB},
    },
}
"""OpenAPI links (what a response's ids lead to), for clients and schemathesis' stateful phase:
(method, path, status) -> {(method, path of the linked operation): {parameter: expression}}."""


def _problem_schema_in_openapi(app: FastAPI) -> None:
    """The error responses refer to components.schemas.Problem; put it there. Adds LINKS."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = build()
            schema.setdefault("components", {}).setdefault("schemas", {})["Problem"] = (
                Problem.model_json_schema()
            )
            _add_links(schema)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def _add_links(schema: dict[str, Any]) -> None:
    paths = schema["paths"]
    for (method, path, status), targets in LINKS.items():
        response = paths[path][method]["responses"][status]
        response["links"] = {
            paths[target][verb]["operationId"]: {"operationId": paths[target][verb]["operationId"],
                                                 "parameters": parameters}
            for (verb, target), parameters in targets.items()
        }  # fmt: skip
