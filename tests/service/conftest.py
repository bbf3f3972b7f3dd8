"""Fixtures of the service tests: a small synthetic site, a database per backend (SQLite and the
local PostgreSQL), and a real `scar3d serve` process that can be killed and restarted."""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import httpx
import pytest

POSTGRES_ADMIN_URL = os.environ.get("SCAR3D_TEST_POSTGRES", "postgresql://postgres@127.0.0.1:5432/test")
ADMIN_KEY = "s3d_admin_" + "t" * 40
SERVER_START_S = 120.0
JOB_TIMEOUT_S = 600.0

SMALL_PIPELINE = {
    "baseline": {
        "train": {"iterations": 60, "densify_from": 30, "densify_every": 30, "max_gaussians": 20000}
    },
    "update": {"iterations": 20},
}


@dataclass
class SyntheticSite:
    scene: object
    bundle: object
    pre_images: list[Path]
    post_images: list[Path]


@pytest.fixture(scope="session")
def synthetic_site(tmp_path_factory: pytest.TempPathFactory) -> SyntheticSite:
    """A small room (30 dense views, 4 post views with one inserted object) and its baseline bundle."""
    from scar3d_core.pipeline import BaselineConfig, build_baseline
    from scar3d_core.synthetic import ScenarioConfig, generate_scenario, load_scene
    from scar3d_core.synthetic.cameras import CameraConfig
    from scar3d_core.train import TrainConfig

    # SCAR3D_TEST_CACHE: a folder to keep the site in between runs (while working on these tests).
    cache = os.environ.get("SCAR3D_TEST_CACHE")
    root = Path(cache) / "service_site" if cache else tmp_path_factory.mktemp("service_site")
    if (root / "bundle" / "manifest.json").is_file():
        from scar3d_core.scene.bundle import load_bundle
        from scar3d_core.synthetic import load_scene

        scene = load_scene(root / "scene")
        pre = sorted((scene.root / "pre" / "images").iterdir())
        post = sorted((scene.root / "post" / "images").iterdir())
        return SyntheticSite(scene, load_bundle(root / "bundle"), pre, post)
    config = replace(ScenarioConfig(layout_seed=1, change="insert", objects=1),
                     cameras=CameraConfig(pre_views=30, post_views=4, test_views=0))  # fmt: skip
    scene = load_scene(generate_scenario(root / "scene", config))
    train = TrainConfig(iterations=150, max_gaussians=30_000, densify_from=50, densify_every=50)
    bundle, _ = build_baseline(scene.root / "pre" / "images", root / "bundle", BaselineConfig(train=train))
    pre = sorted((scene.root / "pre" / "images").iterdir())
    post = sorted((scene.root / "post" / "images").iterdir())
    return SyntheticSite(scene, bundle, pre, post)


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


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class Server:
    """`scar3d serve` in its own process group, killable at any moment and restartable on the same state."""

    def __init__(self, root: Path, database_url: str, extra_env: dict[str, str] | None = None) -> None:
        self.root = root
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        config = root / "pipeline.json"
        config.write_text(json.dumps(SMALL_PIPELINE))
        self.env = {
            **os.environ,
            "SCAR3D_DATA_DIR": str(root / "data"),
            "SCAR3D_DATABASE_URL": database_url,
            "SCAR3D_ADMIN_KEY": ADMIN_KEY,
            "SCAR3D_PIPELINE_CONFIG": str(config),
            "SCAR3D_POLL_INTERVAL_S": "0.2",
            "SCAR3D_HEARTBEAT_S": "1",
            "SCAR3D_MAX_UPLOAD_BYTES": str(48 * 1024 * 1024),
            **(extra_env or {}),
        }
        self.process: subprocess.Popen[bytes] | None = None
        self.starts = 0

    @property
    def log(self) -> str:
        return "".join((self.root / f"server{i}.log").read_text(errors="replace") for i in range(self.starts))

    def start(self) -> None:
        log = open(self.root / f"server{self.starts}.log", "wb")  # noqa: SIM115 - kept for the process
        self.starts += 1
        command = [
            sys.executable,
            "-c",
            "from service.cli import main; main()",
            "serve",
            "--port",
            str(self.port),
        ]
        self.process = subprocess.Popen(command, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                        start_new_session=True)  # fmt: skip
        deadline = time.monotonic() + SERVER_START_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"scar3d serve exited:\n{self.log[-3000:]}")
            try:
                if httpx.get(f"{self.url}/v1/readyz", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        raise RuntimeError(f"scar3d serve did not get ready:\n{self.log[-3000:]}")

    def kill(self) -> None:
        """SIGKILL the server and its job processes (a crash, not a shutdown)."""
        assert self.process is not None
        os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()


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
