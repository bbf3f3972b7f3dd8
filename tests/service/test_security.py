"""Security checks against one real `scar3d serve` on SQLite (issue 10): path traversal in every
file name, form field and path parameter; oversized and decompression-bomb images; zip slip and
zip bombs in bundle imports; the keys of one site against every route of another (taken from the
live OpenAPI document, so a new route without an access check fails here); timing-safe key
comparison and hashed keys; no secrets in the logs."""

from __future__ import annotations

import hashlib
import hmac
import io
import json
import os
import re
import secrets
import socket
import stat
import struct
import time
import warnings
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from PIL import Image

from service.client import Client
from service.security import sign
from tests.conftest import SyntheticSite
from tests.service.conftest import ADMIN_KEY, Server, admin, wait_job
from tests.service.test_http import _import_files, _problem

pytestmark = pytest.mark.slow

MARK = f"scar3dsec{secrets.token_hex(4)}"
"""In every hostile file name: a file named with it outside the data dir is an escape."""
SITE_A, SITE_B, SITE_C, SITE_EMPTY = "sec-a", "sec-b", "sec-c", "sec-empty"
BOUNDARY = "scar3dsecboundary"
MAX_RSS_GROWTH_KB = 300 * 1024
"""The API process's peak memory may grow this much over the bomb uploads (decoding a 40000 x 40000
image would take 4.8 GB)."""
BOMB_SIDE = 40_000
BOMB_DATA_BYTES = 4096
"""Pixel data actually in a bomb PNG (it declares far more)."""
HASH_NAME = re.compile(r"^[0-9a-f]{24}\.(png|jpg|webp)$")
"""Stored upload images are named by their content hash, never by the client."""
PUBLIC = {("get", "/v1/healthz"), ("get", "/v1/readyz"), ("get", "/v1/metrics")}
"""Routes that need no key."""
ADMIN_ONLY = {("get", "/v1/keys"), ("post", "/v1/keys"), ("delete", "/v1/keys/{key_id}"),
              ("post", "/v1/sites")}  # fmt: skip
"""Routes only the admin key may use."""
OWN_SITE_LISTS = {("get", "/v1/sites")}
"""Routes that answer a site key with its own site only."""
HOSTILE_SITE_NAMES = ["..", ".", "a/b", "%2e%2e", "../x", "a\\b", "", "a" * 300, "a\x00b", "A", "-x",
                      f"{MARK}/.."]  # fmt: skip
"""Refused by POST /v1/sites (the pattern: lower-case letters, digits, '-', '_')."""


@dataclass
class Env:
    server: Server
    db_path: Path
    keys: dict[str, str]
    """Every site key made here, by name ('a-write', ...)."""
    job_a: str
    job_b: str
    clients: list[httpx.Client]

    def client(self, name: str) -> httpx.Client:
        http = httpx.Client(base_url=self.server.url, timeout=60,
                            headers={"Authorization": f"Bearer {self.keys[name]}"})  # fmt: skip
        self.clients.append(http)
        return http


def _png(color: tuple[int, int, int] = (10, 200, 30), size: tuple[int, int] = (32, 24)) -> bytes:
    buffer = io.BytesIO()
    Image.new("RGB", size, color).save(buffer, format="PNG")
    return buffer.getvalue()


def _multipart(parts: list[tuple[str, bytes, bytes]]) -> tuple[bytes, dict[str, str]]:
    """A multipart body written by hand: (field, raw file name bytes, content); httpx would escape
    the names' NULs, quotes and backslashes."""
    body = b""
    for field, filename, content in parts:
        disposition = f'Content-Disposition: form-data; name="{field}"; filename="'.encode() + filename
        body += f"--{BOUNDARY}\r\n".encode() + disposition + b'"\r\n\r\n' + content + b"\r\n"
    return body + f"--{BOUNDARY}--\r\n".encode(), {
        "Content-Type": f"multipart/form-data; boundary={BOUNDARY}"
    }


def _secret_of(key: str) -> str:
    return key.split("_", 2)[2]


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory, synthetic_site: SyntheticSite) -> Iterator[Env]:
    """The server; site A imported plainly, site B imported with hostile file names; their keys."""
    db_path = tmp_path_factory.mktemp("secdb") / "scar3d.db"
    server = Server(tmp_path_factory.mktemp("sec"), f"sqlite:///{db_path}")
    server.start()
    keys: dict[str, str] = {}
    with admin(server) as a:
        for name in (SITE_A, SITE_B, SITE_C, SITE_EMPTY):
            assert a.post("/v1/sites", json={"name": name}).status_code == 201
        for site, short in ((SITE_A, "a"), (SITE_B, "b")):
            for scope in ("write", "read"):
                made = a.post("/v1/keys", json={"site": site, "scope": scope, "name": f"{short}-{scope}"})
                assert made.status_code == 201, made.text
                keys[f"{short}-{scope}"] = made.json()["key"]
        job_a = a.post(f"/v1/sites/{SITE_A}/baseline", files=_import_files(synthetic_site)).json()["id"]
        job_b = a.post(f"/v1/sites/{SITE_B}/baseline", files=_hostile_import(synthetic_site))
        assert job_b.status_code == 202, job_b.text
        for job_id in (job_a, job_b.json()["id"]):
            job = wait_job(a, job_id)
            assert job["state"] == "succeeded", job
    found = Env(server, db_path, keys, job_a, job_b.json()["id"], [])
    yield found
    for http in found.clients:
        http.close()
    server.stop()


def _hostile_import(site: SyntheticSite) -> list[tuple[str, tuple[str, bytes, str]]]:
    """The synthetic bundle's import files, every name a path that tries to leave the folder."""
    prefixes = ["../../", "..\\..\\", "/etc/", "a/../../", "C:\\Windows\\"]
    files = []
    for index, (field, (name, data, media)) in enumerate(_import_files(site)):
        prefix = prefixes[index % len(prefixes)]
        files.append((field, (f"{prefix}{MARK}.ply" if field == "ply" else prefix + name, data, media)))
    return files


def _escaped(server: Server) -> list[Path]:
    """Files or folders named with MARK outside the server's data dir: anywhere under /tmp (the
    tests' folders are there), or beside the server's working folder and its parents."""
    data = (server.root / "data").resolve()
    found = []
    for folder, dirs, files in os.walk("/tmp", onerror=lambda _: None):
        if Path(folder).resolve() == data:
            dirs.clear()
            continue
        found += [Path(folder) / n for n in [*dirs, *files] if MARK in n]
    for near in (Path.cwd(), *Path.cwd().parents, server.root, *server.root.parents):
        if near.resolve() != data:
            found += [p for p in near.iterdir() if MARK in p.name]
    return found


def _stored_images(server: Server) -> list[Path]:
    return list((server.root / "data" / "artifacts").glob("sites/*/batches/*/images/*"))


def _cancel_all(http: httpx.Client, site: str) -> None:
    for job in http.get(f"/v1/sites/{site}/jobs").json():
        if job["state"] in ("queued", "running"):
            http.post(f"/v1/jobs/{job['id']}/cancel")


def _is_problem_or_success(answer: httpx.Response) -> None:
    assert answer.status_code < 500, (answer.status_code, answer.text)
    if answer.status_code >= 400:
        assert answer.headers["content-type"].startswith("application/problem+json"), answer.text


def test_path_traversal_in_file_names_form_fields_and_path_parameters(env: Env) -> None:
    writer = env.client("a-write")
    names = [f"../../{MARK}.png", f"..\\..\\{MARK}.png", f"/etc/{MARK}.png", f"a/../../{MARK}.png",
             f"C:\\{MARK}.png", f"%2e%2e%2f{MARK}.png", f"{MARK}" + "x" * 900 + ".png", f"....//{MARK}.png",
             f"\u202e{MARK}gnp.exe", f"{MARK}.png/."]  # fmt: skip
    files = [("images", (n, _png((i * 20, 0, 0)), "image/png")) for i, n in enumerate(names)]
    eye = [[float(i == j) for j in range(4)] for i in range(4)]
    cameras = {f"../../../{MARK}.png": {"width": 32, "height": 24, "fx": 30, "fy": 30, "cx": 16, "cy": 12,
                                        "cam_from_world": eye}}  # fmt: skip
    files.append(("intrinsics", (f"../../{MARK}.json", json.dumps(cameras).encode(), "application/json")))
    answer = writer.post(f"/v1/sites/{SITE_A}/batches", files=files,
                         headers={"Idempotency-Key": f"../../../{MARK}"})  # fmt: skip
    _cancel_all(writer, SITE_A)
    assert answer.status_code == 202, answer.text  # accepted: the names are only labels
    assert answer.headers["Location"] == f"/v1/jobs/{answer.json()['id']}"

    # Names the multipart parser sees raw: NUL, newline, control characters: refused by name.
    for raw in (f"{MARK}\x00.png".encode(), f"{MARK}\x1b[2J.png".encode(), f"{MARK}\t.png".encode()):
        body, headers = _multipart([("images", raw, _png())])
        _problem(writer.post(f"/v1/sites/{SITE_A}/batches", content=body, headers=headers),
                 422, "invalid-file-name")  # fmt: skip
    odd = [f"..\\..\\{MARK}.png", f'{MARK}".png', f"{MARK}\r\n\r\n.png", MARK + "y" * 20_000 + ".png"]
    for raw in (n.encode() for n in odd):
        body, headers = _multipart([("images", raw, _png((1, 2, 3)))])
        _is_problem_or_success(writer.post(f"/v1/sites/{SITE_A}/batches", content=body, headers=headers))
    _cancel_all(writer, SITE_A)

    # An import's files: COLMAP files must carry COLMAP's names (only the base name is kept), image
    # names must be plain and distinct base names; the PLY's name is never used.
    with admin(env.server) as a:
        bad_colmap = [("images", ("a.png", _png(), "image/png")),
                      ("ply", (f"../../{MARK}.ply", b"ply\n", "application/octet-stream")),
                      ("colmap", (f"../../{MARK}.bin", b"\0", "application/octet-stream"))]  # fmt: skip
        _problem(a.post(f"/v1/sites/{SITE_EMPTY}/baseline", files=bad_colmap), 422, "invalid-colmap")
        bad_image = [("images", (f"../../{MARK} x.png", _png(), "image/png")), *bad_colmap[1:2],
                     ("colmap", ("../cameras.bin", b"\0", "application/octet-stream"))]  # fmt: skip
        _problem(a.post(f"/v1/sites/{SITE_EMPTY}/baseline", files=bad_image), 422, "invalid-file-name")
        twice = [("images", ("a/x.png", _png(), "image/png")),
                 ("images", ("b\\x.png", _png((9, 9, 9)), "image/png")), *bad_image[1:]]  # fmt: skip
        _problem(a.post(f"/v1/sites/{SITE_EMPTY}/baseline", files=twice), 422, "invalid-file-name")

        # Form fields with a NUL (PostgreSQL text cannot hold one: a 500 there before).
        hook = {"webhook_url": f"http://127.0.0.1/\x00../../{MARK}"}
        _problem(a.post(f"/v1/sites/{SITE_A}/batches", files=files[:1], data=hook), 422, "invalid-webhook")
        _problem(a.post("/v1/sites", json={"name": "nul", "description": "a\x00b"}), 422, "validation-error")
        key = {"site": "nul", "name": "a\x00b"}
        _problem(a.post("/v1/keys", json=key), 422, "validation-error")
        for name in HOSTILE_SITE_NAMES:
            _problem(a.post("/v1/sites", json={"name": name}), 422, "validation-error")
        # Path parameters.
        job = answer.json()["id"]
        versions, views = f"/v1/sites/{SITE_A}/versions", f"/v1/jobs/{env.job_a}/views"
        for path in (
            "/v1/jobs/..%2F..%2Fetc%2Fpasswd", "/v1/jobs/%2e%2e", f"/v1/jobs/{job}%2F..%2F..",
            f"{versions}/..%2F..%2F..%2Fetc/scene.ply", f"{versions}/%2e%2e/scene.ply",
            f"{versions}/1%2F..%2F..%2F2/cameras.json", "/v1/sites/%2e%2e/versions/1/bundle.zip",
            f"{versions}/1/render?camera=..%2F..%2Fetc%2Fpasswd", f"{versions}/-1/scene.ply",
            f"{versions}/1e3/scene.ply", f"{views}/..%2F..%2Fetc/change.png", f"{views}/%2e%2e/photo.png",
            f"/v1/jobs/{env.job_a}/recording.rrd?token=..%2F..", "/v1/keys/..%2F1", "/v1/keys/-1",
            f"/v1/sites/{SITE_A}%2F..%2F{SITE_B}",
        ):  # fmt: skip
            got = a.send(httpx.Request("GET", env.server.url + path, headers=a.headers))
            assert 400 <= got.status_code < 500, (path, got.status_code, got.text[:300])
            assert got.headers["content-type"].startswith("application/problem+json"), path
            assert b"root:" not in got.content
    assert _escaped(env.server) == []
    stored = _stored_images(env.server)
    assert stored and all(HASH_NAME.match(p.name) for p in stored), [p.name for p in stored]


def _png_declaring(width: int, height: int) -> bytes:
    """A valid-looking PNG of a few hundred bytes whose header declares width x height (1-bit grey)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0)
    rows = zlib.compress(b"\0" * BOMB_DATA_BYTES)  # the start of the first row: zeros
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", rows) + chunk(b"IEND", b"")


def _jpeg_declaring(width: int, height: int) -> bytes:
    buffer = io.BytesIO()
    Image.new("RGB", (16, 16)).save(buffer, format="JPEG")
    data = bytearray(buffer.getvalue())
    sof = data.find(b"\xff\xc0")
    struct.pack_into(">HH", data, sof + 5, height, width)
    return bytes(data)


def _webp_declaring(side: int) -> bytes:
    buffer = io.BytesIO()
    Image.new("RGB", (16, 16)).save(buffer, format="WEBP", lossless=False)
    data = bytearray(buffer.getvalue())
    start = data.find(b"\x9d\x01\x2a")  # the VP8 key frame's start code, then 14-bit sizes
    struct.pack_into("<HH", data, start + 3, side, side)
    return bytes(data)


def _memory_kb(server: Server, field: str) -> int:
    """VmRSS (now) or VmHWM (peak) of the API process."""
    assert server.process is not None
    status = Path(f"/proc/{server.process.pid}/status").read_text()
    return int(re.search(rf"{field}:\s+(\d+)", status).group(1))  # type: ignore[union-attr]


def _reset_peak(server: Server) -> None:
    """Make VmHWM the current RSS (Linux: `5` into clear_refs), so the peak measures what follows."""
    assert server.process is not None
    Path(f"/proc/{server.process.pid}/clear_refs").write_text("5")


def test_oversized_and_decompression_bomb_images_are_refused_without_decoding(env: Env) -> None:
    writer = env.client("a-write")
    _reset_peak(env.server)
    before = _memory_kb(env.server, "VmRSS")
    over = io.BytesIO()
    Image.new("1", (8000, 8000)).save(over, format="PNG")  # 64 Mpx, over max_image_pixels (50 M)
    bombs = {
        "bomb.png": _png_declaring(BOMB_SIDE, BOMB_SIDE),
        "wide.png": _png_declaring(2**31 - 1, 1),
        "bomb.jpg": _jpeg_declaring(65_000, 65_000),
        "bomb.webp": _webp_declaring(16_383),
        "over.png": over.getvalue(),
    }
    assert len(bombs["bomb.png"]) < 1000
    with admin(env.server) as a:
        for name, data in bombs.items():
            for path in (f"/v1/sites/{SITE_A}/batches", f"/v1/sites/{SITE_EMPTY}/baseline"):
                answer = a.post(path, files=[("images", (name, data, "application/octet-stream"))])
                body = _problem(answer, 413, "image-too-large")
                assert name in str(body["detail"]) and body["file"] == name
    grown = _memory_kb(env.server, "VmHWM") - before
    assert grown < MAX_RSS_GROWTH_KB, f"the API's peak memory grew {grown} kB over the bomb uploads"
    assert writer.get(f"/v1/sites/{SITE_EMPTY}/jobs").status_code == 403

    # Over max_upload_bytes (48 MiB here): 413 from the declared length, before the body is read.
    head = (f"POST /v1/sites/{SITE_A}/batches HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            f"Authorization: Bearer {env.keys['a-write']}\r\nContent-Length: {49 * 1024 * 1024}\r\n"
            f"Content-Type: multipart/form-data; boundary={BOUNDARY}\r\n\r\n")  # fmt: skip
    with socket.create_connection(("127.0.0.1", env.server.port), timeout=30) as sock:
        sock.sendall(head.encode() + b"--" + BOUNDARY.encode())
        reply = b""
        while b"\r\n\r\n" not in reply and (chunk := sock.recv(65536)):
            reply += chunk
    assert reply.startswith(b"HTTP/1.1 413"), reply[:200]
    assert b"application/problem+json" in reply
    assert writer.get("/v1/healthz").status_code == 200


def _with_entries(data: bytes, entries: list[tuple[str, int, bytes]]) -> bytes:
    """A downloaded bundle.zip with extra entries (name, unix mode, content) appended."""
    buffer = io.BytesIO(data)
    with zipfile.ZipFile(buffer, "a") as archive, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a duplicate name is one of the cases
        for name, mode, content in entries:
            info = zipfile.ZipInfo(name)
            info.external_attr = mode << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, content)
    return buffer.getvalue()


def test_zip_slip_and_zip_bombs_in_bundle_imports_and_a_round_trip(env: Env, tmp_path: Path) -> None:
    reader = env.client("a-read")
    good = reader.get(f"/v1/sites/{SITE_A}/versions/1/bundle.zip")
    assert good.status_code == 200
    top = f"{SITE_A}-v1"
    hostile = {
        "slip": [(f"../../{MARK}.txt", 0o100644, b"x")],
        "slip inside": [(f"{top}/../../{MARK}.txt", 0o100644, b"x")],
        "absolute": [(f"/tmp/{MARK}.txt", 0o100644, b"x")],
        "backslash": [(f"..\\..\\{MARK}.txt", 0o100644, b"x")],
        "symlink": [(f"{top}/images/{MARK}", stat.S_IFLNK | 0o777, b"/etc/passwd")],
        "symlink dir": [(f"{top}/{MARK}", stat.S_IFLNK | 0o777, b"/tmp"),
                        (f"{top}/{MARK}/x.txt", 0o100644, b"x")],
        "duplicate": [(f"{top}/scene.ply", 0o100644, b"ply\n")],
        "bomb": [(f"{top}/{MARK}.bin", 0o100644, b"\0" * (10 * 1024 * 1024))],  # about 1000:1
    }  # fmt: skip
    with admin(env.server) as a:
        for what, entries in hostile.items():
            data = _with_entries(good.content, entries)
            answer = a.post(
                f"/v1/sites/{SITE_C}/baseline", files=[("bundle", ("b.zip", data, "application/zip"))]
            )
            body = _problem(answer, 422, "invalid-bundle")
            assert "bundle.zip" in str(body["detail"]), (what, body)
        for junk in (b"", b"not a zip", b"PK\x05\x06" + b"\0" * 18, good.content[: len(good.content) // 2]):
            answer = a.post(
                f"/v1/sites/{SITE_C}/baseline", files=[("bundle", ("b.zip", junk, "application/zip"))]
            )
            _problem(answer, 422, "invalid-bundle")
        both = [
            ("bundle", ("b.zip", good.content, "application/zip")),
            ("images", ("a.png", _png(), "image/png")),
        ]
        _problem(a.post(f"/v1/sites/{SITE_C}/baseline", files=both), 422, "conflicting-fields")
        _problem(
            a.post(f"/v1/sites/{SITE_C}/baseline", data={"webhook_url": "http://x.org/"}), 422, "no-images"
        )
        assert a.get(f"/v1/sites/{SITE_C}/jobs").json() == []  # nothing was accepted
    assert _escaped(env.server) == []

    # The way back: site A's bundle.zip imported as site C, the same scene.
    with Client(env.server.url, ADMIN_KEY) as client:
        path = client.download(SITE_A, 1, "bundle.zip", tmp_path / "a.zip")
        job = client.wait(client.import_bundle(SITE_C, path)["id"])
        assert job["kind"] == "import" and job["result_version"] == 1, job
        ply_a = client.http.get(f"/v1/sites/{SITE_A}/versions/1/scene.ply").content
        ply_c = client.http.get(f"/v1/sites/{SITE_C}/versions/1/scene.ply").content
        assert ply_c == ply_a and len(ply_a) > 1000
        client.download(SITE_C, 1, "bundle.zip", tmp_path / "c.zip")
        manifest = json.loads(zipfile.ZipFile(tmp_path / "c.zip").read(f"{SITE_C}-v1/manifest.json"))
        assert manifest["site"] == SITE_C and manifest["imported_from"]["version"] == 1
        c_version = client.version(SITE_C, 1)
        a_version = client.version(SITE_A, 1)
        assert c_version is not None and a_version is not None
        assert (c_version["gaussians"], c_version["cameras"]) == (
            a_version["gaussians"],
            a_version["cameras"],
        )
        again = [("bundle", ("c.zip", path.read_bytes()))]
        _problem(client.http.post(f"/v1/sites/{SITE_C}/baseline", files=again), 409, "baseline-exists")


def _fill(path: str, op: dict[str, Any], site: str, job: str) -> tuple[str, dict[str, str]]:
    values = {"site": site, "job_id": job, "ref": "1", "version": "1", "key_id": "1", "name": "pre_0000",
              "kind": "change", "file": "scene.ply"}  # fmt: skip
    for param in re.findall(r"{(\w+)}", path):
        assert param in values, f"{path}: no test value for path parameter {param!r}; add one"
        path = path.replace(f"{{{param}}}", values[param])
    query = {
        p["name"]: "pre_0000" for p in op.get("parameters", []) if p["in"] == "query" and p.get("required")
    }
    return path, query


def _call(
    http: httpx.Client, method: str, path: str, query: dict[str, str], op: dict[str, Any]
) -> httpx.Response:
    content = op.get("requestBody", {}).get("content", {})
    if "multipart/form-data" in content:
        return http.request(method, path, params=query, files=[("images", ("a.png", _png(), "image/png"))])
    if "application/json" in content:
        return http.request(
            method, path, params=query, json={"name": "zz-probe", "site": SITE_B, "scope": "write"}
        )
    return http.request(method, path, params=query)


def test_keys_of_one_site_against_every_route_of_another(env: Env) -> None:
    with admin(env.server) as a:
        spec = a.get("/openapi.json").json()
        b_jobs = len(a.get(f"/v1/sites/{SITE_B}/jobs").json())
        b_sites = len(a.get("/v1/sites").json())
    anonymous = httpx.Client(base_url=env.server.url, timeout=60)
    env.clients.append(anonymous)
    callers = {"a-write": env.client("a-write"), "a-read": env.client("a-read")}
    operations = [(m, p, op) for p, item in spec["paths"].items() for m, op in item.items()
                  if m in ("get", "post", "put", "patch", "delete")]  # fmt: skip
    assert len(operations) >= 20, len(operations)
    seen = []
    for method, template, op in operations:
        route = (method, template)
        scoped = "{site}" in template or "{job_id}" in template
        assert route in PUBLIC | ADMIN_ONLY | OWN_SITE_LISTS or scoped, (
            f"{method.upper()} {template} is not site-scoped and not listed as public, admin-only or "
            "own-site: add its access rule here (and an access check to the route)"
        )
        for who, http in callers.items():
            details = set()
            for site in (SITE_B, "no-such-site"):
                path, query = _fill(template, op, site, env.job_b)
                answer = _call(http, method, path, query, op)
                seen.append((who, method, path, answer.status_code))
                if route in PUBLIC:
                    assert answer.status_code == 200, (who, method, path, answer.text[:200])
                elif route in OWN_SITE_LISTS:
                    assert answer.status_code == 200 and SITE_B not in answer.text, (who, path, answer.text)
                else:
                    details.add(_problem(answer, 403, "forbidden")["detail"])
            assert len(details) <= 1, (who, template, details)  # B and no site alike: nothing learnt
        if route not in PUBLIC:
            path, query = _fill(template, op, SITE_B, env.job_b)
            _problem(_call(anonymous, method, path, query, op), 401, "unauthorized")
    # Controls: B's own key reads B, A's keys still work (DELETE /v1/keys/1 did nothing), B unchanged.
    assert env.client("b-read").get(f"/v1/jobs/{env.job_b}").status_code == 200
    assert env.client("b-read").get(f"/v1/sites/{SITE_B}/versions/1/cameras.json").status_code == 200
    assert callers["a-write"].get(f"/v1/sites/{SITE_A}").status_code == 200
    with admin(env.server) as a:
        assert len(a.get(f"/v1/sites/{SITE_B}/jobs").json()) == b_jobs  # nothing was posted to B
        assert len(a.get("/v1/sites").json()) == b_sites
    assert len(seen) >= 4 * 20


def test_key_checks_are_constant_time_and_keys_are_stored_as_hashes(
    env: Env, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from fastapi.testclient import TestClient

    from service.api.app import create_app
    from service.config import Settings
    from service.db.migrate import upgrade

    url = f"sqlite:///{tmp_path / 'keys.db'}"
    upgrade(url)
    app = create_app(Settings(data_dir=tmp_path, database_url=url, admin_key=ADMIN_KEY), run_jobs=False)  # type: ignore[arg-type]
    real = hmac.compare_digest
    calls: list[tuple[bytes, bytes]] = []

    def spy(a: Any, b: Any) -> bool:
        calls.append((a, b))
        return real(a, b)

    with TestClient(app) as http:
        admin_headers = {"Authorization": f"Bearer {ADMIN_KEY}"}
        assert http.post("/v1/sites", json={"name": "t"}, headers=admin_headers).status_code == 201
        key = http.post("/v1/keys", json={"site": "t", "scope": "read"}, headers=admin_headers).json()["key"]
        monkeypatch.setattr(hmac, "compare_digest", spy)  # service.security's and service.api.deps' hmac
        assert http.get("/v1/sites/t", headers={"Authorization": f"Bearer {key}"}).status_code == 200
        site_key_calls = len(calls)
        assert http.get("/v1/sites/t", headers=admin_headers).status_code == 200
        wrong = key[:-4] + "AAAA"
        assert http.get("/v1/sites/t", headers={"Authorization": f"Bearer {wrong}"}).status_code == 401
    assert site_key_calls >= 1 and len(calls) >= site_key_calls + 2
    hex_digest = hashlib.sha256(b"").hexdigest()
    assert all(len(x) == len(y) == len(hex_digest) for x, y in calls)  # digests of equal length, not the keys

    # The server's database holds hashes: no key, no secret part, not the admin key.
    stored = b"".join(p.read_bytes() for p in env.db_path.parent.glob(f"{env.db_path.name}*"))
    assert len(stored) > 0
    for name, secret in env.keys.items():
        assert secret.encode() not in stored and _secret_of(secret).encode() not in stored, name
        assert hashlib.sha256(secret.encode()).hexdigest().encode() in stored, name
    assert ADMIN_KEY.encode() not in stored


def test_no_secrets_in_the_logs(env: Env) -> None:
    """Last in the module: everything above has been logged by now."""
    # A signed recording link (valid for job B; the import has no recording): used, then looked for.
    secret = hmac.new(ADMIN_KEY.encode(), b"scar3d recording links", hashlib.sha256).hexdigest()
    token = sign(secret, env.job_b, int(time.time()) + 3600)
    answer = httpx.get(f"{env.server.url}/v1/jobs/{env.job_b}/recording.rrd", params={"token": token})
    _problem(answer, 404, "job-has-no-result")  # the token was good; the job has no result
    httpx.get(f"{env.server.url}/v1/sites", headers={"Authorization": "Bearer s3d_000000000000_wrongkey"})
    log = env.server.log
    assert "event=" in log and len(log) > 0
    keys = [*env.keys.values(), *map(_secret_of, env.keys.values())]
    wrong = "s3d_000000000000_wrongkey"
    for needle in [
        ADMIN_KEY,
        token,
        token.split(".")[1],
        "Authorization",
        "authorization:",
        "Bearer ",
        wrong,
        *keys,
    ]:
        assert needle not in log, f"{needle[:12]}... is in the server log"
