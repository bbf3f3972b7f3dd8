"""Content-addressed version storage (service/versionstore.py) and retention with garbage
collection (service/gc.py) on a crafted history."""

from __future__ import annotations

import hashlib
import json
import os
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
import torch
from sqlalchemy.orm import Session, sessionmaker
from typer.testing import CliRunner

from scar3d_core.scene.gaussians import spatial_order
from scar3d_core.scene.ply import write_ply
from service.cli import app as cli_app
from service.db import crud
from service.db.migrate import upgrade
from service.db.models import Job, SceneVersion
from service.db.session import make_engine, make_sessionmaker, transaction
from service.gc import RetentionPolicy, VersionStamp, collect_site, versions_to_keep
from service.storage import Storage
from service.versionstore import (
    ChunkConfig,
    blob_root,
    iter_file,
    listing,
    materialize,
    ply_boundaries,
    read_files,
    store_version,
)
from tests.render.scenes import random_model

GAUSSIANS = 20_000
NOW = datetime(2026, 12, 13, 12, 0, tzinfo=UTC)


def _bundle(folder: Path, model, images: dict[str, bytes], version: int) -> Path:  # type: ignore[no-untyped-def]
    (folder / "images").mkdir(parents=True)
    (folder / "sfm").mkdir()
    write_ply(model, folder / "scene.ply")
    for name, data in images.items():
        (folder / "images" / name).write_bytes(data)
    (folder / "sfm" / "points3D.bin").write_bytes(b"points" * 1000)
    (folder / "manifest.json").write_text(f'{{"version": {version}}}')
    return folder


def stored_history(storage: Storage, factory: sessionmaker[Session], site_id: int, tmp_path: Path, count: int,
                   seed: int, photos: int, gaussians: int, age_days: int,
                   pinned: tuple[int, ...] = ()) -> dict[int, str]:  # fmt: skip
    """`count` versions of a site stored content-addressed with their rows, each dropping 100
    Gaussians and adding one photo to the previous (version n made `age_days - n` days before
    NOW); the bundles stay under tmp_path/b<n>. Returns {version: location}."""
    rng = np.random.default_rng(seed)
    images = {f"pre_{i}.png": rng.bytes(20_000) for i in range(photos)}
    model = random_model(5, gaussians, dtype=torch.float32)
    locations, base = {}, None
    for n in range(1, count + 1):
        model = model.subset(torch.arange(100, len(model)))
        images[f"post_{n}.png"] = rng.bytes(20_000)
        folder = _bundle(tmp_path / f"b{n}", model, images, n)
        locations[n] = f"sites/{site_id}/versions/{n}-job{n}-a1"
        store_version(storage, folder, locations[n], base)
        base = read_files(storage, locations[n])
        made = NOW - timedelta(days=age_days - n)
        with transaction(factory) as db:
            db.add(SceneVersion(site_id=site_id, number=n, parent=n - 1 or None, location=locations[n],
                                created_at=made, pinned=n in pinned))  # fmt: skip
    return locations


def _files(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture()
def storage(tmp_path: Path) -> Storage:
    return Storage(str(tmp_path / "data" / "artifacts"))  # where SCAR3D_DATA_DIR=tmp_path/data puts it


def test_a_new_version_stores_only_the_chunks_that_changed(storage: Storage, tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    images = {f"pre_{i:04d}.png": rng.bytes(50_000) for i in range(10)}
    model = random_model(1, GAUSSIANS, dtype=torch.float32)
    v1 = _bundle(tmp_path / "v1", model, images, 1)
    first = store_version(storage, v1, "sites/1/versions/1-a", None)
    assert first.new_bytes >= sum(p.stat().st_size for p in v1.rglob("*") if p.is_file())  # all new

    # Version 2: an object of 300 Gaussians removed from the middle, 200 new ones appended.
    keep = torch.ones(GAUSSIANS, dtype=torch.bool)
    keep[9000:9300] = False
    added = random_model(2, 200, dtype=torch.float32)
    model2 = type(model).cat([model.subset(torch.nonzero(keep).squeeze(1)), added])
    v2 = _bundle(tmp_path / "v2", model2, images, 2)
    base = read_files(storage, "sites/1/versions/1-a")
    second = store_version(storage, v2, "sites/1/versions/2-b", base)
    ply = (v2 / "scene.ply").stat().st_size
    assert second.new_bytes < 0.15 * ply, (second, ply)  # the images, the SfM file and most chunks shared
    assert second.new_bytes >= 200 * 248  # at least the appended Gaussians

    # Both read back complete and exact, whole and streamed.
    for location, folder in (("sites/1/versions/1-a", v1), ("sites/1/versions/2-b", v2)):
        out = materialize(storage, location, tmp_path / f"out-{folder.name}")
        assert _files(out) == _files(folder)
        streamed = b"".join(iter_file(storage, location, "scene.ply"))
        assert streamed == (folder / "scene.ply").read_bytes()
        assert listing(storage, location)["scene.ply"] == len(streamed)


def test_a_local_removal_rewrites_few_chunks_in_space_order(storage: Storage, tmp_path: Path) -> None:
    """Training leaves a region's Gaussians all through the file; `spatial_order` (what a baseline
    build stores) keeps them together, so removing one object rewrites a few chunks only."""
    model = random_model(4, GAUSSIANS, dtype=torch.float32)
    model.means = torch.rand(GAUSSIANS, 3, generator=torch.Generator().manual_seed(5)) * 4.0
    new_bytes = {}
    for name, v1_model in (("training order", model), ("space order", spatial_order(model))):
        gone = (v1_model.means - torch.tensor([2.0, 1.5, 2.5])).norm(dim=1) < 0.4  # ~0.4% of them
        v2_model = v1_model.subset(torch.nonzero(~gone).squeeze(1))
        v1 = _bundle(tmp_path / name / "v1", v1_model, {}, 1)
        v2 = _bundle(tmp_path / name / "v2", v2_model, {}, 2)
        store_version(storage, v1, f"sites/{name}/versions/1", None)
        base = read_files(storage, f"sites/{name}/versions/1")
        new_bytes[name] = store_version(storage, v2, f"sites/{name}/versions/2", base).new_bytes
    ply = (tmp_path / "space order" / "v2" / "scene.ply").stat().st_size
    assert new_bytes["space order"] < 0.2 * ply, (new_bytes, ply)  # a few of its ~150 chunks
    assert new_bytes["space order"] * 4 < new_bytes["training order"], new_bytes


def test_chunk_boundaries_depend_on_content_only() -> None:
    rng = np.random.default_rng(3)
    records = rng.integers(0, 256, size=(40_000, 248), dtype=np.uint8)
    config = ChunkConfig(records_per_chunk=256, max_records_per_chunk=2048)
    ends = ply_boundaries(records, config)
    assert ends[-1] == len(records) and all(b > a for a, b in zip([0, *ends], ends, strict=False))
    sizes = np.diff([0, *ends])
    assert 64 < sizes.mean() < 1024 and sizes.max() <= config.max_records_per_chunk

    def chunks(recs: np.ndarray) -> set[bytes]:
        cut = ply_boundaries(recs, config)
        return {hashlib.sha256(recs[a:b].tobytes()).digest() for a, b in zip([0, *cut], cut, strict=False)}

    before = chunks(records)
    after = chunks(np.concatenate([records[:20_000], records[20_050:]]))  # 50 records deleted
    assert len(after - before) <= 2 and len(before - after) <= 2


def test_a_version_stored_as_a_plain_folder_is_still_read(storage: Storage, tmp_path: Path) -> None:
    folder = _bundle(tmp_path / "legacy", random_model(4, 50, dtype=torch.float32), {"a.png": b"x" * 10}, 1)
    storage.put_dir(folder, "sites/1/versions/1-old")
    assert read_files(storage, "sites/1/versions/1-old") is None
    assert _files(materialize(storage, "sites/1/versions/1-old", tmp_path / "out")) == _files(folder)


def test_versions_to_keep_follows_each_rule() -> None:
    day = timedelta(days=1)
    history = [  # (number, age): one version every 5 days for 200 days, then 4 today
        *((n, (200 - 5 * (n - 1)) * day) for n in range(1, 41)),
        (41, timedelta(hours=5)),
        (42, timedelta(hours=3)),
        (43, timedelta(hours=2)),
        (44, timedelta(hours=1)),
    ]
    stamps = [VersionStamp(n, NOW - age, pinned=n == 3) for n, age in history]
    policy = RetentionPolicy(keep_last=2, daily_days=12, weekly_weeks=3, monthly_months=2)
    keep = versions_to_keep(stamps, policy, NOW, protected={20})
    # keep_last: 43, 44. Daily (12 days back, from 12-01 12:00): 44 for today, 40 (12-08), 39
    # (12-03). Weekly (21 days, from 11-22 12:00): ISO week 50 (Mon 12-07 to 12-13): 44; week 49: 39
    # (12-03); week 48: 38 (Sat 11-28, newer than 37 of Mon 11-23). Monthly (December, November):
    # 44 and 38. Pinned 3, protected 20.
    assert keep == {44, 43, 40, 39, 38, 3, 20}


def test_gc_keeps_what_the_policy_names_and_every_chunk_those_versions_use(
    storage: Storage, tmp_path: Path
) -> None:
    url = f"sqlite:///{tmp_path / 'gc.db'}"
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    with transaction(factory) as db:
        site_id = crud.create_site(db, "g", "").id
    locations = stored_history(storage, factory, site_id, tmp_path, 8, seed=1, photos=4, gaussians=5000,
                               age_days=40, pinned=(2,))  # fmt: skip
    expected = {f"v{n}": _files(tmp_path / f"b{n}") for n in range(1, 9)}
    with transaction(factory) as db:  # a job running on top of version 5 protects it
        job = crud.add_job(db, site_id, "batch", None, None)
        db.get(Job, job.id).state, db.get(Job, job.id).base_version = "running", 5  # type: ignore[union-attr]
    # Leftovers: a crashed attempt's folder, a chunk a job is writing right now, an old orphan chunk.
    storage.put_bytes(f"sites/{site_id}/versions/9-crashed-a1/files.json", b"{}")
    root = blob_root(locations[1])
    storage.put_bytes(f"{root}/ff/ff-fresh", b"being written")
    storage.put_bytes(f"{root}/ee/ee-old", b"orphan")
    old = time.time() - 7200
    os.utime(storage.local_path(f"{root}/ee/ee-old"), (old, old))  # type: ignore[arg-type]
    os.utime(storage.local_path(f"sites/{site_id}/versions/9-crashed-a1/files.json"), (old, old))  # type: ignore[arg-type]
    for location in locations.values():  # the stored chunks are old too
        for rel, _, _ in storage.entries(location):
            os.utime(storage.local_path(f"{location}/{rel}"), (old, old))  # type: ignore[arg-type]
    for rel, _, _ in storage.entries(root):
        if not rel.endswith("ff-fresh"):
            os.utime(storage.local_path(f"{root}/{rel}"), (old, old))  # type: ignore[arg-type]

    policy = RetentionPolicy(keep_last=2, daily_days=0, weekly_weeks=0, monthly_months=0)
    dry = collect_site(factory, storage, "g", policy, grace_s=3600, dry_run=True, now=NOW)
    assert dry.deleted_versions == [1, 3, 4, 6] and storage.exists(f"{locations[1]}/files.json")
    # The real collection through the CLI, as an operator runs it (the policy from SCAR3D_RETENTION).
    env = {"SCAR3D_DATABASE_URL": url, "SCAR3D_DATA_DIR": str(tmp_path / "data"),
           "SCAR3D_RETENTION": json.dumps(policy.to_dict()), "SCAR3D_GC_GRACE_S": "3600"}  # fmt: skip
    run = CliRunner().invoke(cli_app, ["gc", "--site", "g"], env=env)
    assert run.exit_code == 0, run.output
    assert "g: kept [2, 5, 7, 8]; deleted versions [1, 3, 4, 6]" in run.output
    assert "1 folders" in run.output
    with transaction(factory) as db:
        assert [v.number for v in crud.list_versions(db, site_id)] == [2, 5, 7, 8]
    for n in (2, 5, 7, 8):  # every file of every kept version is intact
        assert _files(materialize(storage, locations[n], tmp_path / f"check{n}")) == expected[f"v{n}"]
    for n in (1, 3, 4, 6):
        assert not storage.exists(f"{locations[n]}/files.json")
    assert not storage.exists(f"{root}/ee/ee-old") and storage.exists(f"{root}/ff/ff-fresh")
    assert not storage.exists(f"sites/{site_id}/versions/9-crashed-a1/files.json")
    assert dry.deleted_chunks > 0 and dry.freed_bytes > 0
    assert dry.deleted_folders == 5  # the 4 versions' and the crashed attempt's
    again = collect_site(factory, storage, "g", policy, grace_s=3600, now=NOW)
    assert again.deleted_versions == [] and again.deleted_chunks == 0  # nothing more to collect


def test_gc_expires_old_job_results_and_keeps_their_summaries(tmp_path: Path) -> None:
    """`results_days`: the stored change results of jobs finished longer ago go; the job rows keep
    their summaries; newer results, unfinished jobs and every version stay; the API answers 410."""
    from fastapi.testclient import TestClient

    from service.api.app import create_app
    from service.config import Settings
    from service.gc import RESULT_EXPIRED, job_folder

    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    admin = "s3d_admin_" + "r" * 40
    settings = Settings(data_dir=tmp_path / "data", database_url=url, admin_key=admin, job_results_days=30)  # type: ignore[arg-type]
    storage = settings.storage()
    with transaction(factory) as db:
        site_id = crud.create_site(db, "r", "").id
    locations = stored_history(
        storage, factory, site_id, tmp_path, 2, seed=3, photos=2, gaussians=1000, age_days=60
    )
    change = {"id": 0, "label": "removal", "box_min": [0, 0, 0], "box_max": [1, 1, 1], "views": ["v"]}
    ids = {}
    for name, state, age in (("old", "succeeded", 45), ("new", "succeeded", 5), ("failed", "failed", 40),
                             ("queued", "queued", None)):  # fmt: skip
        with transaction(factory) as db:
            job = crud.add_job(db, site_id, "batch", None, None)
            ids[name] = job.public_id
            key = f"{job_folder(job.public_id)}/a1/result"
            job.state, job.summary = state, {"objects": 1, "changes": [change]}
            job.finished_at = None if age is None else NOW - timedelta(days=age)
            job.result_location = key if state == "succeeded" else None
            job.base_version, job.result_version = (1, 2) if state == "succeeded" else (1, None)
        storage.put_bytes(f"{key}/result.json", json.dumps({"views": [], "objects": [change]}).encode())
        storage.put_bytes(f"{key}/features.npz", b"f" * 5000)
    # A lost worker's earlier attempt of the new job, and a later one still being written (too new).
    stale, fresh = f"{job_folder(ids['new'])}/a0/result/features.npz", f"{job_folder(ids['new'])}/a2/x"
    storage.put_bytes(stale, b"s" * 700)
    os.utime(storage.local_path(stale), (time.time() - 7200, time.time() - 7200))  # type: ignore[arg-type]
    storage.put_bytes(fresh, b"x")
    dry = collect_site(factory, storage, "r", RetentionPolicy(), grace_s=3600, dry_run=True, now=NOW,
                       results_days=30)  # fmt: skip
    assert sorted(dry.expired_results) == sorted([ids["old"], ids["failed"]]) and dry.expired_bytes > 10_000
    assert dry.stale_attempts == 1 and dry.stale_attempt_bytes == 700 and storage.exists(stale)
    assert storage.exists(f"{job_folder(ids['old'])}/a1/result/features.npz")  # a dry run deletes nothing
    report = collect_site(factory, storage, "r", RetentionPolicy(), grace_s=3600, now=NOW, results_days=30)
    assert sorted(report.expired_results) == sorted(dry.expired_results) and report.kept == [1, 2]
    for name in ("old", "failed"):
        assert storage.entries(job_folder(ids[name])) == []
    for name in ("new", "queued"):
        assert storage.exists(f"{job_folder(ids[name])}/a1/result/features.npz")
    assert report.stale_attempts == 1 and not storage.exists(stale) and storage.exists(fresh)
    for location in locations.values():
        assert storage.exists(f"{location}/files.json")
    with transaction(factory) as db:
        old = crud.get_job(db, ids["old"])
        assert old is not None and old.result_location is None
        assert old.summary[RESULT_EXPIRED] == NOW.isoformat() and old.summary["changes"] == [change]
    again = collect_site(factory, storage, "r", RetentionPolicy(), grace_s=3600, now=NOW, results_days=30)
    assert again.expired_results == []

    with TestClient(create_app(settings, run_jobs=False)) as http:
        headers = {"Authorization": f"Bearer {admin}"}
        gone = http.get(f"/v1/jobs/{ids['old']}/result", headers=headers)
        assert gone.status_code == 410 and gone.json()["type"].endswith("result-expired"), gone.text
        assert "retention" in gone.json()["detail"]
        assert http.get(f"/v1/jobs/{ids['old']}/views/v/change.png", headers=headers).status_code == 410
        assert "result" not in http.get(f"/v1/jobs/{ids['old']}", headers=headers).json()["links"]
        assert http.get(f"/v1/jobs/{ids['new']}/result", headers=headers).status_code == 200
        listed = http.get("/v1/sites/r/changes", headers=headers).json()
        assert {c["job"] for c in listed} == {ids["old"], ids["new"]}, listed


def test_a_stored_update_is_read_back_whole_or_not_at_all(storage: Storage, tmp_path: Path) -> None:
    """A retry reuses the bundle an earlier attempt stored (service/jobs/runner.py) only when it is
    the same base version and change result and every chunk is still there."""
    from service.jobs.queue import STORED_UPDATE
    from service.jobs.runner import _stored_update

    rng = np.random.default_rng(3)
    staged = _bundle(tmp_path / "staged", random_model(3, 2000, dtype=torch.float32),
                     {"pre_0.png": rng.bytes(20_000)}, 2)  # fmt: skip
    location = "sites/1/versions/2-job-a4"
    store_version(storage, staged, location, None)
    entry = {
        "location": location,
        "base_version": 1,
        "result_key": "jobs/job/a3/result",
        "update": {"added": 7},
    }
    job = Job(public_id="job", summary={STORED_UPDATE: entry})

    out = tmp_path / "work" / "bundle"
    assert _stored_update(job, storage, 1, "jobs/job/a3/result", out) == {"added": 7}
    assert _files(out) == _files(staged)
    assert _stored_update(job, storage, 2, "jobs/job/a3/result", tmp_path / "other") is None  # another base
    assert _stored_update(job, storage, 1, "jobs/job/a5/result", tmp_path / "other") is None  # another result
    assert not (tmp_path / "other").exists()

    files = read_files(storage, location)
    assert files is not None
    digest = files["scene.ply"]["chunks"][0][0]
    storage.delete(f"{blob_root(location)}/{digest[:2]}/{digest}")  # a collection took a chunk
    again = tmp_path / "work2" / "bundle"
    assert _stored_update(job, storage, 1, "jobs/job/a3/result", again) is None
    assert not again.exists()  # nothing half-written is left for the commit to store
