"""The service through HTTP against a real `scar3d serve`, once on SQLite and once on PostgreSQL:
every endpoint, the error cases, auth isolation, idempotent uploads, ETags, cancellation, webhooks
and crash recovery (the server killed mid-job, restarted, the job finished, one new version)."""

from __future__ import annotations

import io
import json
import threading
import time
import zipfile
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from service.client import ApiProblem, Client
from tests.conftest import SyntheticSite
from tests.service.conftest import ADMIN_KEY, Server, admin, wait_job

pytestmark = pytest.mark.slow

PROBLEM = "urn:scar3d:problem:"


def _files(paths: list[Path], field: str = "images") -> list[tuple[str, tuple[str, bytes, str]]]:
    return [(field, (p.name, p.read_bytes(), "image/png")) for p in paths]


def _problem(answer: httpx.Response, status: int, type_: str) -> dict[str, object]:
    assert answer.status_code == status, (answer.status_code, answer.text)
    assert answer.headers["content-type"].startswith("application/problem+json")
    body = answer.json()
    assert body["type"] == PROBLEM + type_ and body["status"] == status and body["detail"], body
    return body  # type: ignore[no-any-return]


def _key(server: Server, site: str, scope: str) -> httpx.Client:
    with admin(server) as a:
        answer = a.post("/v1/keys", json={"site": site, "scope": scope, "name": f"{site}-{scope}"})
    assert answer.status_code == 201, answer.text
    return httpx.Client(
        base_url=server.url, headers={"Authorization": f"Bearer {answer.json()['key']}"}, timeout=60
    )


def _bundle_zip(site: SyntheticSite) -> list[tuple[str, tuple[str, bytes, str]]]:
    """The synthetic bundle as a bundle.zip upload: it carries its feature index, so a batch on the
    imported version does not build one (the COLMAP import below, tested here and in test_faults,
    does; 48 s on two cores)."""
    root = Path(site.bundle.root)  # type: ignore[attr-defined]
    data = io.BytesIO()
    with zipfile.ZipFile(data, "w") as archive:
        for path in sorted(p for p in root.rglob("*") if p.is_file()):
            archive.write(path, f"site-v1/{path.relative_to(root).as_posix()}")
    return [("bundle", ("bundle.zip", data.getvalue(), "application/zip"))]


def _import_files(site: SyntheticSite) -> list[tuple[str, tuple[str, bytes, str]]]:
    root = Path(site.bundle.root)  # type: ignore[attr-defined]
    files = _files(sorted((root / "images").iterdir()))
    files.append(("ply", ("scene.ply", (root / "scene.ply").read_bytes(), "application/octet-stream")))
    files += [
        ("colmap", (p.name, p.read_bytes(), "application/octet-stream"))
        for p in sorted((root / "sfm").glob("*.bin"))
    ]
    return files


@pytest.fixture(scope="module")
def imported(server: Server, synthetic_site: SyntheticSite) -> dict[str, object]:
    """Site 'lab' with version 1 imported from the prebuilt bundle; its write key."""
    with admin(server) as a:
        assert a.post("/v1/sites", json={"name": "lab", "description": "test room"}).status_code == 201
    writer = _key(server, "lab", "write")
    # SQLite: imported from COLMAP files (the first batch builds the feature index); PostgreSQL: the
    # bundle.zip, which carries it (test_faults runs the COLMAP import on PostgreSQL).
    sqlite = server.env["SCAR3D_DATABASE_URL"].startswith("sqlite")
    files = _import_files(synthetic_site) if sqlite else _bundle_zip(synthetic_site)
    answer = writer.post("/v1/sites/lab/baseline", files=files)
    assert answer.status_code == 202, answer.text
    job = wait_job(writer, answer.json()["id"])
    assert job["state"] == "succeeded", job
    return {"writer": writer, "job": job, "files": "colmap" if sqlite else "bundle.zip"}


def test_health_readiness_metrics_and_migrations_on_an_empty_database(server: Server) -> None:
    assert httpx.get(f"{server.url}/v1/healthz").json()["status"] == "ok"
    ready = httpx.get(f"{server.url}/v1/readyz").json()
    assert ready == {"status": "ok", "checks": {"database": "ok", "storage": "ok"}}
    assert "event=database_empty" in server.log  # `scar3d serve` migrated the new database, and said so
    assert ADMIN_KEY not in server.log
    httpx.get(f"{server.url}/v1/sites")  # one 401, counted below
    metrics = httpx.get(f"{server.url}/v1/metrics").text
    assert 'scar3d_jobs{state="queued"}' in metrics
    assert 'scar3d_request_seconds_count{method="GET",route="/v1/sites",status="401"}' in metrics


def test_sites_keys_and_isolation_between_sites(server: Server) -> None:
    with admin(server) as a:
        assert a.post("/v1/sites", json={"name": "north"}).headers["Location"] == "/v1/sites/north"
        assert a.post("/v1/sites", json={"name": "south"}).status_code == 201
        _problem(a.post("/v1/sites", json={"name": "north"}), 409, "site-exists")
        _problem(a.post("/v1/sites", json={"name": "Bad Name!"}), 422, "validation-error")
        _problem(a.get("/v1/sites/nowhere"), 404, "site-not-found")
        names = {s["name"] for s in a.get("/v1/sites").json()}
        assert {"north", "south"} <= names
        keys = a.get("/v1/keys").json()
    assert all("key" not in k and "hash" not in k for k in keys)

    _problem(httpx.get(f"{server.url}/v1/sites"), 401, "unauthorized")
    bad = httpx.get(f"{server.url}/v1/sites", headers={"Authorization": "Bearer s3d_000000000000_nope"})
    _problem(bad, 401, "unauthorized")
    north = _key(server, "north", "read")
    assert [s["name"] for s in north.get("/v1/sites").json()] == ["north"]
    assert north.get("/v1/sites/north").json()["latest_version"] is None
    other = _problem(north.get("/v1/sites/south"), 403, "forbidden")
    missing = _problem(north.get("/v1/sites/no-such-site"), 403, "forbidden")
    assert other["detail"] == missing["detail"]  # a site key learns nothing about sites it may not see
    for path in ("/versions", "/versions/latest", "/versions/1/scene.ply", "/jobs"):
        _problem(north.get(f"/v1/sites/south{path}"), 403, "forbidden")
    _problem(north.post("/v1/sites", json={"name": "mine"}), 403, "forbidden")
    _problem(north.post("/v1/keys", json={"site": "north", "scope": "write"}), 403, "forbidden")
    # A read key may not upload.
    png = io.BytesIO()
    Image.new("RGB", (32, 24)).save(png, format="PNG")
    _problem(
        north.post("/v1/sites/north/batches", files=[("images", ("a.png", png.getvalue(), "image/png"))]),
        403,
        "forbidden",
    )
    # Revoked keys stop working.
    with admin(server) as a:
        created = a.post("/v1/keys", json={"site": "north", "scope": "read"}).json()
        assert a.delete(f"/v1/keys/{created['id']}").status_code == 204
        _problem(a.delete("/v1/keys/999999"), 404, "key-not-found")
    gone = httpx.get(f"{server.url}/v1/sites/north", headers={"Authorization": f"Bearer {created['key']}"})
    _problem(gone, 401, "unauthorized")


def test_bad_uploads_are_refused_and_nothing_is_stored(server: Server, imported: dict[str, object],
                                                       synthetic_site: SyntheticSite) -> None:  # fmt: skip
    writer: httpx.Client = imported["writer"]  # type: ignore[assignment]
    jobs_before = len(writer.get("/v1/sites/lab/jobs").json())
    artifacts = server.root / "data" / "artifacts"
    stored_before = sorted(p.relative_to(artifacts) for p in artifacts.rglob("*"))
    good = _files(synthetic_site.post_images[:2])
    corrupt = ("images", ("broken.png", b"\x89PNG\r\n\x1a\n" + b"\x00" * 64, "image/png"))
    body = _problem(writer.post("/v1/sites/lab/batches", files=[*good, corrupt]), 422, "invalid-image")
    assert "broken.png" in str(body["detail"]) and body["file"] == "broken.png"
    gif = io.BytesIO()
    Image.new("RGB", (8, 8)).save(gif, format="GIF")
    _problem(writer.post("/v1/sites/lab/batches", files=[("images", ("x.png", gif.getvalue(), "image/png"))]),
             415, "unsupported-media-type")  # fmt: skip
    huge = io.BytesIO()
    Image.new("1", (12000, 12000)).save(huge, format="PNG")  # 144 Mpx in a few kB: refused before decoding
    _problem(
        writer.post("/v1/sites/lab/batches", files=[("images", ("bomb.png", huge.getvalue(), "image/png"))]),
        413,
        "image-too-large",
    )
    _problem(
        writer.post("/v1/sites/lab/batches", files=[("intrinsics", ("c.json", b"{}", "application/json"))]),
        422,
        "validation-error",
    )
    bad_json = ("intrinsics", ("cams.json", b"{not json", "application/json"))
    _problem(writer.post("/v1/sites/lab/batches", files=[*good, bad_json]), 422, "invalid-json")
    unknown = ("priors", ("cams.json", json.dumps({"other.png": {"width": 1}}).encode(), "application/json"))
    _problem(writer.post("/v1/sites/lab/batches", files=[*good, unknown]), 422, "invalid-cameras")
    camera = {"width": 320, "height": 240, "fx": 200.0, "fy": 200.0, "cx": 160.0, "cy": 120.0}
    for bad_targets in ({"../x": camera}, [camera, camera], {"a": {"width": 320}}):
        field = ("targets", ("t.json", json.dumps(bad_targets).encode(), "application/json"))
        _problem(writer.post("/v1/sites/lab/batches", files=[*good, field]), 422, "invalid-cameras")

    def stream():  # type: ignore[no-untyped-def]  # a well-formed multipart body, streamed without a length
        yield b'--x\r\nContent-Disposition: form-data; name="images"; filename="big.png"\r\n'
        yield b"Content-Type: image/png\r\n\r\n"
        for _ in range(60):
            yield b"\0" * (1024 * 1024)
        yield b"\r\n--x--\r\n"

    too_big = writer.post("/v1/sites/lab/batches", content=stream(),
                          headers={"Content-Type": "multipart/form-data; boundary=x"})  # fmt: skip
    _problem(too_big, 413, "payload-too-large")
    _problem(writer.post("/v1/sites/lab/baseline", files=good), 409, "baseline-exists")
    _problem(writer.post("/v1/sites/lab/batches", files=good, headers={"Idempotency-Key": "has space"}),
             422, "invalid-idempotency-key")  # fmt: skip
    assert len(writer.get("/v1/sites/lab/jobs").json()) == jobs_before
    assert sorted(p.relative_to(artifacts) for p in artifacts.rglob("*")) == stored_before  # nothing stored
    with admin(server) as a:
        a.post("/v1/sites", json={"name": "empty"})
        _problem(a.post("/v1/sites/empty/batches", files=good), 409, "no-baseline")
        bad_ply = [*good, ("ply", ("scene.ply", b"ply\nformat nonsense\n", "application/octet-stream"))]
        bad_ply.append(("colmap", ("cameras.bin", b"\0", "application/octet-stream")))
        _problem(a.post("/v1/sites/empty/baseline", files=bad_ply), 422, "invalid-ply")
        _problem(a.get("/v1/sites/empty/versions/latest"), 404, "no-version")
        assert a.get("/v1/sites/empty/jobs").json() == []


def test_versions_etags_downloads_and_renders(
    imported: dict[str, object], synthetic_site: SyntheticSite
) -> None:
    writer: httpx.Client = imported["writer"]  # type: ignore[assignment]
    versions = writer.get("/v1/sites/lab/versions").json()
    assert [v["number"] for v in versions] == [1] and versions[0]["parent"] is None
    latest = writer.get("/v1/sites/lab/versions/latest")
    assert latest.headers["ETag"] == '"1"' and latest.json()["number"] == 1
    assert latest.json()["gaussians"] == len(synthetic_site.bundle.model)  # type: ignore[attr-defined]
    same = writer.get("/v1/sites/lab/versions/latest", headers={"If-None-Match": '"1"'})
    assert same.status_code == 304 and same.content == b""
    assert writer.get("/v1/sites/lab/versions/1", headers={"If-None-Match": '"7"'}).status_code == 200
    _problem(writer.get("/v1/sites/lab/versions/9"), 404, "version-not-found")
    _problem(writer.get("/v1/sites/lab/versions/one"), 422, "validation-error")

    from scar3d_core.scene.ply import read_ply

    ply = writer.get("/v1/sites/lab/versions/1/scene.ply")
    assert ply.status_code == 200
    tmp = Path(synthetic_site.bundle.root).parent / "downloaded.ply"  # type: ignore[attr-defined]
    tmp.write_bytes(ply.content)
    assert len(read_ply(tmp)) == len(synthetic_site.bundle.model)  # type: ignore[attr-defined]
    cameras = writer.get("/v1/sites/lab/versions/latest/cameras.json").json()
    names = [c["name"] for c in cameras] if isinstance(cameras, list) else list(cameras)
    assert len(names) == 30
    archive = zipfile.ZipFile(io.BytesIO(writer.get("/v1/sites/lab/versions/1/bundle.zip").content))
    members = set(archive.namelist())
    assert {
        "lab-v1/manifest.json",
        "lab-v1/scene.ply",
        "lab-v1/cameras.json",
        "lab-v1/sfm/points3D.bin",
    } <= members
    assert sum(m.startswith("lab-v1/images/") for m in members) == 30
    # A COLMAP-file import brings no feature index; the bundle.zip carries its own.
    assert ("lab-v1/sfm/features.npz" in members) == (imported["files"] == "bundle.zip")
    render = writer.get("/v1/sites/lab/versions/1/render", params={"camera": names[0], "width": 160})
    assert render.status_code == 200 and render.headers["content-type"] == "image/png"
    image = np.array(Image.open(io.BytesIO(render.content)))
    assert image.shape == (120, 160, 3) and image.std() > 5  # a picture of the room, not a blank
    _problem(
        writer.get("/v1/sites/lab/versions/1/render", params={"camera": "nope"}), 404, "camera-not-found"
    )


class _Hook(BaseHTTPRequestHandler):
    calls: list[dict[str, object]] = []

    def do_POST(self) -> None:  # noqa: N802 - the http.server API
        length = int(self.headers.get("Content-Length", 0))
        _Hook.calls.append(json.loads(self.rfile.read(length)))
        self.send_response(204)
        self.end_headers()

    def log_message(self, *args: object) -> None:
        pass


def test_a_batch_job_end_to_end(server: Server, imported: dict[str, object], synthetic_site: SyntheticSite,
                                tmp_path: Path) -> None:  # fmt: skip
    writer: httpx.Client = imported["writer"]  # type: ignore[assignment]
    hook = HTTPServer(("127.0.0.1", 0), _Hook)
    threading.Thread(target=hook.serve_forever, daemon=True).start()
    _Hook.calls = []
    # Two extra target cameras: baseline photos' cameras, in the site's frame (the imported bundle's).
    bundle_cams = json.loads((synthetic_site.bundle.root / "cameras.json").read_text())  # type: ignore[attr-defined]
    entries = bundle_cams if isinstance(bundle_cams, list) else list(bundle_cams.values())
    targets = {"dash-a": entries[0], "dash-b": entries[5]}
    files = [*_files(synthetic_site.post_images),
             ("targets", ("t.json", json.dumps(targets).encode(), "application/json"))]  # fmt: skip
    webhook = {"webhook_url": f"http://127.0.0.1:{hook.server_port}/done"}
    first = writer.post(
        "/v1/sites/lab/batches", files=files, data=webhook, headers={"Idempotency-Key": "walk-1"}
    )
    assert first.status_code == 202, first.text
    job_id = first.json()["id"]
    assert first.headers["Location"] == f"/v1/jobs/{job_id}"
    again = writer.post(
        "/v1/sites/lab/batches", files=files, data=webhook, headers={"Idempotency-Key": "walk-1"}
    )
    assert again.status_code == 202 and again.json()["id"] == job_id  # a retry is the same job
    assert again.headers["Idempotent-Replayed"] == "true"
    changed = writer.post("/v1/sites/lab/batches", files=files[:2], headers={"Idempotency-Key": "walk-1"})
    _problem(changed, 422, "idempotency-key-reused")
    polled = writer.get(f"/v1/jobs/{job_id}")
    if polled.json()["state"] in ("queued", "running"):
        assert int(polled.headers["Retry-After"]) >= 1
        _problem(writer.get(f"/v1/jobs/{job_id}/result"), 409, "job-not-finished")

    with Client(server.url, writer.headers["Authorization"].split()[1]) as client:
        seen: list[float] = []
        job = client.wait(job_id, on_progress=lambda j: seen.append(j["progress"]))
        assert job["state"] == "succeeded" and job["progress"] == 1.0, job
        assert seen == sorted(seen) and job["base_version"] == 1 and job["result_version"] == 2
        assert {"register", "detect", "update", "commit"} <= set(job["stage_seconds"]), job["stage_seconds"]
        result = client.result(job_id)
        assert result["base_version"] == 1 and result["new_version"] == 2
        assert len(result["views"]) == 4
        for view in result["views"]:
            assert view["status"] == "registered" and len(view["camera"]["cam_from_world"]) == 4
            assert set(view["masks"]) == {"change", "addition", "removal", "photo", "render"}
        assert result["objects"], "the removed object was not found"
        for obj in result["objects"]:
            assert obj["label"] in ("addition", "removal") and len(obj["box_min"]) == 3
        assert [t["name"] for t in result["targets"]] == ["dash-a", "dash-b"]
        for target in result["targets"]:
            assert set(target["masks"]) == {"change", "addition", "removal", "render"}
            assert target["camera"]["width"] == 320 and 0.0 <= target["changed_fraction"] < 1.0
        written = client.download_masks(job_id, tmp_path / "masks")
        assert len(written) == 20 + 8  # 4 views x (3 masks, photo, baseline render); 2 targets x 4
        assert (tmp_path / "masks" / "targets" / "dash-b" / "removal.png").is_file()
        _problem(writer.get(f"/v1/jobs/{job_id}/targets/dash-c/change.png"), 404, "target-not-found")
        _problem(writer.get(f"/v1/jobs/{job_id}/targets/dash-a/photo.png"), 422, "validation-error")
        for path in written:
            if path.stem not in ("photo", "render"):
                mask = np.array(Image.open(path))
                assert mask.shape == (240, 320) and set(np.unique(mask)) <= {0, 255}
        name = result["views"][0]["masks"]["change"].split("/")[-2]
        _problem(writer.get(f"/v1/jobs/{job_id}/views/{name}/other.png"), 422, "validation-error")
        _problem(writer.get(f"/v1/jobs/{job_id}/views/..%2F..%2Fetc/change.png"), 404, "not-found")
        _problem(writer.get(f"/v1/jobs/{job_id}/views/nothere/change.png"), 404, "view-not-found")

        # The rerun recording: a signed link the web viewer opens without a key (CORS), or the key.
        links = writer.get(f"/v1/jobs/{job_id}").json()["links"]
        assert "app.rerun.io" in links["viewer"] and "recording.rrd" in links["viewer"]
        rrd = httpx.get(server.url + links["recording"])
        assert rrd.status_code == 200 and rrd.headers["access-control-allow-origin"] == "*"
        (tmp_path / "recording.rrd").write_bytes(rrd.content)
        from tests.viz.test_recording import _entities

        entities, _ = _entities(tmp_path / "recording.rrd")
        assert {
            "/world/gaussians",
            "/world/post/post_0000/changes",
            "/world/post/post_0000/photo",
        } <= entities
        forged = links["recording"].rsplit(".", 1)[0] + "." + "0" * 32
        _problem(httpx.get(server.url + forged), 403, "forbidden")
        _problem(httpx.get(f"{server.url}/v1/jobs/{job_id}/recording.rrd"), 401, "unauthorized")
        assert writer.get(f"/v1/jobs/{job_id}/recording.rrd").content == rrd.content
        latest = client.version("lab")
        assert (
            latest is not None and latest["number"] == 2 and latest["parent"] == 1 and latest["job"] == job_id
        )
        assert client.version("lab", etag=latest["etag"]) is None
        client.download("lab", "latest", "bundle.zip", tmp_path / "v2.zip")
        names = zipfile.ZipFile(tmp_path / "v2.zip").namelist()
        assert "lab-v2/manifest.json" in names and "lab-v2/files.json" not in names
        # The imported baseline had no feature index; the job built it once and version 2 keeps it,
        # beside the batch's fold.
        assert {"lab-v2/sfm/features.npz", "lab-v2/sfm/folds/00000002.npz"} <= set(names), names
        # Content-addressed storage: version 2 stored only what changed. Its files that are byte-equal
        # to version 1's (the baseline photos, the SfM model) cost nothing; it downloads whole.
        client.download("lab", 1, "bundle.zip", tmp_path / "v1.zip")
        v1_files = {
            (i.filename.split("/", 1)[1], i.CRC) for i in zipfile.ZipFile(tmp_path / "v1.zip").infolist()
        }
        v2_files = {
            (i.filename.split("/", 1)[1], i.CRC): i.file_size
            for i in zipfile.ZipFile(tmp_path / "v2.zip").infolist()
        }
        shared = {name for name, _ in v1_files & set(v2_files)}
        assert {n for n, _ in v1_files if n.startswith("images/") or n.endswith(".bin")} <= shared, shared
        changed = sum(size for key, size in v2_files.items() if key not in v1_files)
        stored = writer.get("/v1/sites/lab/versions/2").json()["stored_bytes"]
        assert 0 < stored <= changed < sum(v2_files.values()), (stored, changed)
    # The change history, pins and the site's retention policy.
    changes = writer.get("/v1/sites/lab/changes").json()
    assert [(c["version"], c["job"]) for c in changes] == [(2, job_id)] * len(result["objects"])
    assert {c["label"] for c in changes} == {o["label"] for o in result["objects"]}
    assert writer.get("/v1/sites/lab/changes", params={"since": 2}).json() == []
    huge = {"since": 2**70}  # past the integer column: was a 500 (schemathesis)
    _problem(writer.get("/v1/sites/lab/changes", params=huge), 422, "validation-error")
    assert writer.put("/v1/sites/lab/versions/1/pin").json()["pinned"] is True
    assert writer.get("/v1/sites/lab/versions/1").json()["pinned"] is True
    assert writer.delete("/v1/sites/lab/versions/1/pin").json()["pinned"] is False
    _problem(writer.put("/v1/sites/lab/retention", json={"keep_last": 3}), 403, "forbidden")  # admin only
    with admin(server) as a:
        assert a.put("/v1/sites/lab/retention", json={"keep_last": 3}).json()["retention"] == {"keep_last": 3}
        _problem(a.put("/v1/sites/lab/retention", json={"keep_last": -1}), 422, "validation-error")
        assert a.delete("/v1/sites/lab/retention").json()["retention"] is None
    # The executor records a job's stage times when it reaps the job's process, which may be a
    # poll interval after the job's row says succeeded: wait for it.
    line = 'scar3d_job_stage_seconds_count{kind="batch",stage="register"} 1.0'
    deadline = time.monotonic() + 60
    metrics = writer.get("/v1/metrics").text
    while line not in metrics and time.monotonic() < deadline:
        time.sleep(0.5)
        metrics = writer.get("/v1/metrics").text
    assert line in metrics, [m for m in metrics.splitlines() if "stage_seconds_count" in m]
    jobs = writer.get("/v1/sites/lab/jobs", params={"state": "succeeded"}).json()
    assert job_id in [j["id"] for j in jobs]
    deadline = time.monotonic() + 30
    while not _Hook.calls and time.monotonic() < deadline:
        time.sleep(0.2)
    hook.shutdown()
    assert [c["id"] for c in _Hook.calls] == [job_id] and _Hook.calls[0]["state"] == "succeeded"
    assert writer.get(f"/v1/jobs/{job_id}").json()["webhook"] == "delivered"
    _problem(writer.post(f"/v1/jobs/{job_id}/cancel"), 409, "job-finished")

    # Version 2 holds the batch's photos and its fold of the registration model; a re-fit from all
    # the site's photos commits version 3.
    v2 = writer.get("/v1/sites/lab/versions/2").json()
    assert v2["cameras"] == writer.get("/v1/sites/lab/versions/1").json()["cameras"] + 4
    _problem(writer.post("/v1/sites/lab/refit", json={"iterations": 0}), 422, "validation-error")
    _problem(_key(server, "lab", "read").post("/v1/sites/lab/refit"), 403, "forbidden")
    with Client(server.url, writer.headers["Authorization"].split()[1]) as client:
        done = client.wait(client.refit("lab", iterations=20)["id"])
    assert done["state"] == "succeeded" and done["kind"] == "refit", done
    assert (done["base_version"], done["result_version"]) == (2, 3), done
    rep = done["summary"]["refit"]
    assert rep["photos"] + rep["photos_left_out"] == v2["cameras"] and rep["folded_photos"] == 4, rep
    assert rep["iterations"] == 20 and done["summary"]["options"] == {"iterations": 20}
    v3 = writer.get("/v1/sites/lab/versions/latest").json()
    assert (v3["number"], v3["parent"], v3["cameras"]) == (3, 2, v2["cameras"])


def test_cancel_a_job_and_other_sites_cannot_see_it(server: Server, imported: dict[str, object],
                                                    synthetic_site: SyntheticSite) -> None:  # fmt: skip
    writer: httpx.Client = imported["writer"]  # type: ignore[assignment]
    before = [v["number"] for v in writer.get("/v1/sites/lab/versions").json()]
    job_id = writer.post("/v1/sites/lab/batches", files=_files(synthetic_site.post_images[:2])).json()["id"]
    stranger = _key(server, "south", "write")
    _problem(stranger.get(f"/v1/jobs/{job_id}"), 403, "forbidden")
    _problem(stranger.post(f"/v1/jobs/{job_id}/cancel"), 403, "forbidden")
    _problem(stranger.get("/v1/jobs/000000000000000000000000"), 404, "job-not-found")
    reader = _key(server, "lab", "read")
    _problem(reader.post(f"/v1/jobs/{job_id}/cancel"), 403, "forbidden")
    answer = writer.post(f"/v1/jobs/{job_id}/cancel")
    assert answer.status_code == 202 and answer.json()["cancel_requested"]
    job = wait_job(writer, job_id)
    assert job["state"] == "cancelled", job
    _problem(writer.get(f"/v1/jobs/{job_id}/result"), 409, "job-has-no-result")
    assert [v["number"] for v in writer.get("/v1/sites/lab/versions").json()] == before


def test_a_crashed_server_finishes_the_job_with_exactly_one_new_version(
    server: Server, imported: dict[str, object], synthetic_site: SyntheticSite
) -> None:
    writer: httpx.Client = imported["writer"]  # type: ignore[assignment]
    before = [v["number"] for v in writer.get("/v1/sites/lab/versions").json()]
    # This batch also carries the photos' intrinsics (a cameras.json keyed by file name).
    cameras = json.loads((synthetic_site.scene.root / "cameras.json").read_text())  # type: ignore[attr-defined]
    intrinsics = {f"{p.stem}.png": cameras[p.stem] for p in synthetic_site.post_images}
    files = [
        *_files(synthetic_site.post_images),
        ("intrinsics", ("i.json", json.dumps(intrinsics).encode(), "application/json")),
    ]
    job_id = writer.post("/v1/sites/lab/batches", files=files).json()["id"]
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        job = writer.get(f"/v1/jobs/{job_id}").json()
        if job["state"] == "running" and str(job["stage"]).startswith(("register", "detect")):
            break
        assert job["state"] in ("queued", "running"), job
        time.sleep(0.2)
    server.kill()  # the API and its worker process die mid-job
    server.start()
    job = wait_job(writer, job_id)
    assert job["state"] == "succeeded" and job["attempts"] == 2, job
    versions = writer.get("/v1/sites/lab/versions").json()
    assert [v["number"] for v in versions] == [*before, before[-1] + 1]
    assert sum(v["job"] == job_id for v in versions) == 1
    assert "event=job_requeued" in server.log


# The build job's SfM and training do not touch the database; its commit is the import's, tested on both.
@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)
def test_a_baseline_built_from_dense_photos(server: Server, synthetic_site: SyntheticSite) -> None:
    with admin(server) as a:
        assert a.post("/v1/sites", json={"name": "built"}).status_code == 201
        answer = a.post("/v1/sites/built/baseline", files=_files(synthetic_site.pre_images))
        assert answer.status_code == 202, answer.text
        job = wait_job(a, answer.json()["id"])
        assert job["state"] == "succeeded", job
        assert job["kind"] == "build" and job["summary"]["registered"] >= 25, job["summary"]
        version = a.get("/v1/sites/built/versions/latest").json()
        assert version["number"] == 1 and version["gaussians"] > 1000 and version["cameras"] >= 25


def test_the_client_retries_an_upload_under_one_idempotency_key(
    server: Server, imported: dict[str, object]
) -> None:
    """A proxy that fails the first try: the retry carries the same key and gets one job."""
    writer: httpx.Client = imported["writer"]  # type: ignore[assignment]
    seen: list[str] = []
    real = httpx.HTTPTransport()

    def flaky(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("Idempotency-Key", ""))
        if len(seen) == 1:
            real.handle_request(request).read()  # the server got it, the answer was lost
            return httpx.Response(503)
        return real.handle_request(request)

    png = io.BytesIO()
    Image.new("RGB", (64, 48), (200, 10, 10)).save(png, format="PNG")
    path = Path(server.root) / "red.png"
    path.write_bytes(png.getvalue())
    key = writer.headers["Authorization"].split()[1]
    with Client(server.url, key, transport=httpx.MockTransport(flaky)) as client:
        job = client.upload_batch("lab", [path])
    assert len(seen) == 2 and seen[0] == seen[1] != ""
    jobs = [j for j in writer.get("/v1/sites/lab/jobs").json() if j["id"] == job["id"]]
    assert len(jobs) == 1
    with Client(server.url, key) as client:
        with pytest.raises(ApiProblem) as failed:
            client.upload_batch("lab", [path], idempotency_key=seen[0], intrinsics={"red.png": {"width": 2}})
        assert failed.value.status == 422
        writer.post(f"/v1/jobs/{job['id']}/cancel")
