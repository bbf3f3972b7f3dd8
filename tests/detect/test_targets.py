"""Masks at target cameras that took no photo (`detect/targets.py`), on the toy room of test_detect."""

from __future__ import annotations

import torch

from scar3d_core.detect import DetectConfig, detect_changes
from scar3d_core.detect.targets import target_masks
from scar3d_core.eval.detection import mask_scores
from scar3d_core.render import rasterize, render_values
from scar3d_core.scene.gaussians import GaussianModel
from tests.detect.test_detect import _scene_with_object, _views


def _truth(scene: GaussianModel, first_object: int, camera) -> torch.Tensor:  # type: ignore[no-untyped-def]
    """[H, W] bool: where the object's Gaussians (index >= first_object) render most of the pixel."""
    values = torch.zeros(len(scene), 1)
    values[first_object:] = 1.0
    return render_values(scene, camera, values)[0][..., 0] > 0.5


def test_target_cameras_get_the_removed_and_the_added_object() -> None:
    cam, room, obj = _scene_with_object()
    cams = _views(cam, 6)
    batch, targets = [cams[i] for i in (0, 2, 3, 5)], [cams[1], cams[4]]  # targets between batch views
    with_obj = GaussianModel.cat([room, obj])
    with torch.no_grad():
        without = [rasterize(room, c).color.clamp(0, 1).float() for c in batch]
        added = [rasterize(with_obj, c).color.clamp(0, 1).float() for c in batch]
        same = [rasterize(room, c).color.clamp(0, 1).float() for c in batch]
    cfg = DetectConfig()

    removal = detect_changes(with_obj, list(zip(batch, without, strict=True)), cfg)
    drawn = target_masks(with_obj, removal, targets, cfg)
    assert [t.name for t in drawn] == [c.name for c in targets]
    for t, c in zip(drawn, targets, strict=True):
        truth = _truth(with_obj, len(room), c)
        assert mask_scores(t.removal.numpy(), truth.numpy()).f1 > 0.85, t.regions
        assert not bool(t.addition.any())
        assert {r["label"] for r in t.regions} == {"removal"}
        assert sum(int(r["pixels"]) for r in t.regions) == int(t.change.sum())  # type: ignore[call-overload]
        assert bool((t.owner[t.change] >= 0).all()) and bool((t.owner[~t.change] == -1).all())

    # An added object has no baseline Gaussians: the target sees its visual hull, in front of the wall.
    addition = detect_changes(room, list(zip(batch, added, strict=True)), cfg)
    assert addition.objects and all(o.label == "addition" for o in addition.objects)
    drawn = target_masks(room, addition, targets, cfg)
    for t, c in zip(drawn, targets, strict=True):
        scores = mask_scores(t.addition.numpy(), _truth(with_obj, len(room), c).numpy())
        assert scores.f1 > 0.55 and scores.recall > 0.9, scores
        assert not bool(t.removal.any())
        # Far from the object (the image's outer columns) nothing is drawn.
        assert not bool(t.addition[:, :10].any()) and not bool(t.addition[:, -10:].any())

    # Nothing changed: nothing to draw.
    none = detect_changes(room, list(zip(batch, same, strict=True)), cfg)
    assert all(not bool(t.change.any()) and not t.regions for t in target_masks(room, none, targets, cfg))
