"""Scoring the scene update on a synthetic scenario's held-out post-change views.

Rows: the baseline G_pre as it is, ours (`update_scene` with the batch's detection), Post-on-Pre
and Mixed (`update/compare.py`). Two sets of held-out views, both in the post-change state: the
test views (aimed at the changes from the post views' range) and, where the scenario has them,
the walk views (halfway between cameras of the pre-change walk: full-scene novel views). Per
view: PSNR and SSIM of the full image, PSNR of the change-centric crop (the box around the
ground-truth change, plus a margin) and PSNR of the unchanged pixels (no changed object there,
and a margin around them). LPIPS needs a pretrained network whose weights cannot be downloaded
here: it is computed (full image) only from an ONNX file the user supplies
(`UpdateEvalConfig.lpips_model`, `eval/lpips.py`); `lpips` in the result names that file, or says
why there is no LPIPS.
A second batch -- the test views, which show the post-change scene -- is then run against the
updated scene: nothing should be found where the update got it right.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scar3d_core.detect.components import dilate
from scar3d_core.detect.detect import DetectConfig, DetectionResult, detect_changes
from scar3d_core.detect.reference import BaselinePhotos
from scar3d_core.detect.result import removal_gaussians
from scar3d_core.eval.lpips import LpipsOnnx
from scar3d_core.eval.metrics import psnr, ssim
from scar3d_core.render import rasterize
from scar3d_core.scene.bundle import Bundle
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.scene.imageio import load_image
from scar3d_core.synthetic.dataset import SyntheticScene
from scar3d_core.update.compare import FinetuneConfig, finetune
from scar3d_core.update.scene_update import UpdateConfig, UpdateView, update_scene

LPIPS_NOTE = "not computed: LPIPS needs pretrained network weights, which are not available offline here"
LPIPS_FROM = "computed with the ONNX network {path}"  # `lpips` of a result when a file is given


@dataclass(frozen=True)
class UpdateEvalConfig:
    """What the update evaluation runs."""

    update: UpdateConfig = field(default_factory=UpdateConfig)
    """Our update."""
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    """Post-on-Pre and Mixed."""
    crop_margin: int = 8
    """Pixels added around the ground-truth change box for the change-centric crop."""
    unchanged_margin: int = 3
    """Pixels this close to a ground-truth change do not count as unchanged."""
    rows: tuple[str, ...] = ("baseline", "ours", "post_on_pre", "mixed")
    """Rows to run."""
    lpips_model: str | None = None
    """ONNX file of an LPIPS network (two float32 inputs [1, 3, H, W] in [-1, 1], one output: the
    distance; `eval/lpips.py`), scored on every held-out view's full image. None: LPIPS is not
    computed and the result says why."""


def _view_scores(image: Tensor, truth: Tensor, change: Tensor, cfg: UpdateEvalConfig,
                 lpips: LpipsOnnx | None = None) -> dict[str, float]:  # fmt: skip
    """Scores of one view (render and photo [H, W, 3], change mask [H, W] bool); LPIPS with `lpips`."""
    out = {"psnr": psnr(image, truth), "ssim": ssim(image, truth)}
    if lpips is not None:
        out["lpips"] = lpips.distance(image, truth)
    if bool(change.any()):
        ys, xs = torch.nonzero(change, as_tuple=True)
        m = cfg.crop_margin
        y0, y1 = max(int(ys.min()) - m, 0), min(int(ys.max()) + m + 1, change.shape[0])
        x0, x1 = max(int(xs.min()) - m, 0), min(int(xs.max()) + m + 1, change.shape[1])
        out["crop_psnr"] = psnr(image[y0:y1, x0:x1], truth[y0:y1, x0:x1])
    unchanged = ~dilate(change, cfg.unchanged_margin)
    if bool(unchanged.any()):
        out["unchanged_psnr"] = psnr(image, truth, unchanged)
    return out


def score_model(model: GaussianModel, cameras: list[Camera], photos: list[Tensor], changes: list[Tensor],
                cfg: UpdateEvalConfig, lpips: LpipsOnnx | None = None) -> dict[str, float]:  # fmt: skip
    """Mean scores over test views (photos [H, W, 3], ground-truth change masks [H, W] bool).

    `lpips`: the opened `cfg.lpips_model`, to open it once for several calls; None opens it here
    when the config names one."""
    if lpips is None and cfg.lpips_model is not None:
        lpips = LpipsOnnx(cfg.lpips_model)
    per: dict[str, list[float]] = {}
    for cam, photo, change in zip(cameras, photos, changes, strict=True):
        with torch.no_grad():
            image = rasterize(model, cam, config=cfg.update.raster).color.clamp(0, 1).to(photo.dtype)
        for k, v in _view_scores(image, photo, change, cfg, lpips).items():
            per.setdefault(k, []).append(v)
    return {k: float(np.mean(v)) for k, v in per.items()}


def _held_out(scene: SyntheticScene, cameras: dict[str, Camera], split: str
              ) -> tuple[list[Camera], list[Tensor], list[Tensor]]:  # fmt: skip
    """Cameras, photos [H, W, 3] and ground-truth change masks [H, W] bool of one held-out split."""
    names = scene.splits.get(split, [])
    photos = [scene.image(n) for n in names]
    changes = [add | rem for add, rem in (scene.masks(n) for n in names)]
    return [cameras[n] for n in names], photos, changes


def evaluate_update(bundle: Bundle, scene: SyntheticScene, test_cameras: dict[str, Camera],
                    detection: DetectionResult, photos: list[Tensor], config: UpdateEvalConfig | None = None,
                    say: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Run and score the update rows for one scenario.

    Args:
        test_cameras: the scenario's cameras in the bundle's frame, by view name (its test and
            walk views at least).
        detection: the batch's detection (its views in the order of `photos`, the post photos).
    Returns:
        {'scores': {row: mean scores on the test views}, 'seconds': {row: s}, 'lpips': the LPIPS
        file used (`LPIPS_FROM`) or why there is no LPIPS (`LPIPS_NOTE`), 'walk_scores' where the
        scenario has walk views, the second batch's object counts, 'ours': the update's report}.
    """
    cfg = config or UpdateEvalConfig()
    tell = say or (lambda text: None)
    # Opened before the rows run, so that a wrong file fails at once.
    lpips = LpipsOnnx(cfg.lpips_model) if cfg.lpips_model is not None else None
    cams, truth, changes = _held_out(scene, test_cameras, "test")
    walk = _held_out(scene, test_cameras, "walk")
    post_cams = [v.camera for v in detection.views]
    models: dict[str, GaussianModel] = {}
    seconds: dict[str, float] = {}
    extra: dict[str, Any] = {}
    for row in cfg.rows:
        t0 = time.perf_counter()
        if row == "baseline":
            models[row] = bundle.model
        elif row == "ours":
            pairs = zip(detection.views, photos, strict=True)
            views = [UpdateView(v.camera, p, v.addition, v.removal) for v, p in pairs]
            parts = [ids for _, ids in removal_gaussians(detection)]
            removed = torch.unique(torch.cat(parts)) if parts else torch.zeros(0, dtype=torch.int64)
            result = update_scene(bundle.model, views, removed, cfg.update, anchors=list(bundle.cameras))
            models[row] = result.model
            extra["ours"] = result.to_dict()
        elif row == "post_on_pre":
            models[row] = finetune(bundle.model, post_cams, photos, cfg.finetune)
        elif row == "mixed":
            pre_cams = list(bundle.cameras)
            pre_photos = [load_image(bundle.image_path(c.name)) for c in pre_cams]
            models[row] = finetune(bundle.model, pre_cams + post_cams, pre_photos + photos, cfg.finetune)
        else:
            raise ValueError(f"unknown update row {row!r}: use baseline, ours, post_on_pre or mixed")
        seconds[row] = time.perf_counter() - t0
        tell(f"  update {row}: {seconds[row]:.0f} s")
    scores = {row: score_model(m, cams, truth, changes, cfg, lpips) for row, m in models.items()}
    note = LPIPS_NOTE if cfg.lpips_model is None else LPIPS_FROM.format(path=cfg.lpips_model)
    out: dict[str, Any] = {"scores": scores, "seconds": seconds, "lpips": note, **extra}
    if walk[0]:
        out["walk_scores"] = {row: score_model(m, *walk, cfg, lpips) for row, m in models.items()}
    if "ours" in models:  # a second batch of the post-change scene against the updated one
        batch = list(zip(cams, truth, strict=True))
        before = BaselinePhotos.of_bundle(bundle)  # one photo cache for both batches
        after = photos_after_update(before, detection, photos)
        second = detect_changes(models["ours"], batch, DetectConfig(), baseline_photos=after)
        out["second_batch_objects"] = len(second.objects)
        if "baseline" in models:
            first = detect_changes(models["baseline"], batch, DetectConfig(), baseline_photos=before)
            out["second_batch_objects_on_baseline"] = len(first.objects)
    return out


FOLDED_PREFIX = "folded_"
"""Names of the batch's views among the next version's photos (kept apart from the baseline's)."""


def photos_after_update(
    base: BaselinePhotos, detection: DetectionResult, photos: list[Tensor]
) -> BaselinePhotos:
    """The photos the next version carries, as `pipeline.update_bundle` writes it with the fold on:
    the baseline's (`base`, stale where the scene changed) and the batch's registered views
    (`photos`: [H, W, 3] in the order of `detection.views`), so the second batch is detected as a
    user's next batch would be (residual voting and the references read them)."""
    folded = [replace(v.camera, name=f"{FOLDED_PREFIX}{v.camera.name}") for v in detection.views]
    photo_of = {id(cam): p for cam, p in zip(folded, photos, strict=True)}  # cameras compare by identity

    def load(cam: Camera) -> Tensor:
        return photo_of[id(cam)] if id(cam) in photo_of else base.photo(base.cameras.index(cam))

    return BaselinePhotos(base.cameras + folded, load)
