"""The service's parts without a server: upload checks, storage keys, the job queue's ordering and
lease fencing, migrations against the models, the OpenAPI file, webhooks, the body limit, configs."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import threading
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import pytest
from fastapi import FastAPI, File, UploadFile
from fastapi.testclient import TestClient
from PIL import Image
from sqlalchemy import select

from scar3d_core.configio import ConfigError, config_from_dict, config_to_dict
from scar3d_core.pipeline import PipelineConfig
from service.api.limits import BodyLimit
from service.config import Settings
from service.db import crud
from service.db.migrate import MigrationError, check_current, current_revision, head_revision, upgrade
from service.db.models import Base, Job, SceneVersion
from service.db.session import make_engine, make_sessionmaker, transaction
from service.images import UploadError, check_image, safe_name
from service.jobs import queue
from service.jobs.webhooks import deliver
from service.storage import Storage

ROOT = Path(__file__).resolve().parents[2]


def _png(size: tuple[int, int] = (16, 12), mode: str = "RGB", fmt: str = "PNG") -> bytes:
    buffer = io.BytesIO()
    Image.new(mode, size).save(buffer, format=fmt)
    return buffer.getvalue()


def test_uploaded_images_are_decoded_and_checked_before_use() -> None:
    taken: set[str] = set()
    ok = check_image("dir/a photo.png", _png(), 10_000, taken, 0)
    assert (ok.name, ok.width, ok.height, ok.format, ok.suffix) == ("a_photo", 16, 12, "PNG", ".png")
    assert check_image("a photo.webp", _png(fmt="WEBP"), 10_000, taken, 1).name == "a_photo_2"
    with pytest.raises(UploadError, match="broken.jpg: not a readable image") as bad:
        check_image("broken.jpg", _png()[:40], 10_000, taken, 2)
    assert bad.value.type == "invalid-image"
    with pytest.raises(UploadError, match="GIF images are not accepted") as gif:
        check_image("x.png", _png(fmt="GIF"), 10_000, taken, 3)
    assert gif.value.type == "unsupported-media-type"
    with pytest.raises(UploadError, match="more than the 100 pixels") as big:
        check_image("big.png", _png((11, 10)), 100, taken, 4)
    assert big.value.type == "image-too-large"
    with pytest.raises(UploadError, match="empty"):
        check_image("e.png", b"", 100, taken, 5)


@pytest.mark.parametrize(
    ("client", "expected"),
    [("../../etc/passwd", "passwd"), ("C:\\Users\\x\\IMG 1.JPG", "IMG_1"), ("", "image_007"),
     ("....", "image_007"), ("/abs/évian?.png", "vian")],
)  # fmt: skip
def test_client_file_names_never_become_paths(client: str, expected: str) -> None:
    name = safe_name(client, set(), 7)
    assert name == expected and "/" not in name and "\\" not in name and not name.startswith(".")


@pytest.mark.parametrize("url", ["local", "memory://scar3d-test"])
def test_storage_round_trips_folders_and_refuses_escaping_keys(url: str, tmp_path: Path) -> None:
    store = Storage(str(tmp_path / "store") if url == "local" else url)
    src = tmp_path / "src"
    (src / "sub").mkdir(parents=True)
    (src / "a.txt").write_text("a")
    (src / "sub" / "b.bin").write_bytes(b"\0\1")
    assert store.put_dir(src, "sites/1/v1") == ["sites/1/v1/a.txt", "sites/1/v1/sub/b.bin"]
    assert store.list("sites/1/v1") == ["a.txt", "sub/b.bin"]
    assert b"".join(store.iter_bytes("sites/1/v1/sub/b.bin")) == b"\0\1"
    assert store.size("sites/1/v1/a.txt") == 1
    out = store.get_dir("sites/1/v1", tmp_path / "out")
    assert (out / "sub" / "b.bin").read_bytes() == b"\0\1"
    for bad in ("../x", "a/../../x", "/etc/passwd/../../x"):
        with pytest.raises(ValueError, match="not a storage key"):
            store.path(bad)
    store.delete("sites/1")
    assert store.list("sites/1/v1") == []
    store.ping()


@pytest.fixture()
def factory(tmp_path: Path):  # type: ignore[no-untyped-def]
    url = f"sqlite:///{tmp_path / 'q.db'}"
    upgrade(url)
    return make_sessionmaker(make_engine(url))


def _jobs(factory, *sites: str) -> list[str]:  # type: ignore[no-untyped-def]
    ids = []
    with transaction(factory) as db:
        made = {}
        for name in sites:
            if name not in made:
                made[name] = crud.get_site(db, name) or crud.create_site(db, name, "")
            ids.append(crud.add_job(db, made[name].id, "batch", None, None).public_id)
    return ids


def test_jobs_of_one_site_run_in_order_and_other_sites_do_not_wait(factory) -> None:  # type: ignore[no-untyped-def]
    a1, a2, b1 = _jobs(factory, "a", "a", "b")
    first = queue.claim_next(factory, max_attempts=3)
    second = queue.claim_next(factory, max_attempts=3)
    assert first is not None and second is not None
    assert (first.public_id, second.public_id) == (a1, b1)  # a2 waits for a1; b1 does not
    assert queue.claim_next(factory, max_attempts=3) is None
    assert queue.finish(factory, first, "failed", "boom", "pipeline-error")
    third = queue.claim_next(factory, max_attempts=3)
    assert third is not None and third.public_id == a2


def test_a_lost_attempt_can_never_commit_a_version(factory) -> None:  # type: ignore[no-untyped-def]
    (job_id,) = _jobs(factory, "s")
    old = queue.claim_next(factory, max_attempts=3)
    assert old is not None
    assert queue.recover(factory) == [job_id]  # e.g. the server restarted
    new = queue.claim_next(factory, max_attempts=3)
    assert new is not None and new.attempts == 2 and new.lease != old.lease
    with pytest.raises(queue.LeaseLost):
        queue.report(factory, old, "detect", 0.5)
    with pytest.raises(queue.LeaseLost):
        queue.commit_version(factory, old, SceneVersion(number=1, parent=None, location="x"), {}, None, {})
    assert not queue.finish(factory, old, "failed", "late")
    queue.commit_version(factory, new, SceneVersion(number=1, parent=None, location="y"), {"ok": 1}, None, {})
    with transaction(factory) as db:
        versions = db.scalars(select(SceneVersion)).all()
        job = crud.get_job(db, job_id)
        assert [(v.number, v.location, v.job_id) for v in versions] == [(1, "y", job_id)]
        assert job is not None and job.state == "succeeded" and job.result_version == 1


def test_a_commit_on_top_of_a_stale_version_is_refused(factory) -> None:  # type: ignore[no-untyped-def]
    _jobs(factory, "s")
    claim = queue.claim_next(factory, max_attempts=3)
    assert claim is not None
    with pytest.raises(queue.LeaseLost, match="moved to version None"):
        queue.commit_version(factory, claim, SceneVersion(number=2, parent=1, location="x"), {}, None, {})


def test_a_job_that_keeps_crashing_fails_after_max_attempts(factory) -> None:  # type: ignore[no-untyped-def]
    (job_id,) = _jobs(factory, "s")
    for _ in range(2):
        assert queue.claim_next(factory, max_attempts=2) is not None
        queue.recover(factory)
    assert queue.claim_next(factory, max_attempts=2) is None
    with transaction(factory) as db:
        job = crud.get_job(db, job_id)
        assert job is not None and job.state == "failed" and job.error_type == "too-many-attempts"


def test_cancel_and_progress(factory) -> None:  # type: ignore[no-untyped-def]
    queued, running = _jobs(factory, "a", "b")
    claim = queue.claim_next(factory, max_attempts=3)
    assert claim is not None and claim.public_id == queued
    queue.report(factory, claim, "register: photo 1/4", 0.2)
    with transaction(factory) as db:
        queue.cancel(db, crud.get_job(db, running))  # type: ignore[arg-type]
        queue.cancel(db, crud.get_job(db, queued))  # type: ignore[arg-type]
    with transaction(factory) as db:
        assert crud.get_job(db, running).state == "cancelled"  # type: ignore[union-attr]
        assert crud.get_job(db, queued).progress == pytest.approx(0.2)  # type: ignore[union-attr]
    with pytest.raises(queue.JobCancelled):
        queue.report(factory, claim, "detect", 0.5)


def test_migrations_match_the_models_and_serve_checks_the_revision(tmp_path: Path) -> None:
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    url = f"sqlite:///{tmp_path / 'm.db'}"
    with pytest.raises(MigrationError, match="scar3d db upgrade"):
        check_current(url)
    upgrade(url)
    assert current_revision(url) == head_revision()
    check_current(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == [], diff


def test_openapi_yaml_is_up_to_date() -> None:
    from service.openapi import openapi_yaml

    committed = (ROOT / "openapi.yaml").read_text()
    assert committed == openapi_yaml(), "openapi.yaml is out of date: run `scar3d openapi`"


class _Flaky(BaseHTTPRequestHandler):
    answers: list[int] = []
    bodies: list[dict[str, object]] = []

    def do_POST(self) -> None:  # noqa: N802
        _Flaky.bodies.append(json.loads(self.rfile.read(int(self.headers["Content-Length"]))))
        self.send_response(_Flaky.answers.pop(0) if _Flaky.answers else 500)
        self.end_headers()

    def log_message(self, *args: object) -> None:
        pass


@pytest.mark.parametrize(("answers", "delivered"), [([500, 200], True), ([500, 500, 500], False)])
def test_webhooks_retry_and_never_fail_the_job(factory, answers: list[int], delivered: bool) -> None:  # type: ignore[no-untyped-def]
    hook = HTTPServer(("127.0.0.1", 0), _Flaky)
    threading.Thread(target=hook.serve_forever, daemon=True).start()
    _Flaky.answers, _Flaky.bodies = list(answers), []
    (job_id,) = _jobs(factory, "s")
    with transaction(factory) as db:
        job = crud.get_job(db, job_id)
        assert job is not None
        job.state, job.webhook_url = "succeeded", f"http://127.0.0.1:{hook.server_port}/x"
        row_id = job.id
    settings = Settings(webhook_attempts=3, webhook_backoff_s=0.01)
    assert deliver(settings, factory, row_id) is delivered
    hook.shutdown()
    assert len(_Flaky.bodies) == (2 if delivered else 3) and _Flaky.bodies[0]["id"] == job_id
    with transaction(factory) as db:
        job = db.get(Job, row_id)
        assert job is not None and job.state == "succeeded"
        assert job.webhook_state == ("delivered" if delivered else "failed")


def test_the_body_limit_refuses_declared_and_streamed_bodies() -> None:
    app = FastAPI()

    @app.post("/up")
    async def up(files: list[UploadFile] = File()) -> dict[str, int]:  # noqa: B008
        return {"n": len(files)}

    app.add_middleware(BodyLimit, max_bytes=1000)
    client = TestClient(app)
    assert client.post("/up", files=[("files", ("a", b"x" * 10))]).json() == {"n": 1}
    declared = client.post("/up", files=[("files", ("a", b"x" * 5000))])
    assert declared.status_code == 413 and declared.json()["type"].endswith("payload-too-large")

    def chunks():  # type: ignore[no-untyped-def]
        yield b'--b\r\nContent-Disposition: form-data; name="files"; filename="a"\r\n\r\n'
        for _ in range(10):
            yield b"x" * 500
        yield b"\r\n--b--\r\n"

    multipart = {"Content-Type": "multipart/form-data; boundary=b"}
    streamed = client.post("/up", content=chunks(), headers=multipart)
    assert streamed.status_code == 413


def test_pipeline_configs_round_trip_through_json_and_name_bad_fields(tmp_path: Path) -> None:
    config = PipelineConfig()
    data = config_to_dict(config)
    assert config_from_dict(PipelineConfig, json.loads(json.dumps(data))) == config
    data["update"]["iterations"] = 7
    data["baseline"]["train"]["background"] = [1, 1, 1]
    changed = config_from_dict(PipelineConfig, data)
    assert changed.update.iterations == 7 and changed.baseline.train.background == (1.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match="config.detect: DetectConfig has no field 'bogus'"):
        config_from_dict(PipelineConfig, {"detect": {"bogus": 1}})
    with pytest.raises(ConfigError, match="config.update.iterations: expected an integer"):
        config_from_dict(PipelineConfig, {"update": {"iterations": "many"}})
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"update": {"iterations": 5}}))
    assert Settings(pipeline_config=path).pipeline.update.iterations == 5
    # A worker computes it before its threads start (celery_app.prepare_fork): a bad file fails there.
    from service.jobs.celery_app import prepare_fork

    settings = Settings(pipeline_config=path)
    prepare_fork(settings)
    assert settings.__dict__["pipeline"].update.iterations == 5  # cached: later reads take no lock
    path.write_text(json.dumps({"update": {"iterations": "many"}}))
    with pytest.raises(ConfigError, match="expected an integer"):
        prepare_fork(Settings(pipeline_config=path))


def test_gpu_job_kinds_go_to_the_gpu_queue() -> None:
    from service.jobs.celery_app import CeleryDispatcher

    settings = Settings(executor="celery", gpu_job_kinds=("build",), queue="cpu-q", gpu_queue="gpu-q")
    dispatcher = CeleryDispatcher(settings, make_sessionmaker(make_engine("sqlite://")))
    assert dispatcher.queue_for("build") == "gpu-q" and dispatcher.queue_for("batch") == "cpu-q"
    app = dispatcher.app
    assert app.conf.task_acks_late and app.conf.task_reject_on_worker_lost
    assert app.conf.worker_prefetch_multiplier == 1
    assert app.conf.broker_transport_options["visibility_timeout"] >= 3600


def test_signed_links_expire_and_refuse_forgeries() -> None:
    from service.security import sign, verify

    token = sign("secret", "job-1", 2_000_000_000)
    assert verify("secret", "job-1", token, now=1_000_000_000)
    assert not verify("secret", "job-1", token, now=2_000_000_001)  # expired
    assert not verify("secret", "job-2", token, now=1_000_000_000)  # another job
    assert not verify("other", "job-1", token, now=1_000_000_000)  # another server
    for bad in ("", "x", "³.abc", "2000000000.", token[:-1] + "0"):  # found by fuzzing: '³'.isdigit()
        assert not verify("secret", "job-1", bad, now=1_000_000_000)


FORK_SCRIPT = """
import importlib, os, sys, threading, time
from sqlalchemy import select
from service.db.models import Job
from service.jobs.celery_app import prepare_fork

if sys.argv[1] == "prepared":
    prepare_fork()
held = threading.Event()

def configuring() -> None:  # the sweeper thread inside SQLAlchemy's mapper configuration
    with importlib.import_module("sqlalchemy.orm.mapper")._CONFIGURE_MUTEX:
        held.set()
        time.sleep(60)

threading.Thread(target=configuring, daemon=True).start()
assert held.wait(30)
child = os.fork()  # what the prefork pool does
if child == 0:
    select(Job).compile()  # the child's first query
    os._exit(0)
deadline = time.monotonic() + float(sys.argv[2])
while time.monotonic() < deadline:
    if os.waitpid(child, os.WNOHANG) != (0, 0):
        print("child finished")
        sys.exit(0)
    time.sleep(0.05)
os.kill(child, 9)
print("child waits on the lock")
"""


@pytest.mark.parametrize(("mode", "expected"), [("prepared", "child finished"),
                                                ("unprepared", "child waits on the lock")])  # fmt: skip
def test_a_forked_pool_child_does_not_wait_on_a_lock_the_sweeper_held(mode: str, expected: str) -> None:
    """celery_app.prepare_fork: the hang seen when the pool forked while the sweeper's first query
    configured the mappers (the unprepared case shows the test reproduces it)."""
    import subprocess
    import sys

    timeout = "20" if mode == "prepared" else "3"
    out = subprocess.run([sys.executable, "-c", FORK_SCRIPT, mode, timeout], capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert out.stdout.strip() == expected, out.stderr[-2000:]


THREADS_CHILD = """
import json, os, sys
os.sched_setaffinity(0, range(min(2, os.cpu_count())))  # two cores, whatever the machine has
import numba, torch
from service.config import Settings
from service.jobs.runner import job_thread_count, limit_threads
out = {}
for name, workers, threads in [("one job", 1, 0), ("two jobs", 2, 0), ("set", 1, 1)]:
    torch.set_num_threads(2)
    numba.set_num_threads(2)
    limit_threads(job_thread_count(Settings(workers=workers, job_threads=threads), workers))
    out[name] = [torch.get_num_threads(), numba.get_num_threads()]
print(json.dumps(out))
"""


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or (os.cpu_count() or 1) < 2, reason="needs 2 cores")
def test_job_processes_share_the_cores_among_the_jobs_run_at_once() -> None:
    """`Settings.job_threads` 0: one job on two cores keeps both threads, two jobs get one each;
    a set value is used as it is. In a child started with two threads (make test runs one)."""
    env = {**os.environ, "OMP_NUM_THREADS": "2", "NUMBA_NUM_THREADS": "2", "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", THREADS_CHILD], env=env, cwd=ROOT, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    counts = json.loads(done.stdout.strip().splitlines()[-1])
    assert counts == {"one job": [2, 2], "two jobs": [1, 1], "set": [1, 1]}
