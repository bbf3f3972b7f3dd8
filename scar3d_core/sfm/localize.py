"""Localize a sparse batch of new photos against a stored baseline, in the baseline's frame.

Per photo: image checks (readable, not blank, not blurred), SIFT, retrieval of the baseline images
most likely to overlap (ratio-test matches of the photo's largest-scale descriptors against each
baseline image's; a pose prior adds the baseline views nearest to it), full matching against
those, 2D-3D correspondences through the baseline's `points3D`, PnP with LO-RANSAC and refinement
(`pycolmap.estimate_and_refine_absolute_pose`), then photometric refinement against the 3DGS render
(`refine.py`). A photo that fails gets a reason a user can act on and never stops the others.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image
from torch import Tensor

from scar3d_core.colmap_import import pycolmap
from scar3d_core.errors import Scar3dError
from scar3d_core.imageops import gaussian_blur
from scar3d_core.scene.bundle import FEATURE_INDEX, Bundle, load_bundle
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.imageio import load_image
from scar3d_core.sfm.align import camera_extent, nearest_views, reprojection
from scar3d_core.sfm.features import MatchConfig, SiftExtractor, count_matches, match
from scar3d_core.sfm.fold import registration_index
from scar3d_core.sfm.index import FeatureIndex, FeatureIndexConfig
from scar3d_core.sfm.refine import RefineConfig, RefineResult, refine_pose, resize

Progress = Callable[[str, float], None]
"""progress(stage, fraction of the batch done)"""

REGISTERED, FAILED = "registered", "failed"
BLUR_FINE_SIGMA, BLUR_MID_SIGMA = 1.0, 2.0  # pixels: the two bands of the detail ratio (`sharpness`)


@dataclass(frozen=True)
class LocalizeConfig:
    """Registering new photos against a baseline."""

    index: FeatureIndexConfig = field(default_factory=FeatureIndexConfig)
    """The baseline's feature index (SIFT settings, retrieval subset)."""
    matching: MatchConfig = field(default_factory=MatchConfig)
    """Descriptor matching."""
    refine: RefineConfig = field(default_factory=RefineConfig)
    """Photometric refinement against the baseline render."""
    query_retrieval_features: int = 512
    """Largest-scale descriptors of the new photo used to rank the baseline images."""
    num_neighbors: int = 8
    """Baseline images, best ranked first, matched in full against each photo."""
    prior_neighbors: int = 4
    """Baseline images nearest to a pose prior added to the matched ones."""
    max_feature_side: int = 1600
    """Photos larger than this (pixels, longer side) are downscaled for SIFT."""
    max_refine_side: int = 640
    """... and for photometric refinement (the pose does not depend on the image size)."""
    blank_std: float = 0.01
    """A photo whose grey levels vary less than this (std, [0, 1] units) is blank."""
    min_sharpness_ratio: float = 0.35
    """A photo whose detail ratio (`sharpness`), at the baseline's resolution, is below this
    fraction of the baseline images' median is too blurred to difference against the render."""
    min_features: int = 100
    """Fewer SIFT features: the photo lacks texture (blank, dark, blurred)."""
    min_matches: int = 30
    """2D-3D correspondences needed before estimating a pose."""
    min_inliers: int = 20
    """RANSAC inliers needed to accept a pose (a photo of another place gets about 5)."""
    min_inlier_ratio: float = 0.15
    """... and the share of correspondences they must be."""
    ransac_max_error: float = 4.0
    """RANSAC reprojection threshold in pixels of the photo at the baseline's resolution."""
    max_refined_inlier_error_px: float = 1.0
    """A photometric refinement is kept only if the median reprojection error of the PnP inliers at
    the refined pose exceeds theirs at the PnP pose by at most this (pixels of the photo at the
    baseline's resolution): a refined pose that leaves the geometric evidence is wrong (on a blurry
    baseline a 4% lower photometric cost moved a photo 0.78 deg off, docs/registration.md).
    inf: no such test."""
    refine_focal_length: bool = False
    """Estimate the focal length with the pose (for photos from another camera without intrinsics)."""
    prior_max_rotation_deg: float = 15.0
    """A registered pose further than this from its prior is flagged (the prior is wrong or stale)."""
    prior_max_distance_fraction: float = 0.2
    """... or further than this fraction of the baseline's camera extent."""
    cache_dir: str | None = None
    """Where a bundle's feature index is cached when the bundle has none (None: rebuild each call)."""


@dataclass
class Registration:
    """The outcome for one photo."""

    name: str
    status: str  # "registered" or "failed"
    reason: str = ""  # why it failed, or a warning when registered ("" otherwise)
    camera: Camera | None = None  # intrinsics at the photo's size and cam_from_world in the baseline frame
    intrinsics_source: str = ""  # "given", "exif", "baseline" (+ "+refined")
    num_features: int = 0
    num_matches: int = 0  # 2D-3D correspondences
    num_inliers: int = 0
    neighbors: list[str] = field(default_factory=list)  # baseline images matched
    pnp_cam_from_world: Tensor | None = None  # [4, 4] before photometric refinement
    refinement: RefineResult | None = None
    prior_deviation: dict[str, float] | None = None  # rotation_deg, distance from the pose prior
    seconds: float = 0.0
    # SIFT of the photo at its own size (xy [M, 2], scale [M], descriptors [M, 128]); None when it was
    # extracted from a smaller copy. Not serialised: the change result stores it (`features.npz`).
    features: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def registered(self) -> bool:
        return self.status == REGISTERED

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "status": self.status,
            "reason": self.reason,
            "camera": self.camera.to_dict() if self.camera is not None else None,
            "intrinsics_source": self.intrinsics_source,
            "num_features": self.num_features,
            "num_matches": self.num_matches,
            "num_inliers": self.num_inliers,
            "neighbors": self.neighbors,
            "pnp_cam_from_world": None
            if self.pnp_cam_from_world is None
            else self.pnp_cam_from_world.double().tolist(),
            "refinement": self.refinement.to_dict() if self.refinement is not None else None,
            "prior_deviation": self.prior_deviation,
            "seconds": round(self.seconds, 3),
        }


class _Failed(Exception):
    """A photo cannot be registered; the message is the reason shown to the user."""


ImageInput = str | Path | Tensor


def localize(
    bundle: Bundle | str | Path,
    images: Mapping[str, ImageInput] | Sequence[str | Path],
    config: LocalizeConfig | None = None,
    intrinsics: Mapping[str, Camera | Sequence[float]] | None = None,
    priors: Mapping[str, Tensor] | None = None,
    progress: Progress | None = None,
) -> list[Registration]:
    """Register each photo against the bundle's baseline.

    Args:
        bundle: the baseline version (a loaded bundle or its folder).
        images: photo files, or {name: file or RGB tensor [H, W, 3] in [0, 1]}.
        intrinsics: optional per-photo intrinsics, a `Camera` or (fx, fy, cx, cy) at the photo's size.
        priors: optional approximate cam_from_world [4, 4] per photo in the baseline's frame
            (odometry); they only choose which baseline images are matched.
    Returns:
        One `Registration` per photo, in input order; failures carry a reason.
    """
    cfg = config or LocalizeConfig()
    report = progress or (lambda stage, fraction: None)
    base = bundle if isinstance(bundle, Bundle) else load_bundle(bundle)
    items = list(images.items()) if isinstance(images, Mapping) else [(Path(p).name, p) for p in images]
    report("feature index", 0.0)
    index = registration_index(
        base, cfg.index, cfg.cache_dir,
        lambda k, n: report(f"feature index: image {k}/{n}", 0.2 * k / n),
    )  # fmt: skip
    if not index.names:
        raise Scar3dError(f"{base.root}: the baseline's SfM model has no registered images")
    start = 0.0 if (base.sfm_dir / FEATURE_INDEX).is_file() else 0.2
    context = _Context(base, index, cfg)
    results = []
    for k, (name, source) in enumerate(items):
        report(f"register {name}", start + (1 - start) * k / max(len(items), 1))
        t0 = time.perf_counter()
        reg = Registration(name=name, status=FAILED)
        try:
            _register(reg, source, context, intrinsics or {}, priors or {})
            reg.status = REGISTERED
        except _Failed as exc:
            reg.status, reg.reason, reg.camera = FAILED, str(exc), None
        except Scar3dError as exc:  # an unreadable image and the like
            reg.status, reg.reason, reg.camera = FAILED, str(exc), None
        reg.seconds = time.perf_counter() - t0
        results.append(reg)
    report("done", 1.0)
    return results


class _Context:
    """What every photo of a batch shares: the index, the extractor, the baseline's statistics."""

    def __init__(self, bundle: Bundle, index: FeatureIndex, cfg: LocalizeConfig) -> None:
        self.bundle, self.index, self.cfg = bundle, index, cfg
        self.extractor = SiftExtractor(cfg.index.features)
        self.reference = index.cameras[0]
        self.extent = camera_extent(index.cameras)
        self._sharpness: float | None = None

    @property
    def baseline_sharpness(self) -> float:
        """Median detail ratio of (up to 8 of) the baseline images."""
        if self._sharpness is None:
            names = self.index.names[:: max(len(self.index.names) // 8, 1)][:8]
            self._sharpness = float(
                np.median([sharpness(load_image(self.bundle.image_path(n))) for n in names])
            )
        return self._sharpness


def sharpness(image: Tensor) -> float:
    """Fine-to-mid detail ratio of the grey image [H, W, 3]: energy of (I - blur_1 I) over energy of
    (blur_1 I - blur_2 I) (Gaussian blurs of sigma 1 and 2 px). The spectrum's slope, not its level:
    a low-texture but sharp photo scores like a textured one (about 1-2 on sharp 320x240 photos),
    a blurred one falls well below (0.2-0.35 after a 5x5 box blur)."""
    gray = (image[..., 0] * 0.299 + image[..., 1] * 0.587 + image[..., 2] * 0.114).double()[None]
    fine, mid = gaussian_blur(gray, BLUR_FINE_SIGMA), gaussian_blur(gray, BLUR_MID_SIGMA)
    return float(((gray - fine) ** 2).mean() / ((fine - mid) ** 2).mean().clamp_min(1e-12))


def _load(source: ImageInput) -> Tensor:
    if isinstance(source, Tensor):
        if source.ndim != 3 or source.shape[2] != 3:
            raise _Failed(f"image tensor must be [H, W, 3], got {tuple(source.shape)}")
        return source.float()
    return load_image(source)


def _register(
    reg: Registration,
    source: ImageInput,
    ctx: _Context,
    intrinsics: Mapping[str, Camera | Sequence[float]],
    priors: Mapping[str, Tensor],
) -> None:
    cfg, index = ctx.cfg, ctx.index
    photo = _load(source)
    height, width = photo.shape[:2]
    camera, reg.intrinsics_source = _intrinsics(reg.name, source, width, height, ctx, intrinsics)
    _check_quality(photo, ctx)
    # SIFT at a bounded size; keypoints are scaled back to the photo's pixels.
    side = max(width, height)
    scale = min(1.0, cfg.max_feature_side / side)
    work = resize(photo, round(width * scale), round(height * scale)) if scale < 1 else photo
    xy, kp_scale, desc = ctx.extractor.extract(work)
    xy = xy / scale
    reg.num_features = len(xy)
    reg.features = (xy, kp_scale, desc) if scale == 1 else None
    if len(xy) < cfg.min_features:
        raise _Failed(
            f"only {len(xy)} SIFT features (< {cfg.min_features}): the photo is blank, dark or out of "
            "focus; retake it"
        )
    neighbors = _retrieve(desc, kp_scale, ctx, priors.get(reg.name))
    reg.neighbors = [index.names[b] for b in neighbors]
    pairs = set()
    for b in neighbors:
        for q, t in match(desc, index.descriptors[b], cfg.matching):
            pairs.add((int(q), int(index.point_rows[b][t])))
    reg.num_matches = len(pairs)
    if len(pairs) < cfg.min_matches:
        raise _Failed(
            f"too few matches to the baseline: {len(pairs)} < {cfg.min_matches} (the photo may show "
            "another place or too little of the baseline's views; take it where baseline photos were taken)"
        )
    q_idx, rows = np.array(sorted(pairs)).T
    points2d, points3d = xy[q_idx], index.points[rows]
    per_photo_px = ctx.reference.width / width
    pose, inliers, camera, inlier_mask = _pnp(points2d, points3d, camera, cfg, per_photo_px)
    reg.num_inliers = inliers
    if inliers < cfg.min_inliers or inliers < cfg.min_inlier_ratio * len(pairs):
        raise _Failed(
            f"no consistent pose: {inliers} RANSAC inliers of {len(pairs)} matches (need {cfg.min_inliers} "
            f"and {cfg.min_inlier_ratio:.0%}); the photo may show another place or a scene changed too much"
        )
    if cfg.refine_focal_length:
        reg.intrinsics_source += "+refined"
    reg.pnp_cam_from_world = pose
    camera = camera.with_pose(pose)
    if cfg.refine.enabled:
        rscale = min(1.0, cfg.max_refine_side / side)
        rcam = camera.scaled(round(width * rscale), round(height * rscale)) if rscale < 1 else camera
        rphoto = resize(photo, rcam.width, rcam.height) if rscale < 1 else photo
        reg.refinement = refine_pose(ctx.bundle.model, rcam, rphoto, cfg.refine)
        if reg.refinement.accepted:
            growth = per_photo_px * inlier_error_growth(
                camera, reg.refinement.cam_from_world, points2d[inlier_mask], points3d[inlier_mask]
            )
            if growth > cfg.max_refined_inlier_error_px:
                reason = (f"refinement raised the PnP inliers' median reprojection error by {growth:.2f} px "
                          f"(> {cfg.max_refined_inlier_error_px:g}); kept PnP")  # fmt: skip
                reg.refinement = replace(reg.refinement, cam_from_world=pose, accepted=False, reason=reason)
        camera = camera.with_pose(reg.refinement.cam_from_world)
    reg.camera = camera
    prior = priors.get(reg.name)
    if prior is not None:
        reg.prior_deviation = _deviation(camera, prior)
        if (
            reg.prior_deviation["rotation_deg"] > cfg.prior_max_rotation_deg
            or reg.prior_deviation["distance"] > cfg.prior_max_distance_fraction * ctx.extent
        ):
            reg.reason = (
                f"the pose differs from its prior by {reg.prior_deviation['rotation_deg']:.1f} deg and "
                f"{reg.prior_deviation['distance']:.3g} units; kept the image-based pose (check the odometry)"
            )


def _intrinsics(name: str, source: ImageInput, width: int, height: int, ctx: _Context,
                given: Mapping[str, Camera | Sequence[float]]) -> tuple[Camera, str]:  # fmt: skip
    eye = torch.eye(4, dtype=torch.float64)
    if name in given:
        spec = given[name]
        if isinstance(spec, Camera):
            return replace(spec.scaled(width, height), cam_from_world=eye, name=name), "given"
        values = [float(v) for v in spec]
        if len(values) != 4:
            raise _Failed(f"intrinsics of {name} must be fx, fy, cx, cy; got {len(values)} numbers")
        fx, fy, cx, cy = values
        return Camera(width, height, fx, fy, cx, cy, eye, name), "given"
    focal = _exif_focal_35mm(source)
    if focal is not None:
        f = focal / 36.0 * max(width, height)
        return Camera(width, height, f, f, width / 2.0, height / 2.0, eye, name), "exif"
    ref = ctx.reference
    if abs(width / height - ref.width / ref.height) > 0.01 * ref.width / ref.height:
        raise _Failed(
            f"the photo is {width}x{height} but the baseline camera is {ref.width}x{ref.height} (another "
            "aspect ratio) and the photo has no EXIF focal length; send its intrinsics (fx, fy, cx, cy)"
        )
    cam = ref.scaled(width, height)
    return Camera(width, height, cam.fx, cam.fy, cam.cx, cam.cy, eye, name), "baseline"


def _exif_focal_35mm(source: ImageInput) -> float | None:
    if isinstance(source, Tensor):
        return None
    try:
        with Image.open(source) as img:
            exif = img.getexif()
            value = exif.get_ifd(0x8769).get(0xA405) or exif.get(0xA405)  # FocalLengthIn35mmFilm
    except (OSError, ValueError):
        return None
    return float(value) if value else None


def _check_quality(photo: Tensor, ctx: _Context) -> None:
    cfg = ctx.cfg
    gray = photo[..., 0] * 0.299 + photo[..., 1] * 0.587 + photo[..., 2] * 0.114
    if float(gray.std()) < cfg.blank_std:
        raise _Failed(
            f"the photo is blank (grey-level spread {float(gray.std()):.4f} < {cfg.blank_std}); retake it"
        )
    ref = ctx.reference
    at_baseline = resize(photo, ref.width, ref.height) if photo.shape[1] > ref.width else photo
    ratio = sharpness(at_baseline) / max(ctx.baseline_sharpness, 1e-12)
    if ratio < cfg.min_sharpness_ratio:
        raise _Failed(
            f"the photo is too blurred: its detail is {ratio:.2f} of the baseline photos' (< "
            f"{cfg.min_sharpness_ratio}); hold the camera still or refocus and retake it"
        )


def _retrieve(desc: np.ndarray, kp_scale: np.ndarray, ctx: _Context, prior: Tensor | None) -> list[int]:
    """Baseline image indices to match in full: the best-ranked by retrieval, plus those near a prior."""
    cfg, index = ctx.cfg, ctx.index
    order = np.argsort(-kp_scale)[: cfg.query_retrieval_features]
    counts = count_matches(desc[order], index.retrieval, cfg.matching)
    ranked = [int(b) for b in np.argsort(-counts, kind="stable")[: cfg.num_neighbors] if counts[b] > 0]
    if prior is not None:
        for b in nearest_views(prior, index.cameras, ctx.extent)[: cfg.prior_neighbors]:
            if b not in ranked:
                ranked.append(b)
    return ranked


def _pnp(points2d: np.ndarray, points3d: np.ndarray, camera: Camera, cfg: LocalizeConfig,
         baseline_per_photo_px: float) -> tuple[Tensor, int, Camera, np.ndarray]:  # fmt: skip
    """LO-RANSAC PnP + refinement of points2d [M, 2] / points3d [M, 3]: cam_from_world [4, 4], inlier
    count, the (maybe refined) camera, the inliers [M] bool."""
    cam = pycolmap.Camera(
        model="PINHOLE", width=camera.width, height=camera.height,
        params=[camera.fx, camera.fy, camera.cx, camera.cy],
    )  # fmt: skip
    est = pycolmap.AbsolutePoseEstimationOptions()
    est.ransac.max_error = cfg.ransac_max_error / baseline_per_photo_px
    est.estimate_focal_length = cfg.refine_focal_length
    ref = pycolmap.AbsolutePoseRefinementOptions()
    ref.refine_focal_length = cfg.refine_focal_length
    answer = pycolmap.estimate_and_refine_absolute_pose(
        points2d.astype(np.float64), points3d.astype(np.float64), cam, est, ref
    )
    if answer is None:
        return torch.eye(4, dtype=torch.float64), 0, camera, np.zeros(len(points2d), bool)
    pose = np.eye(4)
    pose[:3] = answer["cam_from_world"].matrix()
    fx, fy, cx, cy = (float(v) for v in cam.params)
    refined = Camera(camera.width, camera.height, fx, fy, cx, cy, camera.cam_from_world, camera.name)
    inliers = np.asarray(answer["inlier_mask"], bool)
    return torch.from_numpy(pose), int(answer["num_inliers"]), refined, inliers


def inlier_error_growth(camera: Camera, refined: Tensor, xy: np.ndarray, points: np.ndarray) -> float:
    """How far (pixels) the median reprojection error of correspondences xy [K, 2] / points [K, 3]
    rises from `camera`'s pose to the pose `refined` [4, 4] (negative: it falls; 0 when K is 0)."""
    if not len(xy):
        return 0.0
    before, after = (
        float(np.median(reprojection(cam, points, xy)[0])) for cam in (camera, camera.with_pose(refined))
    )
    return after - before


def _deviation(camera: Camera, prior: Tensor) -> dict[str, float]:
    p = prior.double()
    rel = camera.cam_from_world.double()[:3, :3] @ p[:3, :3].T
    angle = math.degrees(math.acos(float(np.clip((float(torch.trace(rel)) - 1) / 2, -1.0, 1.0))))
    center = -p[:3, :3].T @ p[:3, 3]
    return {"rotation_deg": angle, "distance": float((camera.center.double() - center).norm())}
