"""Fixtures of the service tests: a database per backend (SQLite and the local PostgreSQL) and a
real `scar3d serve` process that can be killed and restarted (the synthetic site: tests/conftest.py)."""

from __future__ import annotations

import json
import os
import secrets
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from service.demo import ServerProcess

POSTGRES_ADMIN_URL = os.environ.get("SCAR3D_TEST_POSTGRES", "postgresql://postgres@127.0.0.1:5432/test")
ADMIN_KEY = "s3d_admin_" + "t" * 40
JOB_TIMEOUT_S = 600.0

SMALL_PIPELINE = {
    "baseline": {
        "train": {"iterations": 60, "densify_from": 30, "densify_every": 30, "max_gaussians": 20000}
    },
    "update": {"iterations": 20},
    # Photometric refinement is tested in tests/sfm; here it would add 2 s per photo to every job.
    "localize": {"refine": {"enabled": False}},
}


def _postgres_database() -> Iterator[str]:
    import psycopg

    name = f"scar3d_test_{secrets.token_hex(4)}"
    try:
        admin = psycopg.connect(POSTGRES_ADMIN_URL, autocommit=True)
    except psycopg.OperationalError as exc:
        pytest.fail(
            f"the PostgreSQL tests need a server at {POSTGRES_ADMIN_URL} ({exc}); set SCAR3D_TEST_POSTGRES"
        )
    with admin:
        admin.execute(f'CREATE DATABASE "{name}"')
    base = POSTGRES_ADMIN_URL.rsplit("/", 1)[0].replace("postgresql://", "postgresql+psycopg://", 1)
    yield f"{base}/{name}"
    with psycopg.connect(POSTGRES_ADMIN_URL, autocommit=True) as admin:
        admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path_factory.mktemp('db') / 'scar3d.db'}"
    else:
        yield from _postgres_database()


SERVER_THREADS = {"OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""The servers the tests start and their job processes run at one thread each: beside two pytest
workers on two cores, two threads per job made the job-running tests 2-5x slower
(docs/benchmarks.md "Threads"); tests/render/test_threads.py runs the kernels at two threads."""


class Server(ServerProcess):
    """`scar3d serve` on a test database with the small pipeline settings."""

    def __init__(self, root: Path, database_url: str, extra_env: dict[str, str] | None = None) -> None:
        config = root / "pipeline.json"
        config.write_text(json.dumps(SMALL_PIPELINE))
        env = {
            "SCAR3D_DATA_DIR": str(root / "data"),
            "SCAR3D_DATABASE_URL": database_url,
            "SCAR3D_ADMIN_KEY": ADMIN_KEY,
            "SCAR3D_PIPELINE_CONFIG": str(config),
            "SCAR3D_POLL_INTERVAL_S": "0.2",
            "SCAR3D_HEARTBEAT_S": "1",
            "SCAR3D_MAX_UPLOAD_BYTES": str(48 * 1024 * 1024),
            **SERVER_THREADS,
            **(extra_env or {}),
        }
        super().__init__(root, env)


@pytest.fixture(scope="module")
def server(database_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = Server(tmp_path_factory.mktemp("server"), database_url)
    srv.start()
    yield srv
    srv.stop()


def admin(server: Server) -> httpx.Client:
    return httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {ADMIN_KEY}"}, timeout=60)


def wait_job(client: httpx.Client, job_id: str, until: tuple[str, ...] = ("succeeded", "failed", "cancelled"),
             timeout: float = JOB_TIMEOUT_S) -> dict[str, object]:  # fmt: skip
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["state"] in until:
            return job  # type: ignore[no-any-return]
        time.sleep(0.3)
    raise AssertionError(f"job {job_id} did not reach {until}: {job}")
