"""The few entry points the service (and the CLI) call: build, import and evaluate a baseline;
register a batch of new photos against it."""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scar3d_core.detect.detect import DetectConfig, DetectionResult, detect_changes
from scar3d_core.detect.reference import BaselinePhotos
from scar3d_core.detect.result import read_result, write_result
from scar3d_core.detect.targets import target_masks
from scar3d_core.errors import Scar3dError
from scar3d_core.eval.metrics import psnr, ssim
from scar3d_core.render import rasterize
from scar3d_core.scene.bundle import (
    FEATURE_INDEX,
    FOLDS_DIR,
    IMAGE_SUFFIXES,
    Bundle,
    load_bundle,
    write_bundle,
)
from scar3d_core.scene.camera import Camera, camera_entries
from scar3d_core.scene.gaussians import spatial_order
from scar3d_core.scene.imageio import load_image, save_image
from scar3d_core.scene.ply import read_ply
from scar3d_core.sfm.align import centre_displacement_px, relative_rotation_deg, umeyama
from scar3d_core.sfm.features import FeatureConfig
from scar3d_core.sfm.fold import (
    Features,
    FoldConfig,
    FoldView,
    apply_folds,
    fold_batch,
    fold_file_name,
    load_folds,
    registration_index,
)
from scar3d_core.sfm.index import FeatureIndexConfig, build_index, load_or_build_index
from scar3d_core.sfm.localize import LocalizeConfig, Registration, localize
from scar3d_core.sfm.model import read_sfm_model
from scar3d_core.sfm.reconstruct import SfmConfig, reconstruct
from scar3d_core.sfm.refine import resize
from scar3d_core.train.baseline import TrainConfig, train_baseline
from scar3d_core.train.refit import Change, RefitConfig, current_masks
from scar3d_core.update import UpdateConfig, UpdateResult, UpdateView, update_scene
from scar3d_core.viz import RecordingConfig, write_recording

Progress = Callable[[str, float], None]
"""progress(stage, fraction done of the whole job)"""


@dataclass(frozen=True)
class BaselineConfig:
    """Building a baseline: SfM, then 3DGS training."""

    sfm: SfmConfig = field(default_factory=SfmConfig)
    """Structure from motion."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """3DGS optimisation."""
    index: FeatureIndexConfig = field(default_factory=FeatureIndexConfig)
    """The feature index stored in the bundle for localizing later batches."""
    holdout_every: int = 0
    """Keep every n-th registered view out of training, for evaluation (0: train on all)."""


@dataclass(frozen=True)
class PipelineConfig:
    """Every stage of the service's jobs in one object; a JSON file of it (`config_from_dict`) is
    what `SCAR3D_PIPELINE_CONFIG` names and what `scar3d ... --config` reads."""

    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    """Building a baseline from dense photos (SfM + 3DGS training)."""
    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    """Registering a batch's photos against the latest version."""
    detect: DetectConfig = field(default_factory=DetectConfig)
    """Change detection on the registered photos."""
    update: UpdateConfig = field(default_factory=UpdateConfig)
    """The local scene update that makes the next version."""
    fold: FoldConfig = field(default_factory=FoldConfig)
    """Folding each updated batch's views into the registration model (re-baselining)."""
    refit: RefitConfig = field(default_factory=RefitConfig)
    """A full re-fit of the 3DGS from all current photos (`scar3d refit`, `POST /v1/sites/{s}/refit`)."""
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    """The rerun recording written with each change result."""


def build_baseline(
    images_dir: str | Path,
    out: str | Path,
    config: BaselineConfig | None = None,
    site: str = "site",
    progress: Progress | None = None,
) -> tuple[Bundle, dict[str, object]]:
    """SfM + training on a folder of dense images; writes version 1 of a site as a bundle.

    Returns the bundle and a report (registration, training, held-out views).
    """
    cfg = config or BaselineConfig()
    report = progress or (lambda stage, fraction: None)
    images_dir = Path(images_dir)
    with tempfile.TemporaryDirectory(prefix="scar3d_sfm_") as tmp:
        sfm = reconstruct(images_dir, tmp, cfg.sfm, lambda s, f: report(f"sfm: {s}", 0.3 * f))
        model = read_sfm_model(sfm.model_dir)
        report("sfm: feature index for localization", 0.3)
        database = sfm.database if _same_sift(cfg.sfm, cfg.index.features) else None  # else recomputed
        index = build_index(sfm.model_dir, images_dir, cfg.index, database=database)
        index.save(sfm.model_dir / FEATURE_INDEX)
        every = cfg.holdout_every
        held = [c for i, c in enumerate(model.cameras) if every and i % every == 0]
        train_cams = [c for i, c in enumerate(model.cameras) if not (every and i % every == 0)]
        images = [load_image(images_dir / c.name) for c in train_cams]
        result = train_baseline(
            train_cams, images, model.points, model.colors, cfg.train,
            lambda i, n, loss: report(f"train: iteration {i}/{n} loss {loss:.4f}", 0.3 + 0.7 * i / n),
        )  # fmt: skip
        rep: dict[str, object] = {
            "registered": len(sfm.registered),
            "images": len(sfm.registered) + len(sfm.unregistered),
            "unregistered": sfm.unregistered,
            "sfm_attempt": sfm.attempt,
            "sfm_seconds": round(sfm.seconds, 1),
            "train_seconds": round(result.seconds, 1),
            "iterations": result.iterations,
            "gaussians": len(result.model),
            "history": result.history,
        }
        if held:
            rep["holdout"] = evaluate(result.model, held, [load_image(images_dir / c.name) for c in held])
        bundle = write_bundle(out, result.model, _with_poses(model.cameras, result.cameras), sfm.model_dir,
                              images_dir, site=site,
                              extra={"build": {k: v for k, v in rep.items() if k != "history"}})  # fmt: skip
    report("done", 1.0)
    return bundle, rep


def _with_poses(cameras: list[Camera], trained: list[Camera]) -> list[Camera]:
    """`cameras` with the poses training corrected (`TrainConfig.pose_lr`), matched by name; the
    photos training did not use (held out, left out) keep theirs."""
    poses = {c.name: c.cam_from_world for c in trained}
    return [c.with_pose(poses[c.name]) if c.name in poses else c for c in cameras]


def _same_sift(sfm: SfmConfig, features: FeatureConfig) -> bool:
    """Whether the SfM's feature extraction is the one the index wants (its database can be read)."""
    return (
        sfm.max_num_features == features.max_num_features
        and sfm.peak_threshold == features.peak_threshold
        and sfm.domain_size_pooling == features.domain_size_pooling
        and not sfm.estimate_affine_shape
    )


def import_baseline(ply: str | Path, colmap_dir: str | Path, images_dir: str | Path, out: str | Path,
                    site: str = "site") -> Bundle:  # fmt: skip
    """A bundle from a 3DGS trained elsewhere: its PLY, its COLMAP model (binary or text) and images.
    The Gaussians are stored in `spatial_order`."""
    model = spatial_order(read_ply(ply))
    sfm = read_sfm_model(colmap_dir)
    if not sfm.cameras:
        raise Scar3dError(f"{colmap_dir}: the COLMAP model has no registered images")
    missing = [c.name for c in sfm.cameras if not (Path(images_dir) / c.name).is_file()]
    if missing:
        raise Scar3dError(
            f"{len(missing)} images of the COLMAP model are not in {images_dir} (e.g. {missing[:3]}); "
            "pass the folder the model's image names are relative to"
        )
    with tempfile.TemporaryDirectory(prefix="scar3d_import_") as tmp:
        # Normalise the model to binary files so every bundle's sfm/ looks the same.
        sfm.reconstruction.write(tmp)  # type: ignore[attr-defined]
        return write_bundle(out, model, sfm.cameras, tmp, images_dir, site=site, extra={"imported": True})


def evaluate(model, cameras: list[Camera], images: list[torch.Tensor]) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Mean PSNR/SSIM of renders against images [H, W, 3]."""
    ps, ss = [], []
    with torch.no_grad():
        for cam, img in zip(cameras, images, strict=True):
            render = rasterize(model, cam).color.clamp(0, 1)
            ps.append(psnr(render, img))
            ss.append(ssim(render, img))
    return {"views": len(ps), "psnr": float(np.mean(ps)), "ssim": float(np.mean(ss))}


def cameras_into_bundle_frame(bundle: Bundle, cameras: dict[str, Camera]) -> dict[str, Camera]:
    """Map cameras given in another frame (e.g. ground truth) into the bundle's SfM frame.

    The similarity is fitted on the camera centres of the bundle's images that `cameras` also
    names (by file stem); at least three are needed.
    """
    ours = {Path(c.name).stem: c for c in bundle.cameras}
    common = [n for n in cameras if n in ours]
    if len(common) < 3:
        raise Scar3dError(
            f"only {len(common)} of the given cameras are baseline images; need 3 to align frames "
            "(include the baseline views' cameras, as a synthetic scene's cameras.json does)"
        )
    src = np.array([cameras[n].center.double().numpy() for n in common])
    dst = np.array([ours[n].center.double().numpy() for n in common])
    scale, rot, trans = umeyama(src, dst)
    mapped = {}
    for name, cam in cameras.items():
        pose = cam.cam_from_world.double().numpy()
        new = np.eye(4)
        new[:3, :3] = pose[:3, :3] @ rot.T
        new[:3, 3] = scale * pose[:3, 3] - new[:3, :3] @ trans
        mapped[name] = cam.with_pose(torch.from_numpy(new))
    return mapped


def evaluate_bundle(
    bundle_dir: str | Path, test_images: str | Path, test_cameras: str | Path
) -> dict[str, object]:
    """PSNR/SSIM of a bundle on held-out images whose cameras are in `test_cameras` (any frame)."""
    bundle = load_bundle(bundle_dir)
    cams = read_cameras_json(test_cameras)
    files = {p.stem: p for p in Path(test_images).iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg")}
    names = sorted(n for n in files if n in cams)
    if not names:
        raise Scar3dError(f"none of the images in {test_images} has a camera in {test_cameras}")
    mapped = cameras_into_bundle_frame(bundle, cams)
    images = [load_image(files[n]) for n in names]
    result = evaluate(bundle.model, [mapped[n] for n in names], images)
    return {**result, "names": names}


def read_cameras_json(path: str | Path) -> dict[str, Camera]:
    """A `cameras.json` (a list of entries, or {name: entry}) as {file stem: Camera}."""
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise Scar3dError(f"{path}: not a readable cameras JSON ({exc})") from exc
    return {Path(n).stem: Camera.from_dict(e, n) for n, e in camera_entries(raw)}


def read_target_cameras(bundle: Bundle, path: str | Path, align: bool = False) -> list[Camera]:
    """Target cameras for `detect_batch(targets=...)` from a cameras.json.

    Without `align` every entry is a target, in the bundle's frame (e.g. entries of the bundle's own
    cameras.json). With `align` the file is in another frame: it must also list three or more of
    the bundle's images, through which it is mapped (`cameras_into_bundle_frame`); its other
    entries are the targets.
    """
    cameras = read_cameras_json(path)
    if align:
        baseline = {Path(c.name).stem for c in bundle.cameras}
        mapped = cameras_into_bundle_frame(bundle, cameras)
        cameras = {n: c for n, c in mapped.items() if n not in baseline}
    if not cameras:
        besides = " besides the baseline's images" if align else ""
        raise Scar3dError(f"{path}: no target cameras in it{besides}")
    return [replace(c, name=n) for n, c in cameras.items()]


def register_batch(
    bundle_dir: Bundle | str | Path,
    images: str | Path | list[Path],
    config: LocalizeConfig | None = None,
    intrinsics: dict[str, Camera] | None = None,
    priors: dict[str, torch.Tensor] | None = None,
    progress: Progress | None = None,
) -> list[Registration]:
    """Localize a folder (or list) of new photos against a bundle; intrinsics and priors keyed by stem."""
    bundle = bundle_dir if isinstance(bundle_dir, Bundle) else load_bundle(bundle_dir)
    if isinstance(images, (str, Path)) and not Path(images).is_dir():
        raise Scar3dError(f"{images}: no such folder of photos")
    by_name = _batch_files(images)
    if not by_name:
        raise Scar3dError(f"{images}: no PNG or JPEG photos in it")
    stems = {name: p.stem for name, p in by_name.items()}
    return localize(
        bundle, by_name, config,
        intrinsics={n: intrinsics[s] for n, s in stems.items() if intrinsics and s in intrinsics},
        priors={n: priors[s] for n, s in stems.items() if priors and s in priors},
        progress=progress,
    )  # fmt: skip


def registration_errors(bundle: Bundle, registrations: list[Registration],
                        ground_truth: dict[str, Camera]) -> dict[str, object]:  # fmt: skip
    """Errors of registered poses (PnP and refined) against ground-truth cameras in any frame.

    The ground truth is mapped into the bundle's frame with `cameras_into_bundle_frame` (it must
    list the baseline views too). Pixel displacement is at the image centre, in pixels at 320 wide.
    """
    mapped = cameras_into_bundle_frame(bundle, ground_truth)
    points = np.array(read_sfm_model(bundle.sfm_dir).points.numpy())
    rows = []
    for reg in registrations:
        gt = mapped.get(Path(reg.name).stem)
        if gt is None or not reg.registered or reg.camera is None:
            continue
        row: dict[str, Any] = {"name": reg.name}
        assert reg.pnp_cam_from_world is not None
        for label, pose in (("pnp", reg.pnp_cam_from_world), ("refined", reg.camera.cam_from_world)):
            est = reg.camera.with_pose(pose)
            gt_cam = replace(est, cam_from_world=gt.cam_from_world)
            row[f"{label}_rotation_deg"] = relative_rotation_deg(est, gt_cam)
            row[f"{label}_center_error"] = float((est.center - gt_cam.center).norm())
            row[f"{label}_center_px"] = centre_displacement_px(est, gt_cam, points)
        rows.append(row)
    summary: dict[str, object] = {
        "photos": len(registrations),
        "registered": sum(r.registered for r in registrations),
        "views": rows,
    }
    for key in ("pnp_rotation_deg", "refined_rotation_deg", "pnp_center_px", "refined_center_px"):
        summary[f"median_{key}"] = float(np.median([r[key] for r in rows])) if rows else float("nan")
    return summary


def detect_batch(
    bundle_dir: str | Path,
    images: str | Path | list[Path],
    out: str | Path,
    localize_config: LocalizeConfig | None = None,
    detect_config: DetectConfig | None = None,
    intrinsics: dict[str, Camera] | None = None,
    priors: dict[str, torch.Tensor] | None = None,
    progress: Progress | None = None,
    recording: RecordingConfig | None = None,
    recording_id: str | None = None,
    targets: list[Camera] | None = None,
) -> tuple[list[Registration], DetectionResult, Path]:
    """Register a batch against a bundle, detect changes, write the change result bundle to `out`
    (with `recording.rrd` unless `recording.enabled` is off).

    `targets`: extra cameras in the bundle's frame (no photo); the change masks at each are written
    to targets/<name>/ (`detect/targets.py`)."""
    report = progress or (lambda stage, fraction: None)
    if Path(out).exists():
        raise Scar3dError(f"{out} already exists; choose a new folder or remove it first")
    bundle = load_bundle(bundle_dir)  # once: registration and detection share its model
    regs = register_batch(bundle, images, localize_config, intrinsics, priors,
                          lambda s, f: report(f"register: {s}", 0.4 * f))  # fmt: skip
    good = [r for r in regs if r.registered and r.camera is not None]
    if not good:
        reasons = "; ".join(f"{r.name}: {r.reason}" for r in regs[:3])
        raise Scar3dError(f"no photo of the batch could be registered against {bundle_dir} ({reasons})")
    detection, views = detect_registered(bundle, regs, images, detect_config,
                                         lambda s, f: report(f"detect: {s}", 0.4 + 0.6 * f))  # fmt: skip
    target_views = None
    if targets:
        report(f"detect: masks at {len(targets)} target cameras", 1.0)
        t0 = time.perf_counter()
        target_views = target_masks(bundle.model, detection, targets, detect_config)
        detection.seconds["targets"] = time.perf_counter() - t0
    photo_of = {cam.name: photo for cam, photo in views}
    path = write_result(out, regs, detection, {"bundle": str(bundle_dir), "base_version": bundle.version},
                        photos=photo_of, targets=target_views,
                        features=(localize_config or LocalizeConfig()).index.features)  # fmt: skip
    rec = recording or RecordingConfig()
    if rec.enabled:
        report("detect: writing the rerun recording", 1.0)
        write_recording(path / "recording.rrd", bundle.model, bundle.cameras, detection, photo_of,
                        recording_id or path.name, rec, targets=target_views)  # fmt: skip
    return regs, detection, path


def update_bundle(
    bundle_dir: str | Path,
    result_dir: str | Path,
    out: str | Path,
    config: UpdateConfig | None = None,
    progress: Progress | None = None,
    fold: FoldConfig | None = None,
    index: FeatureIndexConfig | None = None,
    index_cache: str | Path | None = None,
) -> tuple[UpdateResult, Bundle]:
    """Update a scene version with a change result: write version n + 1 (parent n) to `out`.

    The new bundle carries the baseline's images/ and sfm/ over and records the batch's
    registered views in its manifest (`update`). With `fold` enabled (the default) the views also
    join the bundle: their photos in images/ (named `v<n+1>_<name>`) and cameras.json, their
    features and newly triangulated points in the registration model (`sfm/folds/`, built with
    `index`, the localization's index settings; a base version without its own feature index, an
    imported one, gets it built, from `index_cache` when the batch's registration cached it there,
    and stored in the new version), so later batches register against the scene as it is now.
    Raises Scar3dError when the result was computed against another version.
    """
    if Path(out).exists():
        raise Scar3dError(f"{out} already exists; choose a new folder or remove it first")
    bundle = load_bundle(bundle_dir)
    result = read_result(result_dir)
    if result.base_version is not None and result.base_version != bundle.version:
        raise Scar3dError(
            f"{result_dir} was computed against version {result.base_version}, but {bundle_dir} is version "
            f"{bundle.version}; run `scar3d detect` against this version first"
        )
    model = bundle.model
    if len(result.removed) and int(result.removed.max()) >= len(model):
        raise Scar3dError(f"{result_dir} removes Gaussians that {bundle_dir} does not have; wrong bundle?")
    views = [UpdateView(cam, photo, add, rem) for cam, photo, add, rem in result.views()]
    if not views:
        raise Scar3dError(f"{result_dir} holds no registered view with its photo; nothing to update from")
    report = progress or (lambda stage, fraction: None)
    update = update_scene(
        model, views, result.removed, config, lambda s, f: report(s, 0.9 * f), anchors=list(bundle.cameras)
    )
    record: dict[str, Any] = {
        "result": str(result_dir),
        **update.to_dict(),
        "views": [v.camera.to_dict() | {"name": v.camera.name} for v in views],
    }
    version = bundle.version + 1
    fold_cfg = fold or FoldConfig()
    with tempfile.TemporaryDirectory(prefix="scar3d_fold_") as tmp:
        cameras, added = list(bundle.cameras), dict[str, Path]()
        if fold_cfg.enabled:
            report("folding the views into the registration model", 0.9)
            index_cfg = index or FeatureIndexConfig()
            folded, added, record["fold"] = _fold_views(bundle, views, result.doc.get("objects", []), version,
                                                        fold_cfg, index_cfg, Path(tmp), index_cache,
                                                        result.features(index_cfg.features))  # fmt: skip
            cameras += folded
        new = write_bundle(out, update.model, cameras, bundle.sfm_dir, bundle.root / "images",
                           site=str(bundle.manifest.get("site", "site")), version=version,
                           parent=bundle.version, extra={"update": record}, added_files=added)  # fmt: skip
    report("done", 1.0)
    return update, new


FoldOutput = tuple[list[Camera], dict[str, Path], dict[str, Any]]
"""The folded views as bundle cameras, the files they add and the manifest's record of them."""


def _fold_views(bundle: Bundle, views: list[UpdateView], objects: list[dict[str, Any]], version: int,
                cfg: FoldConfig, index_cfg: FeatureIndexConfig, tmp: Path,
                index_cache: str | Path | None,
                features: dict[str, Features] | None = None) -> FoldOutput:  # fmt: skip
    """The batch's views as bundle cameras, the files they add (photos, the fold) and a record.

    `features`: photo name -> the SIFT features registration extracted from it (the change
    result's), used for the photos kept at their size instead of extracting them again."""
    fold_views = []
    width = max(c.width for c in bundle.cameras)
    taken = {c.name for c in bundle.cameras}
    for v in views:  # stored at the baseline's working resolution, as PNG
        name, k = f"v{version}_{Path(v.camera.name).stem}.png", 1
        while name in taken:  # a.jpg and a.png of one batch
            name, k = f"v{version}_{Path(v.camera.name).stem}_{k}.png", k + 1
        taken.add(name)
        camera, photo = replace(v.camera, name=name), v.photo
        extracted = (features or {}).get(v.camera.name)
        if camera.width > width:
            camera = camera.scaled(width, max(1, round(camera.height * width / camera.width)))
            photo, extracted = resize(photo, camera.width, camera.height), None
        fold_views.append(FoldView(name, camera, photo, extracted))
    base_index = load_or_build_index(bundle.root, bundle.manifest, index_cfg, index_cache)
    index = apply_folds(base_index, load_folds(bundle.sfm_dir), index_cfg.max_folded_views)
    fold = fold_batch(
        index, fold_views, version, objects, cfg, index_cfg.features, index_cfg.retrieval_features
    )
    added: dict[str, Path] = {}
    if not (bundle.sfm_dir / FEATURE_INDEX).is_file():  # built for this version: keep it from now on
        base_index.save(tmp / FEATURE_INDEX)
        added[f"sfm/{FEATURE_INDEX}"] = tmp / FEATURE_INDEX
    for view in fold_views:
        save_image(tmp / view.name, view.photo)
        added[f"images/{view.name}"] = tmp / view.name
    fold.save(tmp / fold_file_name(version))
    added[f"sfm/{FOLDS_DIR}/{fold_file_name(version)}"] = tmp / fold_file_name(version)
    observations = sum(len(r) for r in fold.point_rows)
    known = sum(int((r < len(index.points)).sum()) for r in fold.point_rows)
    reused = sum(v.features is not None for v in fold_views)
    record = {"views": len(fold_views), "observations": observations, "tied_to_known_points": known,
              "new_points": len(fold.new_points), "dropped_points": len(fold.dropped_rows),
              "features_reused": reused}  # fmt: skip
    return [v.camera for v in fold_views], added, record


def refit_bundle(
    bundle_dir: str | Path,
    out: str | Path,
    config: RefitConfig | None = None,
    index: FeatureIndexConfig | None = None,
    progress: Progress | None = None,
) -> tuple[Bundle, dict[str, object]]:
    """Re-fit the 3DGS from all the bundle's photos (the baseline's and every folded batch's), each
    without its stale regions (`scar3d_core.train.refit`), from the registration model's points;
    write it as version n + 1 (parent n) to `out`, with images/, cameras and sfm/ carried over.

    Returns the bundle and a report (photos used, stale fraction, training).
    """
    cfg = config or RefitConfig()
    report = progress or (lambda stage, fraction: None)
    if Path(out).exists():
        raise Scar3dError(f"{out} already exists; choose a new folder or remove it first")
    bundle = load_bundle(bundle_dir)
    folds = load_folds(bundle.sfm_dir)
    taken = {name: fold.version for fold in folds for name in fold.names}
    changes = [Change(fold.version, tuple(c["box_min"]), tuple(c["box_max"]))  # type: ignore[arg-type]
               for fold in folds for c in fold.changes if c.get("box_min") is not None]  # fmt: skip
    cameras = list(bundle.cameras)
    masks = current_masks(cameras, [taken.get(c.name, 0) for c in cameras], changes, cfg.box_margin)
    use = [k for k, m in enumerate(masks) if float(m.float().mean()) >= cfg.min_current_fraction]
    if not use:
        raise Scar3dError(
            f"{bundle_dir}: no photo has enough current pixels to re-fit from; upload a batch first"
        )
    report("refit: initial points from the registration model", 0.0)
    photos = {c.name: load_image(bundle.image_path(c.name)) for c in cameras}
    points, colors = _live_points(bundle, index or FeatureIndexConfig(), photos)
    images = [photos[cameras[k].name] for k in use]
    result = train_baseline(
        [cameras[k] for k in use], images, points, colors, cfg.train,
        lambda i, n, loss: report(f"refit: iteration {i}/{n} loss {loss:.4f}", 0.05 + 0.9 * i / n),
        masks=[masks[k] for k in use],
    )  # fmt: skip
    rep: dict[str, object] = {
        "photos": len(use),
        "photos_left_out": len(cameras) - len(use),
        "folded_photos": sum(cameras[k].name in taken for k in use),
        "stale_fraction": round(1.0 - float(torch.cat([masks[k].flatten() for k in use]).float().mean()), 4),
        "changes": len(changes),
        "initial_points": len(points),
        "train_seconds": round(result.seconds, 1),
        "iterations": result.iterations,
        "gaussians": len(result.model),
    }
    report("refit: writing the bundle", 0.97)
    new = write_bundle(out, result.model, _with_poses(cameras, result.cameras), bundle.sfm_dir,
                       bundle.root / "images", site=str(bundle.manifest.get("site", "site")),
                       version=bundle.version + 1, parent=bundle.version, extra={"refit": rep})  # fmt: skip
    report("done", 1.0)
    return new, rep


def _live_points(bundle: Bundle, index_cfg: FeatureIndexConfig,
                 photos: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """The registration model's points [P, 3] that some indexed photo (`photos`: name -> [H, W, 3])
    still observes, with their mean colour [P, 3] in those photos."""
    index = registration_index(bundle, index_cfg)
    sums = np.zeros((len(index.points), 3))
    counts = np.zeros(len(index.points))
    for name, camera, rows in zip(index.names, index.cameras, index.point_rows, strict=True):
        photo = photos.get(name)
        if photo is None or not len(rows):
            continue
        cam = camera.scaled(photo.shape[1], photo.shape[0])
        uv, z = cam.project(torch.from_numpy(index.points[rows]))
        u = uv[:, 0].floor().long().clamp(0, cam.width - 1)
        v = uv[:, 1].floor().long().clamp(0, cam.height - 1)
        ok = (z > 0).numpy()
        np.add.at(sums, rows[ok], photo[v, u].double().numpy()[ok])
        np.add.at(counts, rows[ok], 1.0)
    live = counts > 0
    if not live.any():
        raise Scar3dError(
            f"{bundle.root}: its registration model has no observed points to start a re-fit from"
        )
    colors = sums[live] / counts[live, None]
    return torch.from_numpy(index.points[live]), torch.from_numpy(colors).float()


def detect_registered(
    bundle: Bundle,
    regs: list[Registration],
    images: str | Path | list[Path],
    detect_config: DetectConfig | None = None,
    progress: Progress | None = None,
) -> tuple[DetectionResult, list[tuple[Camera, torch.Tensor]]]:
    """Detection on the batch's registered photos (`regs` from `register_batch` of `images`)
    against `bundle`, as `detect_batch` detects: the detection (with its seconds, registration's
    included) and the views it compared, (camera, photo [H, W, 3])."""
    files = _batch_files(images)
    views = [(r.camera, load_image(files[r.name])) for r in regs if r.registered and r.camera is not None]
    t0 = time.perf_counter()
    photos = BaselinePhotos.of_bundle(bundle)
    detection = detect_changes(bundle.model, views, detect_config, baseline_photos=photos, progress=progress)
    detection.seconds["total_detection"] = time.perf_counter() - t0
    detection.seconds["registration"] = sum(r.seconds for r in regs)
    return detection, views


def _batch_files(images: str | Path | list[Path]) -> dict[str, Path]:
    if isinstance(images, (str, Path)):
        return {p.name: p for p in sorted(Path(images).iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES}
    return {Path(p).name: Path(p) for p in images}
