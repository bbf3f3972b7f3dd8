"""The baseline's feature index: SIFT descriptors of the keypoints that have a 3D point in the SfM model.

Localizing a new photo needs, for each baseline image, descriptors tied to the model's `points3D`.
The SfM model keeps the keypoints but not the descriptors, so they are recomputed from the bundle's
images with the same SIFT settings and each recomputed keypoint is tied to the model keypoint at the
same position (within `FeatureIndexConfig.keypoint_tolerance`). This takes 1.6 s per 320x240 image
on two cores (DSP-SIFT), so the index is written into the bundle when a baseline is built
(`sfm/features.npz`, read from the SfM's own database there instead of extracted again) and, for
bundles without one, into `cache_dir` keyed by the bundle's hashes.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scar3d_core.colmap_import import pycolmap
from scar3d_core.errors import Scar3dError
from scar3d_core.scene.bundle import FEATURE_INDEX
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.imageio import load_image
from scar3d_core.sfm.features import FeatureConfig, SiftExtractor, dequantise, quantise
from scar3d_core.sfm.model import camera_of


@dataclass(frozen=True)
class FeatureIndexConfig:
    """How the baseline's feature index is built."""

    features: FeatureConfig = field(default_factory=FeatureConfig)
    """SIFT settings (must match the baseline's SfM for keypoints to coincide)."""
    keypoint_tolerance: float = 1.0
    """A recomputed keypoint is tied to a model keypoint this close (pixels)."""
    retrieval_features: int = 512
    """Descriptors per baseline image kept for retrieval (the largest-scale ones)."""
    max_folded_views: int = 240
    """Registration uses the newest this many views folded in by updates (`sfm/fold.py`; older
    folds keep their points, their views stop being matched: bounds what a long-lived site loads)."""


@dataclass
class FeatureIndex:
    """Descriptors of 3D-point keypoints of every registered baseline image."""

    names: list[str]  # baseline image names, in the order of the arrays below
    cameras: list[Camera]  # their SfM cameras (intrinsics and cam_from_world)
    descriptors: list[np.ndarray]  # per image [P_i, 128] float32 unit vectors
    point_rows: list[np.ndarray]  # per image [P_i] int64 rows of `points`
    points: np.ndarray  # [Q, 3] float64 world positions of the 3D points
    retrieval: np.ndarray  # [B, S, 128] float32: S largest-scale descriptors per image (zero-padded)

    def save(self, path: Path) -> None:
        counts = np.array([len(d) for d in self.descriptors], np.int64)
        desc = np.concatenate(self.descriptors) if self.descriptors else np.zeros((0, 128), np.float32)
        np.savez(
            path,
            names=np.array(self.names),
            cameras=np.array(json.dumps([c.to_dict() for c in self.cameras])),
            counts=counts,
            descriptors=quantise(desc),
            point_rows=np.concatenate(self.point_rows) if self.point_rows else np.zeros(0, np.int64),
            points=self.points,
            retrieval=quantise(self.retrieval.reshape(-1, 128)).reshape(self.retrieval.shape),
        )

    @classmethod
    def load(cls, path: Path) -> FeatureIndex:
        try:
            with np.load(path, allow_pickle=False) as data:
                counts = data["counts"]
                cuts = np.cumsum(counts)[:-1]
                retrieval = dequantise(data["retrieval"].reshape(-1, 128)).reshape(data["retrieval"].shape)
                return cls(
                    [str(n) for n in data["names"]],
                    [Camera.from_dict(e) for e in json.loads(str(data["cameras"]))],
                    list(np.split(dequantise(data["descriptors"]), cuts)),
                    list(np.split(data["point_rows"].astype(np.int64), cuts)),
                    data["points"].astype(np.float64),
                    retrieval,
                )
        except (OSError, KeyError, ValueError) as exc:
            raise Scar3dError(f"{path}: not a readable feature index ({exc}); delete it to rebuild") from exc


def build_index(
    sfm_dir: Path,
    images_dir: Path,
    config: FeatureIndexConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    database: Path | None = None,
) -> FeatureIndex:
    """Recompute SIFT on the registered images of the model in `sfm_dir` (images in `images_dir`).

    `database`: the COLMAP database the model was mapped from, its SIFT extracted with
    `config.features` (as `reconstruct` does with `SfmConfig`'s equal defaults). Its keypoints and
    descriptors are read instead of recomputed: the same values (COLMAP's extraction of the same
    files), without a second extraction.
    """
    cfg = config or FeatureIndexConfig()
    try:
        rec = pycolmap.Reconstruction(str(sfm_dir))
    except (ValueError, RuntimeError) as exc:
        raise Scar3dError(f"{sfm_dir}: not a readable COLMAP model ({exc})") from exc
    point_ids = sorted(rec.points3D.keys())
    row_of = {pid: i for i, pid in enumerate(point_ids)}
    points = np.array([rec.points3D[pid].xyz for pid in point_ids], np.float64).reshape(-1, 3)
    extractor = SiftExtractor(cfg.features) if database is None else None
    stored = pycolmap.Database.open(str(database)) if database is not None else None
    images = sorted((im for im in rec.images.values() if im.has_pose), key=lambda im: im.name)
    names, cameras, descriptors, rows, retrieval = [], [], [], [], []
    for k, image in enumerate(images):
        path = images_dir / image.name
        if not path.is_file():
            raise Scar3dError(f"{path}: baseline image named in the SfM model is missing")
        if stored is not None:
            xy, scale, desc = _stored_features(stored, image.image_id)
        else:
            assert extractor is not None
            xy, scale, desc = extractor.extract(load_image(path))
        model_xy = np.array([p.xy for p in image.points2D if p.has_point3D()], np.float64).reshape(-1, 2)
        model_ids = np.array([p.point3D_id for p in image.points2D if p.has_point3D()], np.int64)
        keep, which = _tie(xy, model_xy, cfg.keypoint_tolerance)
        names.append(image.name)
        cameras.append(camera_of(rec, image))
        descriptors.append(desc[keep])
        rows.append(np.array([row_of[int(pid)] for pid in model_ids[which]], np.int64))
        order = np.argsort(-scale[keep])[: cfg.retrieval_features]
        padded = np.zeros((cfg.retrieval_features, desc.shape[1]), np.float32)
        padded[: len(order)] = desc[keep][order]
        retrieval.append(padded)
        if progress is not None:
            progress(k + 1, len(images))
    if stored is not None:
        stored.close()
    stacked = np.stack(retrieval) if retrieval else np.zeros((0, cfg.retrieval_features, 128), np.float32)
    return FeatureIndex(names, cameras, descriptors, rows, points, stacked)


def _stored_features(database: Any, image_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An image's SIFT as COLMAP's feature extraction stored it, as `SiftExtractor.extract` gives it:
    xy [M, 2] float64, scale [M] float32 (COLMAP's `FeatureKeypoint::ComputeScale`, in float32 as
    there), descriptors [M, 128] float32 unit vectors."""
    keypoints = np.asarray(database.read_keypoints(image_id), np.float32).reshape(-1, 6)  # x, y, a11..a22
    a11, a12, a21, a22 = keypoints[:, 2], keypoints[:, 3], keypoints[:, 4], keypoints[:, 5]
    scale = (np.sqrt(a11 * a11 + a21 * a21) + np.sqrt(a12 * a12 + a22 * a22)) / np.float32(2.0)
    desc = np.asarray(database.read_descriptors(image_id).data).reshape(len(keypoints), -1)
    return keypoints[:, :2].astype(np.float64), scale.astype(np.float32), dequantise(desc)


def _tie(xy: np.ndarray, model_xy: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices of recomputed keypoints [M, 2] within `tolerance` of a model keypoint [K, 2], and which one."""
    if len(xy) == 0 or len(model_xy) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    dist = torch.cdist(torch.from_numpy(xy), torch.from_numpy(model_xy))  # [M, K]
    best = dist.min(dim=1)
    keep = torch.nonzero(best.values <= tolerance).squeeze(1)
    return keep.numpy().astype(np.int64), best.indices[keep].numpy().astype(np.int64)


def bundle_key(manifest: dict[str, object], config: FeatureIndexConfig) -> str:
    """Cache key of a bundle's index: the hashes of its SfM files and images, and the settings."""
    files = manifest.get("files", {})
    assert isinstance(files, dict)
    relevant = {
        k: v
        for k, v in sorted(files.items())
        if k.startswith(("sfm/", "images/")) and not k.startswith("sfm/folds/")
    }
    text = json.dumps([relevant, asdict(config)], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def load_or_build_index(
    root: Path,
    manifest: dict[str, object],
    config: FeatureIndexConfig | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> FeatureIndex:
    """The bundle's own `sfm/features.npz`, else a cached one, else built (and cached when asked)."""
    cfg = config or FeatureIndexConfig()
    own = root / "sfm" / FEATURE_INDEX
    if own.is_file():
        return FeatureIndex.load(own)
    cached = Path(cache_dir) / f"{bundle_key(manifest, cfg)}.npz" if cache_dir is not None else None
    if cached is not None and cached.is_file():
        return FeatureIndex.load(cached)
    index = build_index(root / "sfm", root / "images", cfg, progress)
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_suffix(f".{os.getpid()}.tmp.npz")
        index.save(tmp)
        os.replace(tmp, cached)
    return index
