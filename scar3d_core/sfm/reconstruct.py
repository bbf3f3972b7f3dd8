"""Structure from motion with pycolmap: build the registration model of a site's baseline."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from PIL import Image

from scar3d_core.colmap_import import pycolmap
from scar3d_core.errors import Scar3dError
from scar3d_core.scene.bundle import IMAGE_SUFFIXES

Progress = Callable[[str, float], None]
"""progress(stage, fraction of the whole reconstruction done)"""


class SfmError(Scar3dError):
    """Structure from motion cannot run on these images or found no model."""


@dataclass(frozen=True)
class SfmAttempt:
    """Matcher and mapper settings of one reconstruction attempt (later attempts are looser)."""

    name: str
    """Label used in logs and reports."""
    min_num_matches: int = 15
    """Image pairs with fewer verified matches are ignored by the mapper."""
    init_min_num_inliers: int = 100
    """Inliers the initial image pair needs."""
    abs_pose_min_num_inliers: int = 30
    """2D-3D inliers an image needs to be registered."""
    abs_pose_min_inlier_ratio: float = 0.25
    """... and the inlier ratio it needs."""
    init_min_tri_angle: float = 16.0
    """Minimum triangulation angle (degrees) of the initial pair."""
    guided_matching: bool = False
    """Re-match pairs guided by their two-view geometry (more matches, slower)."""
    structure_less_fallback: bool = False
    """Register an image from 2D-2D matches when it has too few 2D-3D ones (COLMAP 3.12+)."""
    abs_pose_max_error: float = 12.0
    """RANSAC reprojection threshold (pixels) when registering an image."""
    max_reg_trials: int = 3
    """How often the mapper retries registering an image."""


BRIDGE = SfmAttempt(
    "bridge", min_num_matches=6, abs_pose_min_num_inliers=6, abs_pose_min_inlier_ratio=0.02,
    abs_pose_max_error=16.0, max_reg_trials=10,
)  # fmt: skip
"""Continues mapping from the largest model to pull in the images of smaller, disjoint models."""

DEFAULT_ATTEMPTS = (
    SfmAttempt("default"),
    SfmAttempt(
        "relaxed",
        min_num_matches=10,
        init_min_num_inliers=50,
        abs_pose_min_num_inliers=15,
        abs_pose_min_inlier_ratio=0.1,
        init_min_tri_angle=8.0,
        guided_matching=True,
        structure_less_fallback=True,
    ),  # fmt: skip
)


@dataclass(frozen=True)
class SfmConfig:
    """How the baseline's SfM model is built."""

    max_exhaustive_images: int = 150
    """Match all pairs up to this many images; above it, sequential matching with loop detection off."""
    sequential_overlap: int = 20
    """Neighbours matched per image in sequential mode."""
    shared_camera: bool = True
    """All images come from one camera (one set of intrinsics refined jointly)."""
    camera_model: str = "PINHOLE"
    """COLMAP camera model. PINHOLE because the rasterizer renders pinhole images."""
    default_fov_deg: float | None = 65.0
    """Horizontal field of view assumed when the user gives no intrinsics (images carry no EXIF
    here); None leaves COLMAP's own prior (focal = 1.2 x the larger image side)."""
    max_num_features: int = 8192
    """SIFT features per image."""
    peak_threshold: float = 0.002
    """SIFT detection threshold (COLMAP's default is 0.02 / 3); lower finds more features in
    low-contrast photos."""
    domain_size_pooling: bool = True
    """DSP-SIFT descriptors: more robust matching across viewpoint changes."""
    estimate_affine_shape: bool = False
    """Affine-covariant SIFT (slower)."""
    attempts: tuple[SfmAttempt, ...] = field(default_factory=lambda: DEFAULT_ATTEMPTS)
    """Tried in order until the largest model registers `target_fraction` of the images."""
    target_fraction: float = 0.95
    """Stop trying once this share of the images is registered in one model."""
    bridge: SfmAttempt | None = BRIDGE
    """If no attempt reaches the target, continue mapping from the best model with these looser
    registration settings (None: keep the best model as it is)."""
    num_threads: int = -1
    """Threads for pycolmap (-1: all cores). Threaded matching and mapping give a slightly
    different model on each run; 1 gives the same model every time (slower)."""
    seed: int = 0
    """Random seed of the mapper."""


@dataclass
class SfmResult:
    """The chosen model and what became of every image."""

    reconstruction: Any  # pycolmap.Reconstruction
    model_dir: Path
    registered: list[str]
    unregistered: dict[str, str]  # image name -> reason
    attempt: str
    seconds: float
    history: list[dict[str, Any]]
    database: Path  # the COLMAP database the model was mapped from (features, matches)

    @property
    def fraction(self) -> float:
        total = len(self.registered) + len(self.unregistered)
        return len(self.registered) / total if total else 0.0


def list_images(images_dir: Path) -> list[str]:
    return sorted(p.name for p in images_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def _check_images(images_dir: Path, names: list[str], shared: bool) -> tuple[int, int]:
    if len(names) < 3:
        raise SfmError(f"{images_dir}: {len(names)} images; SfM needs at least 3 (a baseline wants dozens)")
    sizes: dict[tuple[int, int], list[str]] = {}
    for name in names:
        try:
            with Image.open(images_dir / name) as img:
                img.verify()
            with Image.open(images_dir / name) as img:
                sizes.setdefault(img.size, []).append(name)
        except Exception as exc:  # PIL raises many types for broken files
            raise SfmError(
                f"{images_dir / name}: not a readable image ({exc}); remove or replace it"
            ) from exc
    if shared and len(sizes) > 1:
        desc = ", ".join(f"{w}x{h}: {len(v)} (e.g. {v[0]})" for (w, h), v in sizes.items())
        raise SfmError(f"images have different sizes ({desc}) but one shared camera is required; resize them")
    return next(iter(sizes))


def reconstruct(
    images_dir: str | Path,
    work_dir: str | Path,
    config: SfmConfig | None = None,
    progress: Progress | None = None,
    camera_params: tuple[float, float, float, float] | None = None,  # fx, fy, cx, cy if known
) -> SfmResult:
    """SIFT features, matching, incremental mapping; retries with looser settings; keeps the largest model."""
    cfg = config or SfmConfig()
    images_dir, work = Path(images_dir), Path(work_dir)
    names = list_images(images_dir)
    width, height = _check_images(images_dir, names, cfg.shared_camera)
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    report = progress or (lambda stage, fraction: None)
    history: list[dict[str, Any]] = []
    best: SfmResult | None = None
    features_db = work / "features.db"
    features_db.unlink(missing_ok=True)
    for index, attempt in enumerate(cfg.attempts):
        base = index / len(cfg.attempts)
        span = 1.0 / len(cfg.attempts)
        folder = work / f"attempt_{index}_{attempt.name}"
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        db = folder / "database.db"
        if features_db.is_file():  # the attempts differ in matching and mapping only: extract once
            shutil.copyfile(features_db, db)
        else:
            report(f"{attempt.name}: features", base)
            _extract(db, images_dir, names, width, height, cfg, camera_params)
            shutil.copyfile(db, features_db)
        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = cfg.num_threads
        matching.guided_matching = attempt.guided_matching
        report(f"{attempt.name}: matching", base + 0.2 * span)
        if len(names) <= cfg.max_exhaustive_images:
            pycolmap.match_exhaustive(db, matching_options=matching, device=pycolmap.Device.cpu)
        else:
            pairing = pycolmap.SequentialPairingOptions()
            pairing.overlap = cfg.sequential_overlap
            pycolmap.match_sequential(
                db, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu
            )
        report(f"{attempt.name}: mapping", base + 0.5 * span)
        models = pycolmap.incremental_mapping(
            db, images_dir, folder / "sparse", options=_pipeline(attempt, cfg)
        )
        result = _pick(models, folder / "sparse", names, attempt.name, start, history, db)
        history.append({"attempt": attempt.name, "registered": len(result.registered) if result else 0,
                        "models": [m.num_reg_images() for m in models.values()]})  # fmt: skip
        if result is not None and (best is None or len(result.registered) > len(best.registered)):
            best = result
        if best is not None and best.fraction >= cfg.target_fraction:
            break
    if (
        best is not None
        and best.fraction < cfg.target_fraction
        and cfg.bridge is not None
        and best.unregistered
    ):
        report("bridge: mapping", 0.95)
        out = best.model_dir.parent.parent / "bridged"  # model_dir is <attempt>/sparse/<key>
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        db = best.model_dir.parent.parent / "database.db"
        models = pycolmap.incremental_mapping(
            db, images_dir, out, options=_pipeline(cfg.bridge, cfg), input_path=best.model_dir
        )
        bridged = _pick(models, out, names, f"{best.attempt}+bridge", start, history, db)
        history.append({"attempt": "bridge", "registered": len(bridged.registered) if bridged else 0,
                        "models": [m.num_reg_images() for m in models.values()]})  # fmt: skip
        if bridged is not None and len(bridged.registered) > len(best.registered):
            best = bridged
    if best is None:
        raise SfmError(
            f"SfM found no model in {images_dir} ({len(names)} images): the views may not overlap or lack "
            "texture; take more photos with overlap between neighbours"
        )
    best.history = history
    best.seconds = time.perf_counter() - start
    report("done", 1.0)
    return best


def _extract(
    db: Path,
    images_dir: Path,
    names: list[str],
    width: int,
    height: int,
    cfg: SfmConfig,
    camera_params: tuple[float, float, float, float] | None,
) -> None:
    """SIFT of every image into a new COLMAP database `db` (one shared camera unless configured)."""
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = cfg.camera_model
    params = camera_params
    if params is None and cfg.default_fov_deg is not None:
        import math

        f = width / (2.0 * math.tan(math.radians(cfg.default_fov_deg) / 2.0))
        params = (f, f, width / 2.0, height / 2.0)
    if params is not None:
        reader.camera_params = ",".join(repr(float(v)) for v in params)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = cfg.num_threads
    extraction.sift.max_num_features = cfg.max_num_features
    extraction.sift.domain_size_pooling = cfg.domain_size_pooling
    extraction.sift.peak_threshold = cfg.peak_threshold
    extraction.sift.estimate_affine_shape = cfg.estimate_affine_shape
    mode = pycolmap.CameraMode.SINGLE if cfg.shared_camera else pycolmap.CameraMode.PER_IMAGE
    pycolmap.extract_features(db, images_dir, names, camera_mode=mode, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)  # fmt: skip


def _pipeline(attempt: SfmAttempt, cfg: SfmConfig) -> Any:
    pipeline = pycolmap.IncrementalPipelineOptions()
    pipeline.num_threads = cfg.num_threads
    pipeline.random_seed = cfg.seed
    pipeline.min_num_matches = attempt.min_num_matches
    pipeline.mapper.init_min_num_inliers = attempt.init_min_num_inliers
    pipeline.mapper.abs_pose_min_num_inliers = attempt.abs_pose_min_num_inliers
    pipeline.mapper.abs_pose_min_inlier_ratio = attempt.abs_pose_min_inlier_ratio
    pipeline.mapper.abs_pose_max_error = attempt.abs_pose_max_error
    pipeline.mapper.max_reg_trials = attempt.max_reg_trials
    pipeline.mapper.init_min_tri_angle = attempt.init_min_tri_angle
    pipeline.ba_refine_principal_point = False
    pipeline.structure_less_registration_fallback = attempt.structure_less_fallback
    return pipeline


def _pick(models: dict[int, Any], sparse: Path, names: list[str], attempt: str, start: float,
          history: list[dict[str, Any]], database: Path) -> SfmResult | None:  # fmt: skip
    """The largest of `models`, written under sparse/<key> (or directly in `sparse` when it holds one)."""
    if not models:
        return None
    key, rec = max(models.items(), key=lambda kv: kv[1].num_reg_images())
    model_dir = sparse / str(key) if (sparse / str(key)).is_dir() else sparse
    registered = sorted(img.name for img in rec.images.values() if img.has_pose)
    others = {
        name: i for i, m in models.items() if i != key for name in (im.name for im in m.images.values())
    }
    unregistered = {
        n: (f"registered only in a separate model ({len(models)} models; their views do not overlap this one)"
            if n in others else "too few verified matches to the registered images")
        for n in names if n not in registered
    }  # fmt: skip
    return SfmResult(rec, model_dir, registered, unregistered, attempt, time.perf_counter() - start, history,
                     database)  # fmt: skip
