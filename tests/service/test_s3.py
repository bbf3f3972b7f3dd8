"""Artifacts on an S3-compatible server (moto's standalone server, started here): the store round-trips
folders and streams large files; a service on it imports a baseline, runs a batch and serves downloads."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from service.demo import free_port
from service.storage import Storage
from tests.conftest import SyntheticSite
from tests.service.conftest import ADMIN_KEY, Server, wait_job
from tests.service.test_http import _bundle_zip, _files

BUCKET = "scar3d-test"
LARGE_BYTES = 96 * 1024 * 1024
STREAM_PEAK_BYTES = 32 * 1024 * 1024  # a third of the file: it is streamed, not held whole


@pytest.fixture(scope="module")
def s3(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    port = free_port()
    log = tmp_path_factory.mktemp("moto") / "moto.log"
    process = subprocess.Popen([sys.executable, "-m", "moto.server", "-p", str(port)], stdout=open(log, "wb"),  # noqa: SIM115
                               stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                httpx.get(url, timeout=1)
                break
            except httpx.HTTPError:
                assert process.poll() is None and time.monotonic() < deadline, log.read_text()[-2000:]
                time.sleep(0.2)
        options = {
            "key": "test",
            "secret": "test",
            "client_kwargs": {"endpoint_url": url, "region_name": "eu-west-1"},
        }
        import s3fs

        s3fs.S3FileSystem(**options).mkdir(BUCKET)
        yield options
    finally:
        os.killpg(process.pid, signal.SIGTERM)  # the server and any child it started
        process.wait(timeout=10)


def test_the_store_round_trips_folders_and_streams_large_files(s3: dict[str, object], tmp_path: Path) -> None:
    store = Storage(f"s3://{BUCKET}/unit", **s3)
    src = tmp_path / "bundle"
    (src / "sfm").mkdir(parents=True)
    (src / "manifest.json").write_text("{}")
    (src / "sfm" / "points3D.bin").write_bytes(os.urandom(1000))
    large = src / "scene.ply"
    with open(large, "wb") as fh:
        for _ in range(LARGE_BYTES // (1 << 20)):
            fh.write(os.urandom(1 << 20))
    tracemalloc.start()
    store.put_dir(src, "v1")
    _, upload_peak = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    received = 0
    for chunk in store.iter_bytes("v1/scene.ply"):
        received += len(chunk)
    _, download_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert received == LARGE_BYTES and store.size("v1/scene.ply") == LARGE_BYTES
    assert upload_peak < STREAM_PEAK_BYTES and download_peak < STREAM_PEAK_BYTES, (upload_peak, download_peak)
    assert store.list("v1") == ["manifest.json", "scene.ply", "sfm/points3D.bin"]
    back = store.get_dir("v1", tmp_path / "back")
    assert (back / "sfm" / "points3D.bin").read_bytes() == (src / "sfm" / "points3D.bin").read_bytes()
    assert store.local_path("v1/scene.ply") is None
    store.ping()
    store.delete("v1")
    assert store.list("v1") == []


@pytest.mark.slow
def test_a_service_on_s3_storage(
    s3: dict[str, object], synthetic_site: SyntheticSite, tmp_path: Path
) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    env = {"SCAR3D_STORAGE_URL": f"s3://{BUCKET}/service", "SCAR3D_STORAGE_OPTIONS": json.dumps(s3)}
    server = Server(tmp_path, url, extra_env=env)
    server.start()
    try:
        with httpx.Client(
            base_url=server.url, headers={"Authorization": f"Bearer {ADMIN_KEY}"}, timeout=60
        ) as a:
            assert a.post("/v1/sites", json={"name": "cloud"}).status_code == 201
            job = wait_job(
                a, a.post("/v1/sites/cloud/baseline", files=_bundle_zip(synthetic_site)).json()["id"]
            )
            assert job["state"] == "succeeded", job
            batch = wait_job(
                a, a.post("/v1/sites/cloud/batches", files=_files(synthetic_site.post_images)).json()["id"]
            )
            assert batch["state"] == "succeeded" and batch["result_version"] == 2, batch
            ply = a.get("/v1/sites/cloud/versions/2/scene.ply")
            assert ply.status_code == 200 and ply.content.startswith(b"ply")
            assert int(ply.headers["content-length"]) == len(ply.content)
            names = zipfile.ZipFile(
                io.BytesIO(a.get("/v1/sites/cloud/versions/2/bundle.zip").content)
            ).namelist()
            assert "cloud-v2/manifest.json" in names and "cloud-v2/sfm/points3D.bin" in names
            view = a.get(f"/v1/jobs/{batch['id']}/result").json()["views"][0]["masks"]["change"]
            assert a.get(view).headers["content-type"] == "image/png"
            assert a.get("/v1/readyz").json()["checks"]["storage"] == "ok"
    finally:
        server.stop()
    import s3fs

    keys = s3fs.S3FileSystem(**s3).find(f"{BUCKET}/service")
    assert any(k.endswith("/files.json") and "/versions/2-" in k for k in keys)  # content-addressed
    assert any("/blobs/" in k for k in keys)
    assert not (tmp_path / "data" / "artifacts").exists()  # nothing went to the local folder


def test_gc_on_s3_reads_object_times_and_keeps_every_file_of_the_kept_versions(
    s3: dict[str, object], tmp_path: Path
) -> None:
    """The collection on an S3 store: object ages come from LastModified, so with a grace period
    nothing just written is deleted; without one, the dropped versions' chunks go and the kept
    versions stay byte-exact."""
    from service.db import crud
    from service.db.migrate import upgrade
    from service.db.session import make_engine, make_sessionmaker, transaction
    from service.gc import RetentionPolicy, collect_site
    from service.versionstore import blob_root, materialize
    from tests.service.test_versionstore import NOW, stored_history
    from tests.service.test_versionstore import _files as _hashes

    storage = Storage(f"s3://{BUCKET}/gc", **s3)
    url = f"sqlite:///{tmp_path / 'gc.db'}"
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    with transaction(factory) as db:
        site_id = crud.create_site(db, "s3gc", "").id
    locations = stored_history(storage, factory, site_id, tmp_path, 4, seed=2, photos=1, gaussians=3000,
                               age_days=10)  # fmt: skip
    orphan = f"{blob_root(locations[1])}/ee/ee-orphan"
    storage.put_bytes(orphan, b"left by a crashed writer")
    policy = RetentionPolicy(keep_last=2, daily_days=0, weekly_weeks=0, monthly_months=0)

    fresh = collect_site(factory, storage, "s3gc", policy, grace_s=3600, now=NOW)
    assert fresh.deleted_versions == [1, 2] and fresh.deleted_chunks == 0, fresh
    assert storage.exists(orphan) and not storage.exists(f"{locations[1]}/files.json")

    swept = collect_site(factory, storage, "s3gc", policy, grace_s=0, now=NOW)
    assert swept.deleted_versions == [] and swept.deleted_chunks > 0 and swept.freed_bytes > 0, swept
    assert not storage.exists(orphan)
    for n in (3, 4):
        assert _hashes(materialize(storage, locations[n], tmp_path / f"check{n}")) == _hashes(
            tmp_path / f"b{n}"
        )
