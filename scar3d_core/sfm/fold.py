"""Re-baselining the registration model: fold a batch's registered photos into the feature index.

A site's scene changes; its baseline SfM model does not. A later batch photographing an object
that was added finds no 3D points on it, and the points of a removed object match nothing. After
each update the batch's views are folded in, so that later batches register against the scene as
it looks now:

1. 3D points inside a removed object's box are dropped from every image's observations.
2. Each new view's SIFT keypoints are tied to existing 3D points (descriptor matches against the
   nearest indexed views, kept when the point reprojects near the keypoint with the view's pose).
3. Keypoints left untied are matched between pairs of new views and triangulated (DLT), kept when
   they reproject within `max_reprojection_px` in both, lie in front of both and are seen under at
   least `min_triangulation_angle_deg`: new points for the regions that changed.
4. The views join the index (descriptors, point rows, retrieval descriptors).

A fold is stored per version as `sfm/folds/<version>.npz`, holding only that batch's additions,
so versions share the baseline's `features.npz` and every earlier fold file unchanged (content-
addressed storage stores each once). `registration_index` applies them in order. Each fold also
keeps the batch's change boxes and the version its photos show, which tell a re-fit
(`scar3d_core.train.refit`) which pixels of older photos are stale.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from torch import Tensor

from scar3d_core.errors import Scar3dError
from scar3d_core.scene.bundle import FOLDS_DIR, Bundle
from scar3d_core.scene.camera import Camera
from scar3d_core.sfm.align import camera_extent, nearest_views, reprojection
from scar3d_core.sfm.features import FeatureConfig, MatchConfig, SiftExtractor, dequantise, match, quantise
from scar3d_core.sfm.index import FeatureIndex, FeatureIndexConfig, load_or_build_index


def fold_file_name(version: int) -> str:
    """`sfm/folds/` file of the fold that made `version`; zero-padded so names sort by version."""
    return f"{version:08d}.npz"


@dataclass(frozen=True)
class FoldConfig:
    """Folding a batch's registered views into the registration model after an update."""

    enabled: bool = True
    """Fold each committed batch's views in (off: every batch registers against the baseline's
    model only)."""
    neighbors: int = 6
    """Indexed views nearest to a new view (centre distance and viewing direction) whose
    descriptors are matched to tie its keypoints to existing 3D points."""
    max_reprojection_px: float = 3.0
    """A tie or a triangulated point must reproject this close to its keypoint (pixels of the
    view's photo)."""
    min_triangulation_angle_deg: float = 1.5
    """Smallest angle between the two rays of a triangulated point (smaller: depth too uncertain)."""
    box_margin: float = 0.1
    """A removed object's box is grown by this fraction of its size before dropping the points in it."""
    matching: MatchConfig = field(default_factory=MatchConfig)
    """Descriptor matching between the new views and against the index."""


Features = tuple[np.ndarray, np.ndarray, np.ndarray]
"""SIFT of one photo: xy [M, 2] float64, scale [M] float32, descriptors [M, 128] float32 (unit)."""


@dataclass
class FoldView:
    """One registered photo of the batch."""

    name: str  # the name it is stored under in the bundle (images/<name>)
    camera: Camera  # its registered camera at the photo's size
    photo: Tensor  # [H, W, 3] in [0, 1]
    features: Features | None = None  # SIFT of `photo` with the index's settings, if already extracted


@dataclass
class Fold:
    """What one batch adds to the index and what its change objects make stale."""

    version: int  # the version the photos show (the one the update made)
    names: list[str]
    cameras: list[Camera]
    descriptors: list[np.ndarray]  # per view [P_i, 128] float32 unit vectors
    point_rows: list[np.ndarray]  # per view [P_i] int64 rows into the index's points after this fold
    new_points: np.ndarray  # [K, 3] float64, appended to the index's points (rows Q .. Q + K - 1)
    dropped_rows: np.ndarray  # [D] int64 rows whose observations are dropped (inside removed objects)
    retrieval_rows: (
        np.ndarray
    )  # [V, S] int32 each view's largest-scale descriptors (rows of its own; -1 pads)
    changes: list[dict[str, object]]  # {"label", "box_min", "box_max"} of the batch's change objects

    @property
    def retrieval(self) -> np.ndarray:
        """[V, S, 128] float32 the views' retrieval descriptors (zero rows pad)."""
        out = np.zeros((*self.retrieval_rows.shape, 128), np.float32)
        for k, desc in enumerate(self.descriptors):
            used = self.retrieval_rows[k] >= 0
            out[k, used] = desc[self.retrieval_rows[k][used]]
        return out

    def save(self, path: Path) -> None:
        counts = np.array([len(d) for d in self.descriptors], np.int64)
        desc = np.concatenate(self.descriptors) if self.descriptors else np.zeros((0, 128), np.float32)
        rows = np.concatenate(self.point_rows) if self.point_rows else np.zeros(0, np.int64)
        meta = {"version": self.version, "names": self.names, "changes": self.changes,
                "cameras": [c.to_dict() for c in self.cameras]}  # fmt: skip
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            meta=np.array(json.dumps(meta)),
            counts=counts,
            descriptors=quantise(desc),
            point_rows=rows,
            new_points=self.new_points.reshape(-1, 3),
            dropped_rows=self.dropped_rows,
            retrieval_rows=self.retrieval_rows,
        )

    @classmethod
    def load(cls, path: Path) -> Fold:
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                cuts = np.cumsum(data["counts"])[:-1]
                views = len(data["counts"])
                return cls(
                    int(meta["version"]),
                    [str(n) for n in meta["names"]],
                    [Camera.from_dict(e) for e in meta["cameras"]],
                    list(np.split(dequantise(data["descriptors"]), cuts)) if views else [],
                    list(np.split(data["point_rows"].astype(np.int64), cuts)) if views else [],
                    data["new_points"].astype(np.float64).reshape(-1, 3),
                    data["dropped_rows"].astype(np.int64),
                    data["retrieval_rows"].astype(np.int32),
                    list(meta["changes"]),
                )
        except (OSError, KeyError, ValueError) as exc:
            raise Scar3dError(f"{path}: not a readable fold file ({exc}); the bundle is damaged") from exc


def load_folds(sfm_dir: Path) -> list[Fold]:
    """The bundle's folds, oldest first."""
    folder = sfm_dir / FOLDS_DIR
    if not folder.is_dir():
        return []
    return [Fold.load(p) for p in sorted(folder.glob("*.npz"))]


def registration_index(bundle: Bundle, config: FeatureIndexConfig | None = None,
                       cache_dir: str | os.PathLike[str] | None = None,
                       progress: Callable[[int, int], None] | None = None) -> FeatureIndex:  # fmt: skip
    """What a batch registers against: the bundle's feature index (`load_or_build_index`, which
    `cache_dir` and `progress` are for) with its folds applied."""
    cfg = config or FeatureIndexConfig()
    base = load_or_build_index(bundle.root, bundle.manifest, cfg, cache_dir, progress)
    return apply_folds(base, load_folds(bundle.sfm_dir), cfg.max_folded_views)


def apply_folds(index: FeatureIndex, folds: Sequence[Fold], max_views: int | None = None) -> FeatureIndex:
    """The index with the folds applied in order; only the newest `max_views` folded views are kept."""
    points = [index.points]
    dropped: list[np.ndarray] = []
    names, cameras, descriptors, rows, retrieval = [], [], [], [], []
    for fold in folds:
        points.append(fold.new_points)
        dropped.append(fold.dropped_rows)
        names += fold.names
        cameras += fold.cameras
        descriptors += fold.descriptors
        rows += fold.point_rows
        retrieval += list(fold.retrieval) if len(fold.names) else []
    if max_views is not None and len(names) > max_views:
        cut = len(names) - max_views
        names, cameras, descriptors, rows, retrieval = (
            names[cut:], cameras[cut:], descriptors[cut:], rows[cut:], retrieval[cut:]
        )  # fmt: skip
    all_points = np.concatenate(points)
    gone = np.zeros(len(all_points), bool)
    for d in dropped:
        gone[d] = True
    out_desc, out_rows = [], []
    for desc, r in zip(index.descriptors + descriptors, index.point_rows + rows, strict=True):
        keep = ~gone[r]
        out_desc.append(desc[keep])
        out_rows.append(r[keep])
    stacked = index.retrieval
    if retrieval:
        stacked = np.concatenate([index.retrieval, np.stack(retrieval)])
    return FeatureIndex(index.names + names, index.cameras + cameras, out_desc, out_rows, all_points, stacked)


def points_in_boxes(points: np.ndarray, boxes: np.ndarray, margin: float) -> np.ndarray:
    """[Q] bool: which points [Q, 3] lie inside any box [R, 2, 3] (min, max) grown by `margin` x its size."""
    inside = np.zeros(len(points), bool)
    for lo, hi in boxes:
        pad = margin * (hi - lo)
        inside |= np.all((points >= lo - pad) & (points <= hi + pad), axis=1)
    return inside


def fold_batch(
    index: FeatureIndex,
    views: Sequence[FoldView],
    version: int,
    changes: Sequence[dict[str, object]] = (),
    config: FoldConfig | None = None,
    features: FeatureConfig | None = None,
    retrieval_features: int = 512,
) -> Fold:
    """The fold of a batch's registered views into `index` (the index with earlier folds applied).

    Args:
        index: the registration model the batch registered against.
        views: the batch's registered photos with their cameras.
        version: the version the update made (the scene the photos show).
        changes: the batch's change objects: {"label": "addition"|"removal", "box_min": [3],
            "box_max": [3]}; points inside removals' boxes are dropped.
        features: SIFT settings (the index's).
        retrieval_features: descriptors per view kept for retrieval (the index's setting).
    """
    cfg = config or FoldConfig()
    removals = np.array(
        [[c["box_min"], c["box_max"]] for c in changes if c.get("label") == "removal"], np.float64
    ).reshape(-1, 2, 3)
    dropped = np.nonzero(points_in_boxes(index.points, removals, cfg.box_margin))[0].astype(np.int64)
    alive = np.ones(len(index.points), bool)
    alive[dropped] = False
    missing = [v for v in views if v.features is None]
    extractor = SiftExtractor(features or FeatureConfig()) if missing else None
    feats = [v.features if v.features is not None else extractor.extract(v.photo)  # type: ignore[union-attr]
             for v in views]  # fmt: skip
    extent = camera_extent(index.cameras)
    tied = [
        _tie_to_index(index, alive, extent, v.camera, xy, desc, cfg)
        for v, (xy, _, desc) in zip(views, feats, strict=True)
    ]
    new_points, tracks = _triangulate(views, feats, tied, cfg)
    base_rows = len(index.points)
    descriptors, point_rows = [], []
    retrieval = np.full((len(views), retrieval_features), -1, np.int32)
    for k, (_, scale, desc) in enumerate(feats):
        rows = tied[k].copy()
        for q, point in tracks[k].items():
            rows[q] = base_rows + point
        keep = np.nonzero(rows >= 0)[0]
        descriptors.append(desc[keep])
        point_rows.append(rows[keep])
        order = np.argsort(-scale[keep])[:retrieval_features]
        retrieval[k, : len(order)] = order
    kept = [
        {"label": c.get("label"), "box_min": c.get("box_min"), "box_max": c.get("box_max")} for c in changes
    ]
    return Fold(version, [v.name for v in views], [v.camera for v in views], descriptors, point_rows,
                new_points, dropped, retrieval, kept)  # fmt: skip


def _tie_to_index(index: FeatureIndex, alive: np.ndarray, extent: float, camera: Camera, xy: np.ndarray,
                  desc: np.ndarray, cfg: FoldConfig) -> np.ndarray:  # fmt: skip
    """[M] int64: the live 3D point row each keypoint is tied to, or -1."""
    rows = np.full(len(xy), -1, np.int64)
    best = np.full(len(xy), np.inf)
    for b in nearest_views(camera.cam_from_world, index.cameras, extent)[: cfg.neighbors]:
        pairs = match(desc, index.descriptors[b], cfg.matching)
        if not len(pairs):
            continue
        q, r = pairs[:, 0], index.point_rows[b][pairs[:, 1]]
        ok = alive[r]
        q, r = q[ok], r[ok]
        err, z = reprojection(camera, index.points[r], xy[q])
        good = (z > 0) & (err <= cfg.max_reprojection_px) & (err < best[q])
        rows[q[good]], best[q[good]] = r[good], err[good]
    return rows


def triangulate_pairs(cam_a: Camera, cam_b: Camera, xy_a: np.ndarray, xy_b: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of matched pixels [N, 2] seen by two cameras: world points [N, 3]."""
    proj_a = (cam_a.intrinsics() @ cam_a.cam_from_world.double()[:3]).numpy()
    proj_b = (cam_b.intrinsics() @ cam_b.cam_from_world.double()[:3]).numpy()
    rows = np.stack([
        xy_a[:, :1] * proj_a[2] - proj_a[0], xy_a[:, 1:] * proj_a[2] - proj_a[1],
        xy_b[:, :1] * proj_b[2] - proj_b[0], xy_b[:, 1:] * proj_b[2] - proj_b[1],
    ], axis=1)  # [N, 4, 4]  # fmt: skip
    _, _, vt = np.linalg.svd(rows)
    hom = vt[:, -1]
    return hom[:, :3] / np.where(np.abs(hom[:, 3:]) > 1e-12, hom[:, 3:], 1e-12)


"""SIFT of a view: keypoints [M, 2], scales [M], descriptors [M, 128]."""


def _triangulate(views: Sequence[FoldView], feats: list[Features], tied: list[np.ndarray],
                 cfg: FoldConfig) -> tuple[np.ndarray, list[dict[int, int]]]:  # fmt: skip
    """New points [K, 3] from untied keypoints matched between pairs of views, and per view its
    keypoints' new point (keypoint index -> row among the new points). A keypoint joins at most
    one new point; a match whose first keypoint already has one extends that point's track."""
    points: list[np.ndarray] = []
    tracks: list[dict[int, int]] = [{} for _ in views]
    min_cos = math.cos(math.radians(cfg.min_triangulation_angle_deg))
    for a in range(len(views)):
        for b in range(a + 1, len(views)):
            free_a, free_b = np.nonzero(tied[a] < 0)[0], np.nonzero(tied[b] < 0)[0]
            pairs = match(feats[a][2][free_a], feats[b][2][free_b], cfg.matching)
            if not len(pairs):
                continue
            qa, qb = free_a[pairs[:, 0]], free_b[pairs[:, 1]]
            cam_a, cam_b = views[a].camera, views[b].camera
            xyz = triangulate_pairs(cam_a, cam_b, feats[a][0][qa], feats[b][0][qb])
            err_a, z_a = reprojection(cam_a, xyz, feats[a][0][qa])
            err_b, z_b = reprojection(cam_b, xyz, feats[b][0][qb])
            ray_a = xyz - cam_a.center.double().numpy()
            ray_b = xyz - cam_b.center.double().numpy()
            cos = np.sum(ray_a * ray_b, 1) / np.maximum(
                np.linalg.norm(ray_a, axis=1) * np.linalg.norm(ray_b, axis=1), 1e-12
            )
            good = (z_a > 0) & (z_b > 0) & (err_a <= cfg.max_reprojection_px)
            good &= (err_b <= cfg.max_reprojection_px) & (cos <= min_cos)
            for i in np.nonzero(good)[0]:
                ka, kb = int(qa[i]), int(qb[i])
                if kb in tracks[b]:
                    continue
                if ka not in tracks[a]:
                    tracks[a][ka] = len(points)
                    points.append(xyz[i])
                tracks[b][kb] = tracks[a][ka]
    return (np.array(points, np.float64).reshape(-1, 3), tracks)
