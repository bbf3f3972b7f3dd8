"""What a worker process does with one claimed job: the real pipeline, artifacts first, then one
transaction. Runs in its own process (spawned by the local executor, or by `scar3d worker`)."""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from service.bundles import bundle_folder
from service.config import Settings
from service.db.models import Batch, Job, SceneVersion, Site
from service.db.session import make_engine, make_sessionmaker, transaction
from service.faults import failpoint
from service.gc import job_folder
from service.jobs.queue import (
    JOB_OPTIONS,
    STORED_RESULT,
    STORED_UPDATE,
    Claim,
    JobCancelled,
    LeaseLost,
    commit_version,
    finish,
    note_stored,
    report,
)
from service.logs import log_event
from service.storage import Storage, StorageError
from service.versionstore import materialize, read_files, store_version

log = logging.getLogger("scar3d.worker")

PROGRESS_EVERY_S = 1.0
"""Progress is written at most this often (and on every change of stage)."""


class JobFailed(Exception):
    """A failure the user can act on; `type` is the stable problem type shown in the job."""

    def __init__(self, message: str, type_: str) -> None:
        super().__init__(message)
        self.type = type_


class _Reporter:
    """The pipeline's progress callback: throttled DB writes, a heartbeat thread, cancel checks."""

    def __init__(self, factory: sessionmaker[Session], claim: Claim, heartbeat_s: float) -> None:
        self.factory, self.claim = factory, claim
        self.stage, self.progress, self.last_write, self.last_major = "starting", 0.0, 0.0, ""
        self.stop_reason: BaseException | None = None
        self._written_major: str | None = None
        self._closed: dict[str, float] | None = None
        self.seconds: dict[str, float] = {}
        self._stage_start = time.perf_counter()
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._beat, args=(heartbeat_s,), daemon=True)
        self._thread.start()

    def __call__(self, stage: str, fraction: float) -> None:
        if self.stop_reason is not None:
            raise self.stop_reason
        major = stage.split(":")[0]
        now = time.perf_counter()
        with self._lock:
            if major != self.last_major:
                failpoint(f"stage.{major}")
                if self.last_major:
                    self.seconds[self.last_major] = round(
                        self.seconds.get(self.last_major, 0.0) + now - self._stage_start, 3
                    )
                self._stage_start, self.last_major = now, major
            self.stage, self.progress = stage, max(self.progress, fraction)  # never backwards
            due = major != self._written_major or now - self.last_write >= PROGRESS_EVERY_S
        if due:
            self._write()
            self._written_major = major

    def close(self) -> dict[str, float]:
        """Stop the heartbeat; the seconds spent per major stage (idempotent)."""
        if self._closed is not None:
            return self._closed
        self._done.set()
        self._thread.join(timeout=5)
        if self.last_major:
            self.seconds[self.last_major] = round(
                self.seconds.get(self.last_major, 0.0) + time.perf_counter() - self._stage_start, 3
            )
        self._closed = dict(self.seconds)
        return self._closed

    def _write(self) -> None:
        with self._lock:
            stage, progress = self.stage, self.progress
            self.last_write = time.perf_counter()
        report(self.factory, self.claim, stage, progress)

    def _beat(self, every: float) -> None:
        while not self._done.wait(every):
            try:
                self._write()
            except (JobCancelled, LeaseLost) as exc:
                self.stop_reason = exc
            except Exception:  # a database hiccup: the next beat tries again
                log.warning(log_event("heartbeat_failed", job=self.claim.public_id))


def job_thread_count(settings: Settings, jobs_at_once: int) -> int | None:
    """The threads a job process should use (`Settings.job_threads`), None to keep what it has."""
    if settings.job_threads > 0:
        return settings.job_threads
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    share = max(1, cores // max(1, jobs_at_once))
    return share if share < cores else None


def limit_threads(threads: int | None) -> None:
    """Give torch and numba `threads` threads, never more than the process started with (None: keep)."""
    if threads is None:
        return
    import numba
    import torch

    torch.set_num_threads(max(1, min(threads, torch.get_num_threads())))
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]


def run_claim(settings: Settings, claim: Claim) -> None:
    """Run one claimed attempt to its end: succeeded (maybe with a new version), failed or cancelled.
    The job's threads: `job_thread_count` for the embedded pool's `workers` (`scar3d worker` sets
    `job_threads` from its concurrency)."""
    limit_threads(job_thread_count(settings, settings.workers))
    engine = make_engine(settings.resolved_database_url)
    factory = make_sessionmaker(engine)
    storage = settings.storage()
    reporter = _Reporter(factory, claim, settings.heartbeat_s)
    scratch = Path(settings.scratch_dir)
    scratch.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"job_{claim.public_id}_", dir=scratch))
    log.info(log_event("job_started", job=claim.public_id, attempt=claim.attempts))
    try:
        with transaction(factory) as db:
            job = db.get(Job, claim.job_id)
            assert job is not None
            kind = job.kind
        handler = {"build": _run_build, "import": _run_import, "batch": _run_batch, "refit": _run_refit}[kind]
        handler(settings, factory, storage, claim, work, reporter)
        log.info(log_event("job_succeeded", job=claim.public_id))
    except JobCancelled:
        finish(factory, claim, "cancelled", stage_seconds=reporter.close())
        log.info(log_event("job_cancelled", job=claim.public_id))
    except LeaseLost as exc:
        log.warning(log_event("job_lease_lost", job=claim.public_id, reason=str(exc)))
    except JobFailed as exc:
        finish(factory, claim, "failed", str(exc), exc.type, stage_seconds=reporter.close())
        log.info(log_event("job_failed", job=claim.public_id, type=exc.type))
    except Exception as exc:
        from scar3d_core.errors import Scar3dError

        if isinstance(exc, Scar3dError):
            message, type_ = str(exc), "pipeline-error"
        else:
            message, type_ = (
                f"internal error ({type(exc).__name__}: {exc}); see the worker log",
                "internal-error",
            )
            log.error(log_event("job_crashed", job=claim.public_id, error=type(exc).__name__))
            log.error(traceback.format_exc())
        finish(factory, claim, "failed", message, type_, stage_seconds=reporter.close())
    finally:
        reporter.close()
        shutil.rmtree(work, ignore_errors=True)
        engine.dispose()  # a Celery worker process runs many jobs


def _load(factory: sessionmaker[Session], claim: Claim) -> tuple[Job, Site, Batch]:
    with transaction(factory) as db:
        job = db.get(Job, claim.job_id)
        assert job is not None and job.batch_id is not None
        site, batch = db.get(Site, job.site_id), db.get(Batch, job.batch_id)
        assert site is not None and batch is not None
        batch.images  # noqa: B018 - load the images before the session closes
        return job, site, batch


def _fetch_images(
    storage: Storage, batch: Batch, folder: Path, client_names: bool = False
) -> dict[str, Path]:
    """The batch's photos as files named by their safe names (or by the client's base names, which
    an import checked are safe and which its COLMAP model refers to); {client stem: local path}."""
    folder.mkdir(parents=True, exist_ok=True)
    by_client: dict[str, Path] = {}
    for image in batch.images:
        name = Path(image.client_name).name if client_names else image.name + Path(image.key).suffix
        target = folder / name
        with storage.open(image.key) as src, open(target, "wb") as dst:
            shutil.copyfileobj(src, dst)
        by_client[Path(image.client_name).stem] = target
    return by_client


def _store(storage: Storage, local: Path, key: str, what: str) -> None:
    """Upload a folder under `key`; when the store fails, delete what was written and fail the job
    with 'storage-error' (nothing half-written stays behind, no row points at it)."""
    try:
        storage.put_dir(local, key)
    except OSError as exc:
        try:
            storage.delete(key)
        except OSError:
            log.warning(log_event("cleanup_failed", key=key))
        raise _store_failed(what, exc) from exc


def _store_failed(what: str, exc: OSError) -> JobFailed:
    return JobFailed(
        f"the artifact store failed while writing {what} ({exc}); nothing was committed: "
        "retry the job (POST /v1/jobs/<id>/retry) once the store works",
        "storage-error",
    )


def _version_key(site: Site, number: int, claim: Claim) -> str:
    return f"sites/{site.id}/versions/{number}-{claim.public_id}-a{claim.attempts}"


def _commit_bundle(settings: Settings, factory: sessionmaker[Session], storage: Storage, claim: Claim,
                   site: Site, bundle_root: Path, number: int, parent: int | None, summary: dict[str, Any],
                   reporter: _Reporter, result_key: str | None = None, base_location: str | None = None,
                   staged: dict[str, Any] | None = None) -> None:  # fmt: skip
    """Store the bundle as version `number` (only the chunks its base version lacks), then commit
    the row; the file list is written last, so no row ever points at a partial version. `staged`:
    noted in the job once the bundle is stored (STORED_UPDATE, with its location), so an attempt
    that dies before the row reuses the bundle instead of updating the scene again."""
    from scar3d_core.scene.bundle import load_bundle

    reporter("commit: writing the bundle", 0.97)
    bundle = load_bundle(bundle_root)
    key = _version_key(site, number, claim)
    try:
        base = read_files(storage, base_location) if base_location else None
        stored = store_version(storage, bundle_root, key, base)
    except OSError as exc:
        raise _store_failed(f"version {number}", exc) from exc
    if staged is not None:
        note_stored(factory, claim, STORED_UPDATE, {**staged, "location": key})
    reporter("commit: new version", 0.99)
    failpoint("commit.version_row")
    info = {"manifest": bundle.manifest.get("counts", {}), "stored": asdict(stored)}
    version = SceneVersion(number=number, parent=parent, location=key, gaussians=len(bundle.model),
                           cameras=len(bundle.cameras), images=len(bundle.cameras), info=info)  # fmt: skip
    summary = {**summary, "new_version": number}
    commit_version(factory, claim, version, summary, result_key, reporter.close())


def _run_build(settings: Settings, factory: sessionmaker[Session], storage: Storage, claim: Claim, work: Path,
               reporter: _Reporter) -> None:  # fmt: skip
    from scar3d_core.pipeline import build_baseline

    _, site, batch = _load(factory, claim)
    reporter("prepare: fetching photos", 0.0)
    images = work / "images"
    _fetch_images(storage, batch, images)
    _, rep = build_baseline(images, work / "bundle", settings.pipeline.baseline, site=site.name,
                            progress=lambda s, f: reporter(s, 0.95 * f))  # fmt: skip
    summary = {k: v for k, v in rep.items() if k != "history"}
    _commit_bundle(settings, factory, storage, claim, site, work / "bundle", 1, None, summary, reporter)


def _run_import(
    settings: Settings,
    factory: sessionmaker[Session],
    storage: Storage,
    claim: Claim,
    work: Path,
    reporter: _Reporter,
) -> None:
    from scar3d_core.pipeline import import_baseline

    _, site, batch = _load(factory, claim)
    reporter("prepare: fetching files", 0.0)
    if "bundle" in batch.options.get("files", {}):
        _import_bundle_zip(settings, factory, storage, claim, work, reporter, site, batch)
        return
    images = work / "images"
    _fetch_images(storage, batch, images, client_names=True)
    colmap = work / "colmap"
    colmap.mkdir()
    files = dict(batch.options.get("files", {}))
    for name in files.get("colmap", []):
        with storage.open(f"{batch.location}/colmap/{name}") as src, open(colmap / name, "wb") as dst:
            shutil.copyfileobj(src, dst)
    ply = work / "scene.ply"
    with storage.open(f"{batch.location}/scene.ply") as src, open(ply, "wb") as dst:
        shutil.copyfileobj(src, dst)
    reporter("import: reading the scene", 0.3)
    import_baseline(ply, colmap, images, work / "bundle", site=site.name)
    _commit_bundle(
        settings, factory, storage, claim, site, work / "bundle", 1, None, {"imported": True}, reporter
    )


def _import_bundle_zip(settings: Settings, factory: sessionmaker[Session], storage: Storage, claim: Claim,
                       work: Path, reporter: _Reporter, site: Site, batch: Batch) -> None:  # fmt: skip
    """An uploaded bundle.zip (checked at upload) unpacked and checked again, committed as version 1
    with its manifest naming this site."""
    from service.api.errors import ApiError
    from service.bundles import BundleZipLimits, check_bundle_folder, extract_bundle_zip

    archive = work / "bundle.zip"
    key = f"{batch.location}/{batch.options['files']['bundle']}"
    with storage.open(key) as src, open(archive, "wb") as dst:
        shutil.copyfileobj(src, dst)
    reporter("import: unpacking the bundle", 0.2)
    root = work / "bundle"
    limits = BundleZipLimits.from_settings(settings)
    try:
        extract_bundle_zip(archive, root, limits)
        archive.unlink()
        found = check_bundle_folder(root, limits)
    except ApiError as exc:
        raise JobFailed(exc.detail, exc.type) from exc
    manifest = dict(found.manifest)
    origin = {"site": manifest.get("site"), "version": manifest.get("version")}
    manifest.update(site=site.name, version=1, parent=None, imported_from=origin)
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    _commit_bundle(settings, factory, storage, claim, site, root, 1, None,
                   {"imported": True, "bundle": origin}, reporter)  # fmt: skip


def _camera_options(options: dict[str, Any], by_client: dict[str, Path]) -> tuple[dict[str, Any] | None, ...]:
    from scar3d_core.scene.camera import Camera, camera_entries

    def cams(raw: Any) -> dict[str, Camera] | None:
        if raw is None:
            return None
        out = {}
        for name, entry in camera_entries(raw):
            stem = Path(name).stem
            if stem in by_client:
                out[by_client[stem].stem] = Camera.from_dict(entry, by_client[stem].name)
        return out

    intrinsics = cams(options.get("intrinsics"))
    priors = cams(options.get("priors"))
    return intrinsics, None if priors is None else {k: c.cam_from_world for k, c in priors.items()}


def _target_cameras(options: dict[str, Any]) -> list[Any] | None:
    """The batch's extra target cameras (Camera; checked on upload), named by their stems."""
    from scar3d_core.scene.camera import Camera, camera_entries

    raw = options.get("targets")
    if raw is None:
        return None
    return [Camera.from_dict(entry, Path(name).stem) for name, entry in camera_entries(raw)]


def _run_batch(settings: Settings, factory: sessionmaker[Session], storage: Storage, claim: Claim, work: Path,
               reporter: _Reporter) -> None:  # fmt: skip
    from scar3d_core.detect.result import read_result
    from scar3d_core.errors import Scar3dError
    from scar3d_core.pipeline import detect_batch, update_bundle

    job, site, batch = _load(factory, claim)
    with transaction(factory) as db:
        from service.db.crud import latest_version

        base = latest_version(db, site.id)
        if base is None:
            raise JobFailed(f"site {site.name!r} has no baseline yet; upload one first", "no-baseline")
        db.get(Job, claim.job_id).base_version = base.number  # type: ignore[union-attr]
    reporter("prepare: fetching the bundle and photos", 0.0)
    bundle_dir = bundle_folder(storage, base.location, work / "base")
    by_client = _fetch_images(storage, batch, work / "photos")
    intrinsics, priors = _camera_options(batch.options, by_client)
    targets = _target_cameras(batch.options)
    cfg = settings.pipeline
    # A feature index built for a base without one (an import): once, kept for this job's fold, its
    # retries and any other job on the same version.
    index_cache = cfg.localize.cache_dir or str(settings.index_cache_dir)
    result_key = _stored_result(job, storage, base.number)
    if result_key is not None:  # an earlier attempt stored it: do not register and detect again
        reporter("prepare: reusing the change result of an earlier attempt", 0.05)
        log.info(log_event("change_result_reused", job=claim.public_id, attempt=claim.attempts))
        result_dir = storage.get_dir(result_key, work / "result")
    else:
        try:
            _, _, result_dir = detect_batch(
                bundle_dir,
                work / "photos",
                work / "result",
                replace(cfg.localize, cache_dir=index_cache),
                cfg.detect,
                intrinsics,
                priors,  # type: ignore[arg-type]
                progress=lambda s, f: reporter(s, 0.05 + 0.55 * f),
                recording=cfg.recording,
                recording_id=claim.public_id,
                targets=targets,
            )
        except Scar3dError as exc:
            kind = "registration-failed" if "could be registered" in str(exc) else "pipeline-error"
            raise JobFailed(str(exc), kind) from exc
        reporter("commit: writing the change result", 0.6)
        result_key = f"{job_folder(claim.public_id)}/a{claim.attempts}/result"
        _store(storage, result_dir, result_key, "the change result")
        note_stored(factory, claim, STORED_RESULT, {"key": result_key, "base_version": base.number})
    summary = _result_summary(read_result(result_dir).doc, base.number)
    reused = _stored_update(job, storage, base.number, result_key, work / "bundle")
    if reused is not None:  # an earlier attempt updated and stored the scene, then died before its row
        reporter("prepare: reusing the updated scene of an earlier attempt", 0.6)
        log.info(log_event("update_reused", job=claim.public_id, attempt=claim.attempts))
        summary["update"] = reused
    else:
        reporter("update: removing and re-fitting the changed regions", 0.6)
        update, _ = update_bundle(bundle_dir, result_dir, work / "bundle", cfg.update,
                                  progress=lambda s, f: reporter(f"update: {s}", 0.6 + 0.35 * f),
                                  fold=cfg.fold, index=cfg.localize.index,
                                  index_cache=index_cache)  # fmt: skip
        summary["update"] = json.loads(json.dumps(update.to_dict(), default=str))
    staged = {"base_version": base.number, "result_key": result_key, "update": summary["update"]}
    _commit_bundle(settings, factory, storage, claim, site, work / "bundle", base.number + 1, base.number,
                   summary, reporter, result_key, base.location, staged)  # fmt: skip


def _run_refit(settings: Settings, factory: sessionmaker[Session], storage: Storage, claim: Claim, work: Path,
               reporter: _Reporter) -> None:  # fmt: skip
    """Re-fit the latest version's 3DGS from all the site's current photos; commit it as the next."""
    from scar3d_core.errors import Scar3dError
    from scar3d_core.pipeline import refit_bundle
    from service.db.crud import latest_version

    with transaction(factory) as db:
        job = db.get(Job, claim.job_id)
        assert job is not None
        base = latest_version(db, job.site_id)
        if base is None:
            raise JobFailed("the site has no baseline yet; upload one first", "no-baseline")
        job.base_version = base.number
        options = dict((job.summary or {}).get(JOB_OPTIONS) or {})
        site_id = job.site_id
    cfg = settings.pipeline.refit
    if options.get("iterations"):
        cfg = replace(cfg, train=replace(cfg.train, iterations=int(options["iterations"])))
    reporter("prepare: fetching the bundle", 0.0)
    bundle_dir = bundle_folder(storage, base.location, work / "base")
    try:
        _, rep = refit_bundle(bundle_dir, work / "bundle", cfg, settings.pipeline.localize.index,
                              progress=lambda s, f: reporter(s, 0.05 + 0.9 * f))  # fmt: skip
    except Scar3dError as exc:
        raise JobFailed(str(exc), "pipeline-error") from exc
    _commit_bundle(settings, factory, storage, claim, _site(factory, site_id), work / "bundle",
                   base.number + 1, base.number, {"refit": rep}, reporter,
                   base_location=base.location)  # fmt: skip


def _site(factory: sessionmaker[Session], site_id: int) -> Site:
    with transaction(factory) as db:
        site = db.get(Site, site_id)
        assert site is not None
        return site


def _stored_result(job: Job, storage: Storage, base_version: int) -> str | None:
    """The key of the change result an earlier attempt of the job stored completely (on the same
    base version), else None."""
    stored = (job.summary or {}).get(STORED_RESULT)
    if not isinstance(stored, dict) or stored.get("base_version") != base_version:
        return None
    key = str(stored.get("key", ""))
    return key if key and storage.exists(f"{key}/result.json") else None


def _stored_update(job: Job, storage: Storage, base_version: int, result_key: str,
                   folder: Path) -> dict[str, Any] | None:  # fmt: skip
    """The update report of the bundle an earlier attempt stored from this change result (on the
    same base version), written into `folder`; None (and `folder` absent) when there is none or
    it cannot be read whole (a collection removed the unreferenced folder: update again)."""
    stored = (job.summary or {}).get(STORED_UPDATE)
    if (not isinstance(stored, dict) or stored.get("base_version") != base_version
            or stored.get("result_key") != result_key):  # fmt: skip
        return None
    try:
        if read_files(storage, str(stored["location"])) is None:
            return None
        materialize(storage, str(stored["location"]), folder)
    except (OSError, KeyError, ValueError, StorageError) as exc:
        log.warning(log_event("stored_update_unreadable", job=job.public_id, error=str(exc)))
        shutil.rmtree(folder, ignore_errors=True)
        return None
    return dict(stored.get("update") or {})


CHANGE_FIELDS = ("id", "label", "box_min", "box_max", "views")
"""What a job's summary keeps of each change object (GET /v1/sites/{site}/changes)."""


def _result_summary(doc: dict[str, Any], base_version: int) -> dict[str, Any]:
    """The job's summary from its change result's result.json."""
    views, objects = doc.get("views", []), doc.get("objects", [])
    summary: dict[str, Any] = {
        "photos": len(views),
        "registered": sum(v.get("status") == "registered" for v in views),
        "objects": len(objects),
        "additions": sum(o.get("label") == "addition" for o in objects),
        "removals": sum(o.get("label") == "removal" for o in objects),
        "base_version": base_version,
        "seconds": doc.get("seconds", {}),
        "changes": [{k: o.get(k) for k in CHANGE_FIELDS} for o in objects],
    }
    if not objects:
        summary["note"] = (
            f"no change found; version {base_version + 1} has the scene of {base_version} unchanged"
        )
    return summary


def run_in_process(settings: Settings, claim: Claim) -> None:
    """Entry point of a spawned worker process."""
    from service.logs import configure_logging

    configure_logging()
    import scar3d_core.colmap_import  # noqa: F401 - cv2 before pycolmap (see that module)

    run_claim(settings, claim)


ProgressFn = Callable[[str, float], None]
