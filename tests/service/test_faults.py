"""Injected faults against a real `scar3d serve` on the local PostgreSQL (reached through a TCP proxy
the test can cut): a full disk while an upload is stored, a client that goes away mid-upload, the
database going away and coming back, the object store failing during a version commit, and the job
process killed at every stage of a batch. Faults come from failpoint files (service/faults.py)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

import httpx
import pytest

from tests.conftest import SyntheticSite
from tests.service.conftest import Server, _postgres_database, admin, wait_job
from tests.service.test_http import _files, _import_files, _key, _problem

pytestmark = pytest.mark.slow

RECOVERY_TIMEOUT_S = 60.0
CRASH_POINTS = {  # each attempt of the retried job dies at the next one
    "stage.register": "crash",
    "stage.detect": "crash",
    "stage.update": "crash",  # the change result stored
    "storage.put.blobs": "crash after 1",  # one of the new version's chunks written
    "commit.version_row": "crash",  # the bundle complete, the row not yet committed
}


class Proxy:
    """A TCP forwarder to the database that the test can cut (every connection dropped, new ones
    refused) and restore on the same port: what a database restart looks like to the service."""

    def __init__(self, upstream: tuple[str, int]) -> None:
        self.upstream = upstream
        probe = socket.create_server(("127.0.0.1", 0))
        self.port = probe.getsockname()[1]
        probe.close()
        self._sockets: list[socket.socket] = []
        self._listener: socket.socket | None = None

    def start(self) -> None:
        self._listener = socket.create_server(("127.0.0.1", self.port), reuse_port=False)
        threading.Thread(target=self._accept, args=(self._listener,), daemon=True).start()

    def stop(self) -> None:
        assert self._listener is not None
        for sock in [self._listener, *self._sockets]:  # shutdown wakes the threads blocked on them
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sock.close()
        self._sockets.clear()

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                client, _ = listener.accept()
            except OSError:
                return
            server = socket.create_connection(self.upstream)
            self._sockets += [client, server]
            for a, b in ((client, server), (server, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for sock in (src, dst):
                try:
                    sock.close()
                except OSError:
                    pass


@pytest.fixture(scope="module")
def proxy_url() -> Iterator[tuple[Proxy, str]]:
    for url in _postgres_database():
        parts = urlsplit(url)
        proxy = Proxy((parts.hostname or "127.0.0.1", parts.port or 5432))
        proxy.start()
        yield proxy, urlunsplit(parts._replace(netloc=f"{parts.username}@127.0.0.1:{proxy.port}"))
        proxy.stop()


@pytest.fixture(scope="module")
def faulty(proxy_url: tuple[Proxy, str], tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    failpoints = tmp_path_factory.mktemp("failpoints")
    env = {"SCAR3D_FAILPOINTS_DIR": str(failpoints), "SCAR3D_MAX_ATTEMPTS": str(len(CRASH_POINTS) + 1)}
    srv = Server(tmp_path_factory.mktemp("faulty"), proxy_url[1], env)
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def site(faulty: Server, synthetic_site: SyntheticSite) -> httpx.Client:
    """Site 'fx' with version 1 imported; its write key."""
    with admin(faulty) as a:
        assert a.post("/v1/sites", json={"name": "fx"}).status_code == 201
    writer = _key(faulty, "fx", "write")
    answer = writer.post("/v1/sites/fx/baseline", files=_import_files(synthetic_site))
    assert answer.status_code == 202, answer.text
    assert wait_job(writer, answer.json()["id"])["state"] == "succeeded"
    return writer


def _failpoint(server: Server, name: str, action: str) -> Path:
    path = Path(server.env["SCAR3D_FAILPOINTS_DIR"]) / name
    path.write_text(action)
    return path


def _artifacts(server: Server) -> set[str]:
    root = server.root / "data" / "artifacts"
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()}


def _versions(writer: httpx.Client) -> list[int]:
    return sorted(v["number"] for v in writer.get("/v1/sites/fx/versions").json())


def _job_ids(writer: httpx.Client) -> list[str]:
    return [j["id"] for j in writer.get("/v1/sites/fx/jobs").json()]


def test_a_full_disk_refuses_the_upload_and_keeps_what_was_stored(
    faulty: Server, site: httpx.Client, synthetic_site: SyntheticSite
) -> None:
    before, jobs, scene = _artifacts(faulty), _job_ids(site), site.get("/v1/sites/fx/versions/1/scene.ply")
    point = _failpoint(faulty, "storage.put.batches", "enospc after 1")  # the second photo fails
    answer = site.post("/v1/sites/fx/batches", files=_files(synthetic_site.post_images))
    body = _problem(answer, 507, "storage-full")
    assert "nothing was stored" in str(body["detail"])
    assert not point.exists()  # the fault happened
    assert _artifacts(faulty) == before  # the first photo written was removed again
    assert _job_ids(site) == jobs
    assert site.get("/v1/sites/fx/versions/1/scene.ply").content == scene.content


def test_a_client_gone_mid_upload_leaves_no_job_and_no_files(
    faulty: Server, site: httpx.Client, synthetic_site: SyntheticSite
) -> None:
    before, jobs = _artifacts(faulty), _job_ids(site)
    request = site.build_request("POST", "/v1/sites/fx/batches", files=_files(synthetic_site.post_images))
    body = request.read()
    head = [f"POST {request.url.raw_path.decode()} HTTP/1.1", f"Host: 127.0.0.1:{faulty.port}"]
    head += [f"{k}: {v}" for k, v in request.headers.items() if k.lower() != "host"]
    with socket.create_connection(("127.0.0.1", faulty.port)) as sock:
        sock.sendall(("\r\n".join(head) + "\r\n\r\n").encode() + body[: len(body) // 2])
        time.sleep(0.5)
    deadline = time.monotonic() + 10
    while "client_disconnected" not in faulty.log and time.monotonic() < deadline:
        time.sleep(0.2)
    assert "client_disconnected" in faulty.log
    assert _job_ids(site) == jobs and _artifacts(faulty) == before
    assert "unhandled_error" not in faulty.log


def test_the_database_going_away_gives_503_and_the_service_recovers_by_itself(
    faulty: Server, site: httpx.Client, proxy_url: tuple[Proxy, str], synthetic_site: SyntheticSite
) -> None:
    proxy = proxy_url[0]
    assert site.get("/v1/sites/fx").status_code == 200
    proxy.stop()
    try:
        answer = site.get("/v1/sites/fx")
        _problem(answer, 503, "database-unavailable")
        assert int(answer.headers["Retry-After"]) >= 1
        _problem(site.post("/v1/sites/fx/batches", files=_files(synthetic_site.post_images[:1])), 503,
                 "database-unavailable")  # fmt: skip
        assert site.get("/v1/readyz").status_code == 503
        cookie = {"scar3d_key": site.headers["Authorization"].split()[1]}
        page = httpx.get(f"{faulty.url}/ui/sites/fx", cookies=cookie)  # the dashboard: an HTML 503
        assert page.status_code == 503 and "database cannot be reached" in page.text
        assert site.get("/v1/healthz").status_code == 200  # the process itself is alive
    finally:
        proxy.start()
    deadline = time.monotonic() + RECOVERY_TIMEOUT_S
    while site.get("/v1/sites/fx").status_code != 200 and time.monotonic() < deadline:
        time.sleep(0.5)
    assert site.get("/v1/sites/fx").status_code == 200
    assert site.get("/v1/readyz").status_code == 200
    assert faulty.starts == 1 and faulty.process is not None and faulty.process.poll() is None


def test_a_store_failure_in_the_commit_then_a_retry_killed_at_every_stage(
    faulty: Server, site: httpx.Client, synthetic_site: SyntheticSite
) -> None:
    """The object store fails while the new version is written: the job fails with the reason, no
    version appears and nothing half-written stays. The retry's process is then killed at every
    stage of the batch in turn (one crash per attempt) and still commits exactly one version."""
    versions = _versions(site)
    point = _failpoint(faulty, "storage.put.blobs", "error after 1")  # a chunk written, then it fails
    answer = site.post("/v1/sites/fx/batches", files=_files(synthetic_site.post_images))
    assert answer.status_code == 202, answer.text
    job = wait_job(site, answer.json()["id"])
    assert job["state"] == "failed" and job["error_type"] == "storage-error", job
    assert f"version {versions[-1] + 1}" in str(job["error"]) and "retry" in str(job["error"])
    assert not point.exists()
    assert _versions(site) == versions  # no version appeared
    assert _version_folders(faulty) == len(versions)  # nothing at the new version's key
    index_cache = faulty.root / "data" / "cache" / "index"  # version 1 was imported without one
    assert len(list(index_cache.glob("*.npz"))) == 1

    points = [_failpoint(faulty, name, action) for name, action in CRASH_POINTS.items()]
    again = site.post(f"/v1/jobs/{job['id']}/retry")
    assert again.status_code == 202, again.text
    assert again.headers["Location"] == f"/v1/jobs/{again.json()['id']}" != f"/v1/jobs/{job['id']}"
    done = wait_job(site, again.json()["id"])
    assert [p.name for p in points if p.exists()] == []  # every crash happened
    assert done["state"] == "succeeded", done
    assert done["attempts"] == len(CRASH_POINTS) + 1 and done["result_version"] == versions[-1] + 1
    assert _versions(site) == [*versions, versions[-1] + 1]  # exactly one new version
    assert faulty.log.count("exitcode=137") == len(CRASH_POINTS)
    # The attempts after the change result was stored reuse it instead of registering again.
    assert faulty.log.count("event=change_result_reused") == 3 and "register" not in done["stage_seconds"]
    # The attempt after the one that stored the bundle and died before its row reuses that bundle.
    assert faulty.log.count("event=update_reused") == 1 and "update" not in done["stage_seconds"]
    assert done["summary"]["update"] and "stored_update" not in done["summary"]
    objects = site.get(f"/v1/jobs/{done['id']}/result").json()["objects"]
    assert done["summary"]["retry_of"] == job["id"] and done["summary"]["objects"] == len(objects)
    bundle = site.get("/v1/sites/fx/versions/latest/bundle.zip")
    assert bundle.status_code == 200 and len(bundle.content) > 0
    scratch = faulty.root / "data" / "scratch"
    assert list(scratch.glob(f"job_{done['id']}_*")) == []  # the dead attempts' work folders are gone
    assert len(list(index_cache.glob("*.npz"))) == 1  # the attempts reused the index, none left a copy
    _problem(site.post(f"/v1/jobs/{done['id']}/retry"), 409, "job-not-retryable")
    assert site.get(f"/v1/jobs/{job['id']}").json()["state"] == "failed"  # the first job's history stays


def _version_folders(server: Server) -> int:
    return len({p.split("/")[3] for p in _artifacts(server) if p.split("/")[2:3] == ["versions"]})
