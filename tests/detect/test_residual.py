"""Residual voting (detect/residual.py) on the small scene of test_detect.py."""

from dataclasses import replace

import torch

from scar3d_core.detect import DetectConfig, detect_changes
from scar3d_core.detect.encoders import LocalStatsEncoder
from scar3d_core.detect.reference import BaselinePhotos
from scar3d_core.detect.refine import RefineConfig
from scar3d_core.detect.residual import (
    ResidualVoteConfig,
    changed_gaussians,
    residual_map,
    residual_masks,
    residual_scores,
    residual_shares,
)
from scar3d_core.eval.detection import mask_scores
from scar3d_core.render import rasterize, render_values
from scar3d_core.scene.gaussians import GaussianModel
from tests.detect.test_detect import _scene_with_object, _views


def test_the_threshold_is_robust_and_floored() -> None:
    config = ResidualVoteConfig(k_sigma=3.0, min_score=2.0)
    scores = torch.cat([torch.linspace(0.9, 1.1, 100), torch.tensor([5.0, 1.5, 9.0])]).double()
    seen = torch.ones(len(scores), dtype=torch.int64)
    seen[-1] = 0  # not seen by the batch: never changed
    changed = changed_gaussians(scores, seen, config)
    assert changed.nonzero().squeeze(1).tolist() == [100]  # 1.5 is an outlier but under the floor
    assert not changed_gaussians(torch.ones(5).double(), torch.ones(5, dtype=torch.int64), config).any()
    # Expected residuals: the constant is their median, or the floor where they are ~0.
    post, expected = torch.tensor([0.2, 0.2]).double(), torch.tensor([0.0, 0.1]).double()
    assert torch.allclose(residual_scores(post, expected, config), torch.tensor([2.0, 1.0]).double())
    exact = residual_scores(post, torch.zeros(2).double(), config)
    assert torch.allclose(exact, torch.full((2,), 0.2 / config.min_residual).double())


def _residuals(model: GaussianModel, cams: list, photos: list) -> list[torch.Tensor]:  # type: ignore[type-arg]
    enc = LocalStatsEncoder()
    out = []
    for cam, photo in zip(cams, photos, strict=True):
        with torch.no_grad():
            ren = rasterize(model, cam).color.clamp(0, 1).float()
        out.append(residual_map(enc.encode(ren), enc.encode(photo), cam.height, cam.width))
    return out


def _removal() -> tuple[GaussianModel, GaussianModel, list, list, list]:  # type: ignore[type-arg]
    """The toy scene (room + cube), its room alone, 4 views, and its photos without / with the cube."""
    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    cams = _views(cam)
    with torch.no_grad():
        removed = [rasterize(room, c).color.clamp(0, 1).float() for c in cams]
        unchanged = [rasterize(scene, c).color.clamp(0, 1).float() for c in cams]
    return scene, room, cams, removed, unchanged


def test_a_removed_object_is_voted_by_its_residual_and_masked_in_every_view() -> None:
    scene, room, cams, removed, unchanged = _removal()
    config = ResidualVoteConfig(enabled=True)
    post, seen = residual_shares(scene, cams, _residuals(scene, cams, removed), config)
    obj_seen = int((seen[len(room) :] > 0).sum())  # the front of the cube: its inner splats are hidden
    assert seen.shape == (len(scene),) and obj_seen > 50, obj_seen
    expected, _ = residual_shares(scene, cams, _residuals(scene, cams, unchanged), config)
    assert float(expected.abs().max()) < 1e-6  # the baseline fits its own (rendered) photos exactly
    changed = changed_gaussians(residual_scores(post, expected, config), seen, config)
    is_obj = changed.nonzero().squeeze(1) >= len(room)
    # Every visible splat of the cube is voted (with it, wall splats at the edge of its footprint:
    # elsewhere the residual is exactly 0 here); the masks are the cube's footprint.
    assert int(is_obj.sum()) > 0.9 * obj_seen, (int(is_obj.sum()), obj_seen)
    values = torch.zeros(len(scene), 1)
    values[len(room) :] = 1.0
    # The masks cover the cube's footprint. (They also cover the wall splats straddling its edge:
    # with a residual exactly 0 elsewhere the spread is 0 and only `min_score` limits the vote.)
    for c, m in zip(cams, residual_masks(scene, cams, changed, config), strict=True):
        truth = render_values(scene, c, values)[0][..., 0] > 0.5
        assert mask_scores(m.numpy(), truth.numpy()).recall > 0.9
    # The mask's parts smaller than `min_area` of the image are dropped (the cube's is ~10%).
    assert all(not bool(m.any()) for m in residual_masks(scene, cams, changed, replace(config, min_area=0.5)))
    # Nothing changed: nothing voted, and detection with it on finds nothing.
    still, seen = residual_shares(scene, cams, _residuals(scene, cams, unchanged), config)
    assert not changed_gaussians(residual_scores(still, expected, config), seen, config).any()
    photos = BaselinePhotos.from_pairs(list(zip(cams, unchanged, strict=True)))
    # The pixel refinement (a default) would also cut the wall pixels `pixel_gate` keeps out (below):
    # the gate is tested on its own.
    on = replace(DetectConfig(), residual=config, refine=RefineConfig(enabled=False))
    none = detect_changes(scene, list(zip(cams, unchanged, strict=True)), on, baseline_photos=photos)
    assert not none.objects and all(not bool(v.change.any()) for v in none.views)
    # With the removal, the joined masks reach the 3D stages and cover the cube in every view, and
    # the removal is labelled one: `pixel_gate` keeps the masks off the wall around the cube that
    # the voted wall splats straddling its edge render (without it the depth cue saw mostly wall
    # and called it an addition).
    found = detect_changes(scene, list(zip(cams, removed, strict=True)), on, baseline_photos=photos)
    assert found.objects and "residual" in found.seconds
    assert {o.label for o in found.objects} == {"removal"}, [o.label for o in found.objects]
    no_gate = replace(on, residual=replace(config, pixel_gate=0.0))
    ungated = detect_changes(scene, list(zip(cams, removed, strict=True)), no_gate, baseline_photos=photos)
    assert sum(float(v.change.float().mean()) for v in found.views) < sum(
        float(v.change.float().mean()) for v in ungated.views
    )
    for c, v in zip(cams, found.views, strict=True):
        truth = render_values(scene, c, values)[0][..., 0] > 0.5
        assert mask_scores(v.change.numpy(), truth.numpy()).recall > 0.9


def test_warped_baseline_photos_and_baseline_judging_keep_the_removal() -> None:
    """The options `references` (post residual: the smallest over the render and warped baseline
    photos) and `judged_in_baseline`: the photos still show the cube, so they explain nothing
    away, and the cube's splats are seen by the baseline photos, so they are still judged."""
    scene, room, cams, removed, unchanged = _removal()
    photos = BaselinePhotos.from_pairs(list(zip(cams, unchanged, strict=True)))
    config = ResidualVoteConfig(references=2, judged_in_baseline=True)
    on = replace(DetectConfig(), residual=config)
    found = detect_changes(scene, list(zip(cams, removed, strict=True)), on, baseline_photos=photos)
    assert {o.label for o in found.objects} == {"removal"}, [o.label for o in found.objects]
    values = torch.zeros(len(scene), 1)
    values[len(room) :] = 1.0
    for c, v in zip(cams, found.views, strict=True):
        truth = render_values(scene, c, values)[0][..., 0] > 0.5
        assert mask_scores(v.change.numpy(), truth.numpy()).recall > 0.9
    none = detect_changes(scene, list(zip(cams, unchanged, strict=True)), on, baseline_photos=photos)
    assert not none.objects
