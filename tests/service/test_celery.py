"""The Celery executor on the real PostgreSQL and Redis: an API replica that only enqueues, two
`scar3d worker` processes, batches for two sites at once, one worker killed mid-job."""

from __future__ import annotations

import json
import os
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.conftest import SyntheticSite
from tests.service.conftest import (
    ADMIN_KEY,
    SERVER_THREADS,
    SMALL_PIPELINE,
    Server,
    _postgres_database,
    wait_job,
)
from tests.service.test_http import _bundle_zip, _files

pytestmark = pytest.mark.slow

REDIS_URL = os.environ.get("SCAR3D_TEST_REDIS", "redis://127.0.0.1:6379/0")
WORKER_READY_S = 120.0


class Worker:
    def __init__(self, root: Path, env: dict[str, str], name: str) -> None:
        self.log_path = root / f"{name}.log"
        command = [
            sys.executable,
            "-c",
            "from service.cli import main; main()",
            "worker",
            "--concurrency",
            "1",
        ]
        self.process = subprocess.Popen(command, env={**os.environ, **env}, stdout=open(self.log_path, "wb"),  # noqa: SIM115
                                        stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip
        deadline = time.monotonic() + WORKER_READY_S
        while "ready." not in self.log:
            assert self.process.poll() is None, self.log[-3000:]
            assert time.monotonic() < deadline, f"the worker did not start:\n{self.log[-3000:]}"
            time.sleep(0.3)

    @property
    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def kill(self) -> None:
        os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture()
def cluster(tmp_path: Path) -> Iterator[tuple[Server, list[Worker]]]:
    database = _postgres_database()
    url = next(database)
    env = {
        "SCAR3D_EXECUTOR": "celery",
        "SCAR3D_BROKER_URL": REDIS_URL,
        "SCAR3D_QUEUE": f"scar3d-test-{secrets.token_hex(4)}",  # this test's own queue on the shared Redis
        "SCAR3D_SWEEP_S": "1",
        "SCAR3D_STALE_AFTER_S": "8",
        "SCAR3D_HEARTBEAT_S": "1",
        "SCAR3D_DATA_DIR": str(tmp_path / "shared"),  # one artifact folder: the workers' 'object store'
    }
    (tmp_path / "api").mkdir()
    api = Server(tmp_path / "api", url, extra_env=env)
    workers: list[Worker] = []
    try:
        api.start()  # migrates the new database
        config = tmp_path / "pipeline.json"
        config.write_text(json.dumps(SMALL_PIPELINE))
        worker_env = {**env, **SERVER_THREADS, "SCAR3D_DATABASE_URL": url, "SCAR3D_ADMIN_KEY": ADMIN_KEY,
                      "SCAR3D_PIPELINE_CONFIG": str(config)}  # fmt: skip
        for i in range(2):
            workers.append(Worker(tmp_path, worker_env, f"worker{i}"))
        yield api, workers
    finally:
        for worker in workers:
            worker.stop()
        api.stop()
    next(database, None)


def test_two_workers_keep_per_site_order_and_finish_a_killed_workers_job(
    cluster: tuple[Server, list[Worker]], synthetic_site: SyntheticSite
) -> None:
    api, workers = cluster
    client = httpx.Client(base_url=api.url, headers={"Authorization": f"Bearer {ADMIN_KEY}"}, timeout=60)
    sites = ["east", "west"]
    for site in sites:
        assert client.post("/v1/sites", json={"name": site}).status_code == 201
    imports = [
        client.post(f"/v1/sites/{s}/baseline", files=_bundle_zip(synthetic_site)).json()["id"] for s in sites
    ]
    post = _files(synthetic_site.post_images)
    batches = {
        s: [client.post(f"/v1/sites/{s}/batches", files=post).json()["id"] for _ in range(2)] for s in sites
    }
    for job_id in imports:
        assert wait_job(client, job_id)["state"] == "succeeded"

    # Kill the first worker once it is inside a batch job.
    deadline = time.monotonic() + 300
    victim = None
    while victim is None and time.monotonic() < deadline:
        for job_id in [j for ids in batches.values() for j in ids]:
            job = client.get(f"/v1/jobs/{job_id}").json()
            log = workers[0].log
            started = (
                f"event=job_started job={job_id}" in log and f"event=job_succeeded job={job_id}" not in log
            )
            if job["state"] == "running" and started and job["progress"] > 0.05:
                victim = job_id
                break
        time.sleep(0.2)
    assert victim is not None, "no batch job ran on the first worker"
    workers[0].kill()

    for site, ids in batches.items():
        for job_id in ids:
            job = wait_job(client, job_id)
            assert job["state"] == "succeeded", job
        versions = client.get(f"/v1/sites/{site}/versions").json()
        assert [(v["number"], v["parent"]) for v in versions] == [(1, None), (2, 1), (3, 2)]
        # Jobs committed in submission order, each on top of the version before it; none twice.
        assert [v["job"] for v in versions[1:]] == ids
    killed = client.get(f"/v1/jobs/{victim}").json()
    assert killed["attempts"] == 2 and f"event=job_started job={victim} attempt=2" in workers[1].log
    assert "event=job_requeued" in workers[1].log
