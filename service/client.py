"""A small client for robots and scripts (httpx): create a site, upload with retries under one
Idempotency-Key, wait for jobs with back-off, download masks and the latest version."""

from __future__ import annotations

import json
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

RETRY_STATUSES = {429, 502, 503, 504}
FINISHED = {"succeeded", "failed", "cancelled"}
MEDIA_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".webp": "image/webp"}


class ApiProblem(RuntimeError):
    """An error answer of the API (problem+json): status, stable type, detail."""

    def __init__(self, status: int, type_: str, detail: str, body: dict[str, Any]) -> None:
        super().__init__(f"{status} {type_}: {detail}")
        self.status, self.type, self.detail, self.body = status, type_, detail, body


class JobFailed(RuntimeError):
    """`wait()` saw the job end failed or cancelled."""

    def __init__(self, job: dict[str, Any]) -> None:
        super().__init__(f"job {job['id']} {job['state']}: {job.get('error') or job.get('stage')}")
        self.job = job


@dataclass(frozen=True)
class RetryPolicy:
    """How uploads and reads are retried on connection errors and 429/5xx answers."""

    attempts: int = 5
    """Tries in all."""
    backoff_s: float = 0.5
    """First wait; doubled after each try."""
    max_backoff_s: float = 10.0
    """Longest wait between tries."""


@dataclass(frozen=True)
class WaitPolicy:
    """How `wait()` polls a job."""

    timeout_s: float = 3600.0
    """Give up (TimeoutError) after this long."""
    first_s: float = 0.5
    """First wait between polls."""
    max_s: float = 5.0
    """Longest wait between polls (the server's Retry-After is honoured up to this)."""


class Client:
    """`Client("http://127.0.0.1:8000", key)`; every method returns the API's JSON."""

    def __init__(self, base_url: str, key: str, timeout_s: float = 60.0, retry: RetryPolicy | None = None,
                 transport: httpx.BaseTransport | None = None) -> None:  # fmt: skip
        self.http = httpx.Client(base_url=base_url.rstrip("/"), timeout=timeout_s, transport=transport,
                                 headers={"Authorization": f"Bearer {key}"})  # fmt: skip
        self.retry = retry or RetryPolicy()

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # Sites and keys
    def create_site(self, name: str, description: str = "", exist_ok: bool = False) -> dict[str, Any]:
        try:
            return self._json("POST", "/v1/sites", json={"name": name, "description": description})
        except ApiProblem as exc:
            if exist_ok and exc.type.endswith("site-exists"):
                return self.site(name)
            raise

    def site(self, name: str) -> dict[str, Any]:
        return self._json("GET", f"/v1/sites/{name}")

    def create_key(self, site: str, scope: str = "read", name: str = "") -> dict[str, Any]:
        return self._json("POST", "/v1/keys", json={"site": site, "scope": scope, "name": name})

    # Uploads
    def upload_baseline(self, site: str, images: Iterable[str | Path], ply: str | Path | None = None,
                        colmap: Iterable[str | Path] = (), idempotency_key: str | None = None,
                        webhook_url: str | None = None) -> dict[str, Any]:  # fmt: skip
        """Dense photos (a build job), or with `ply` and `colmap` files an import job."""
        files = [("images", p) for p in images]
        if ply is not None:
            files += [("ply", ply)] + [("colmap", p) for p in colmap]
        return self._upload(f"/v1/sites/{site}/baseline", files, idempotency_key, webhook_url)

    def import_bundle(self, site: str, path: str | Path, idempotency_key: str | None = None,
                      webhook_url: str | None = None) -> dict[str, Any]:  # fmt: skip
        """A version's bundle.zip (as `download(..., "bundle.zip", ...)` writes it) → an import job that
        makes it version 1 of `site` (moving a site between servers, restoring a backup)."""
        path = Path(path)
        part = (path.name, path.read_bytes(), "application/zip")
        return self._upload(f"/v1/sites/{site}/baseline", [("bundle", part)], idempotency_key, webhook_url)

    def upload_batch(self, site: str, images: Iterable[str | Path], intrinsics: dict[str, Any] | None = None,
                     priors: dict[str, Any] | None = None, idempotency_key: str | None = None,
                     webhook_url: str | None = None,
                     targets: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
        """Post-change photos (+ cameras.json-style intrinsics and pose priors, and extra target
        cameras to draw the change masks at) → the batch job."""
        files: list[tuple[str, Any]] = [("images", p) for p in images]
        for field, value in (("intrinsics", intrinsics), ("priors", priors), ("targets", targets)):
            if value is not None:
                files.append((field, (f"{field}.json", json.dumps(value).encode(), "application/json")))
        return self._upload(f"/v1/sites/{site}/batches", files, idempotency_key, webhook_url)

    def refit(
        self, site: str, iterations: int | None = None, webhook_url: str | None = None
    ) -> dict[str, Any]:
        """A job re-fitting the site's whole 3DGS from all its current photos (for a drifted chain)."""
        body = {k: v for k, v in (("iterations", iterations), ("webhook_url", webhook_url)) if v is not None}
        return self._json("POST", f"/v1/sites/{site}/refit", json=body)

    # Jobs
    def job(self, job_id: str) -> dict[str, Any]:
        return self._json("GET", f"/v1/jobs/{job_id}")

    def jobs(self, site: str, state: str | None = None) -> list[dict[str, Any]]:
        return self._json("GET", f"/v1/sites/{site}/jobs", params={"state": state} if state else None)  # type: ignore[return-value]

    def cancel(self, job_id: str) -> dict[str, Any]:
        return self._json("POST", f"/v1/jobs/{job_id}/cancel")

    def wait(self, job_id: str, policy: WaitPolicy | None = None,
             on_progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:  # fmt: skip
        """Poll until the job ends; returns it when it succeeded, raises JobFailed otherwise."""
        policy = policy or WaitPolicy()
        deadline = time.monotonic() + policy.timeout_s
        delay = policy.first_s
        while True:
            answer = self._request("GET", f"/v1/jobs/{job_id}")
            job = answer.json()
            if on_progress is not None:
                on_progress(job)
            if job["state"] in FINISHED:
                if job["state"] != "succeeded":
                    raise JobFailed(job)
                return job  # type: ignore[no-any-return]
            if time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} still {job['state']} after {policy.timeout_s} s")
            hint = float(answer.headers.get("Retry-After", delay))
            time.sleep(min(max(delay, hint), policy.max_s))
            delay = min(delay * 2, policy.max_s)

    def result(self, job_id: str) -> dict[str, Any]:
        return self._json("GET", f"/v1/jobs/{job_id}/result")

    def download_masks(self, job_id: str, out: str | Path) -> list[Path]:
        """Every view's masks (and photo, render) into out/<view>/<kind>.png; those of the extra
        target cameras into out/targets/<name>/<kind>.png."""
        written = []
        result = self.result(job_id)
        parts = ((Path(out), result["views"]), (Path(out) / "targets", result.get("targets", [])))
        for folder, entries in parts:
            for entry in entries:
                for kind, url in entry.get("masks", {}).items():
                    path = folder / Path(url).parent.name / f"{kind}.png"
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_bytes(self._request("GET", url).content)
                    written.append(path)
        return written

    # Versions
    def version(self, site: str, ref: int | str = "latest", etag: str | None = None) -> dict[str, Any] | None:
        """A version's metadata; with the ETag of the last answer, None when nothing changed (304)."""
        headers = {"If-None-Match": etag} if etag else None
        answer = self._request("GET", f"/v1/sites/{site}/versions/{ref}", headers=headers)
        if answer.status_code == 304:
            return None
        return {**answer.json(), "etag": answer.headers.get("ETag")}

    def versions(self, site: str) -> list[dict[str, Any]]:
        return self._json("GET", f"/v1/sites/{site}/versions")  # type: ignore[return-value]

    def download(self, site: str, ref: int | str, name: str, out: str | Path) -> Path:
        """A version file (scene.ply, cameras.json, bundle.zip) streamed to `out`."""
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        with self.http.stream("GET", f"/v1/sites/{site}/versions/{ref}/{name}") as answer:
            if answer.status_code >= 400:
                answer.read()
                raise _problem(answer)
            with open(out, "wb") as fh:
                for chunk in answer.iter_bytes():
                    fh.write(chunk)
        return out

    def render(self, site: str, ref: int | str, camera: str, width: int | None = None) -> bytes:
        params: dict[str, Any] = {"camera": camera}
        if width:
            params["width"] = width
        return self._request("GET", f"/v1/sites/{site}/versions/{ref}/render", params=params).content

    # Plumbing
    def _upload(
        self, path: str, files: list[tuple[str, Any]], key: str | None, webhook: str | None
    ) -> dict[str, Any]:
        key = key or uuid.uuid4().hex  # one key for every retry of this upload
        parts = [(field, _file_part(value)) for field, value in files]
        data = {"webhook_url": webhook} if webhook else None
        return self._json("POST", path, files=parts, data=data, headers={"Idempotency-Key": key})

    def _json(self, method: str, path: str, **kwargs: Any) -> dict[str, Any]:
        return self._request(method, path, **kwargs).json()  # type: ignore[no-any-return]

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        wait = self.retry.backoff_s
        for attempt in range(1, self.retry.attempts + 1):
            try:
                answer = self.http.request(method, path, **kwargs)
            except httpx.TransportError:
                if attempt == self.retry.attempts:
                    raise
            else:
                if answer.status_code not in RETRY_STATUSES or attempt == self.retry.attempts:
                    if answer.status_code >= 400:
                        raise _problem(answer)
                    return answer
            time.sleep(wait)
            wait = min(wait * 2, self.retry.max_backoff_s)
        raise AssertionError("unreachable")


def _file_part(value: Any) -> Any:
    if isinstance(value, tuple):
        return value
    path = Path(value)
    return (path.name, path.read_bytes(), MEDIA_TYPES.get(path.suffix.lower(), "application/octet-stream"))


def _problem(answer: httpx.Response) -> ApiProblem:
    try:
        body = answer.json()
    except ValueError:
        body = {"detail": answer.text[:500]}
    return ApiProblem(answer.status_code, str(body.get("type", "")), str(body.get("detail", "")), body)
