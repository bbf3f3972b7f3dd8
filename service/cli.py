"""`scar3d` with the service's commands (serve, db, openapi) added to the core's CLI.

The console script points here so that `scar3d_core` never imports the service (DESIGN.md)."""

from __future__ import annotations

import logging
import os
import secrets
from pathlib import Path
from typing import Annotated

import typer

from scar3d_core.cli import _fail, app
from scar3d_core.errors import Scar3dError
from service.logs import configure_logging, log_event

db_app = typer.Typer(help="The service's database schema (Alembic migrations).", no_args_is_help=True)
app.add_typer(db_app, name="db")

log = logging.getLogger("scar3d.serve")


def _settings():  # type: ignore[no-untyped-def]
    from pydantic import ValidationError

    from service.config import Settings

    try:
        return Settings()
    except ValidationError as exc:
        raise _fail(ValueError(f"bad SCAR3D_* setting: {exc}")) from exc


@db_app.command("upgrade")
def db_upgrade(revision: Annotated[str, typer.Argument(help="Target revision.")] = "head") -> None:
    """Apply migrations to SCAR3D_DATABASE_URL (default: SQLite in SCAR3D_DATA_DIR)."""
    from service.db.migrate import MigrationError, current_revision, upgrade

    settings = _settings()
    url = settings.resolved_database_url
    try:
        upgrade(url, revision)
        typer.echo(f"database at revision {current_revision(url)}")
    except MigrationError as exc:
        raise _fail(exc) from exc


@db_app.command("current")
def db_current() -> None:
    """Print the database's revision and the one this scar3d needs."""
    from service.db.migrate import current_revision, head_revision

    settings = _settings()
    typer.echo(
        f"current {current_revision(settings.resolved_database_url) or 'none'}; head {head_revision()}"
    )


def _admin_key(settings) -> None:  # type: ignore[no-untyped-def]
    """Unset admin key: make one in <data_dir>/admin_key (0600) and use it; the key is never logged."""
    from pydantic import SecretStr

    if settings.admin_key is not None:
        return
    path = Path(settings.data_dir) / "admin_key"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(f"s3d_admin_{secrets.token_urlsafe(32)}\n")
        log.info(log_event("admin_key_created", path=str(path)))
    settings.admin_key = SecretStr(path.read_text().strip())
    log.info(log_event("admin_key_loaded", path=str(path)))


@app.command()
def serve(
    host: Annotated[str, typer.Option(help="Interface to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port.")] = 8000,
    workers: Annotated[int | None, typer.Option(help="Jobs run at once (default SCAR3D_WORKERS).")] = None,
) -> None:
    """Run the HTTP API and the embedded worker pool (SQLite and a local folder by default)."""
    import uvicorn

    from service.api.app import create_app
    from service.db.migrate import MigrationError, check_current, is_empty, upgrade

    configure_logging()
    settings = _settings()
    if workers is not None:
        settings.workers = workers
    Path(settings.data_dir).mkdir(parents=True, exist_ok=True)
    url = settings.resolved_database_url
    try:
        if is_empty(url):
            log.info(log_event("database_empty", action="applying migrations", revision="head"))
            upgrade(url)
        check_current(url)
    except MigrationError as exc:
        raise _fail(exc) from exc
    _admin_key(settings)
    uvicorn.run(create_app(settings), host=host, port=port, log_level="info", access_log=False,
                timeout_keep_alive=int(settings.keep_alive_s))  # fmt: skip


@app.command()
def openapi(
    out: Annotated[Path, typer.Option(help="File to write (YAML).")] = Path("openapi.yaml"),
) -> None:
    """Write the API's OpenAPI document (checked for drift by the tests)."""
    from service.openapi import openapi_yaml

    out.write_text(openapi_yaml())
    typer.echo(f"wrote {out}")


@app.command()
def worker(
    queues: Annotated[
        str | None, typer.Option(help="Comma-separated queues (default SCAR3D_QUEUE; GPU workers: gpu).")
    ] = None,
    concurrency: Annotated[int, typer.Option(min=1, help="Jobs run at once (one process each).")] = 1,
) -> None:
    """Run jobs from the Celery broker (SCAR3D_EXECUTOR=celery on the API side)."""
    import socket

    from service.db.migrate import MigrationError, check_current
    from service.jobs.celery_app import make_celery, start_sweeper
    from service.jobs.runner import job_thread_count

    configure_logging()
    settings = _settings()
    threads = job_thread_count(settings, concurrency)  # the cores shared by `concurrency` jobs
    if threads is not None:
        settings = settings.model_copy(update={"job_threads": threads})
    try:
        check_current(settings.resolved_database_url)
    except MigrationError as exc:
        raise _fail(exc) from exc
    celery = make_celery(settings)
    try:
        stop = start_sweeper(settings)
    except (Scar3dError, ValueError) as exc:  # e.g. a bad SCAR3D_PIPELINE_CONFIG
        raise _fail(exc) from exc
    log.info(log_event("worker_started", queues=queues or settings.queue, concurrency=concurrency))
    try:
        celery.worker_main(["worker", "--queues", queues or settings.queue, "--concurrency", str(concurrency),
                            "--pool", "prefork", "--loglevel", "INFO", "--without-gossip", "--without-mingle",
                            "--hostname", f"scar3d-{os.getpid()}@{socket.gethostname()}"])  # fmt: skip
    finally:
        stop.set()


@app.command()
def gc(
    site: Annotated[str | None, typer.Option(help="Only this site (default: every site).")] = None,
    dry_run: Annotated[bool, typer.Option(help="Report what would be deleted; delete nothing.")] = False,
    grace_s: Annotated[
        float | None, typer.Option(help="Unused chunks younger than this stay (default SCAR3D_GC_GRACE_S).")
    ] = None,
) -> None:
    """Apply the sites' retention policies: delete the versions they do not keep, then the stored
    chunks and folders no kept version uses, and the change results of jobs older than
    SCAR3D_JOB_RESULTS_DAYS (when set). Safe while jobs run."""
    from service.db.migrate import MigrationError, check_current
    from service.db.session import make_engine, make_sessionmaker
    from service.gc import collect

    configure_logging()
    settings = _settings()
    try:
        check_current(settings.resolved_database_url)
        policy = settings.retention_policy()
    except (MigrationError, ValueError) as exc:
        raise _fail(exc) from exc
    factory = make_sessionmaker(make_engine(settings.resolved_database_url))
    grace = settings.gc_grace_s if grace_s is None else grace_s
    try:
        reports = collect(
            factory, settings.storage(), policy, grace, dry_run, site, settings.job_results_days
        )
    except KeyError as exc:
        raise _fail(ValueError(f"no site named {site!r}")) from exc
    verb = "would delete" if dry_run else "deleted"
    for r in reports:
        typer.echo(
            f"{r.site}: kept {r.kept}; {verb} versions {r.deleted_versions}, {r.deleted_chunks} chunks "
            f"({r.freed_bytes} bytes), {r.deleted_folders} folders; {r.stored_bytes} bytes stored"
            + (
                f"; {verb} the change results of {len(r.expired_results)} jobs ({r.expired_bytes} bytes)"
                if r.expired_results
                else ""
            )
            + (
                f"; {verb} {r.stale_attempts} stale attempt folders ({r.stale_attempt_bytes} bytes)"
                if r.stale_attempts
                else ""
            )  # fmt: skip
        )


DEMO_OUT = Path("demo_out")


@app.command()
def demo(
    out: Annotated[
        Path, typer.Option(help="Folder for the scene, the service's data, the report.")
    ] = DEMO_OUT,
    full: Annotated[bool, typer.Option(help="Full size: 60 baseline photos, 3000 iterations.")] = False,
) -> None:
    """The main job end to end over HTTP on the embedded defaults; prints the report's path."""
    from service.demo import FULL, DemoConfig, run_demo

    configure_logging()
    try:
        report = run_demo(out, FULL if full else DemoConfig(), say=typer.echo)
    except Exception as exc:
        raise _fail(exc) from exc
    typer.echo(f"report: {report.resolve()}")


def main() -> None:
    app()
