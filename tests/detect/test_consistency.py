"""Change objects the baseline's photos explain (detect/consistency.py)."""

from dataclasses import replace

import pytest
import torch

from scar3d_core.detect import DetectConfig, detect_changes
from scar3d_core.detect.consistency import ConsistencyConfig, explained_pixels, explained_pixels_reference
from scar3d_core.detect.reference import BaselinePhotos
from scar3d_core.render import rasterize
from scar3d_core.scene.gaussians import GaussianModel
from tests.detect.test_detect import _both_states, _scene_with_object, _views
from tests.update.test_footprint import _orbit


def test_explained_pixels_match_the_pixel_by_pixel_reference() -> None:
    g = torch.Generator().manual_seed(3)
    h, w = 11, 13
    photo = torch.rand(h, w, 3, generator=g, dtype=torch.float64)
    refs = []
    for k in range(3):
        noise = 0.04 * (k + 1) * torch.randn(h, w, 3, generator=g, dtype=torch.float64)
        warped = (photo.roll(k - 1, dims=1) * 0.9 + noise).clamp(0, 1)  # shifted, darker, noisy
        refs.append((warped, torch.rand(h, w, generator=g) > 0.2))
    outside = torch.rand(h, w, generator=g) > 0.3
    # a second depth: the same photos looked up elsewhere, valid on other pixels
    other = [(warped.roll(2, dims=0), torch.rand(h, w, generator=g) > 0.5) for warped, _ in refs]
    for cfg, depths in (
        (ConsistencyConfig(search_px=1, blur=1, tolerance=0.08, min_gain_pixels=10), [refs]),
        (ConsistencyConfig(search_px=2, blur=0, tolerance=0.05, match_gain=False, min_references=1), [refs]),
        (ConsistencyConfig(search_px=1, blur=1, tolerance=0.05, min_gain_pixels=10), [refs, other]),
    ):
        judged, explained = explained_pixels(photo, depths, outside, cfg)
        judged_ref, explained_ref = explained_pixels_reference(photo, depths, outside, cfg)
        assert torch.equal(judged, judged_ref)
        assert torch.equal(explained, explained_ref)
        assert 0 < int(explained.sum()) < int(judged.sum()), "the case must hold both kinds of pixels"


def test_a_brighter_batch_is_still_explained_and_a_new_colour_is_not() -> None:
    g = torch.Generator().manual_seed(4)
    h, w = 40, 50
    scene = torch.rand(h, w, 3, generator=g, dtype=torch.float64) * 0.6 + 0.2
    photo = (scene * 1.3).clamp(0, 1)  # the batch under more light
    photo[10:20, 10:20] = torch.tensor([0.9, 0.1, 0.1], dtype=torch.float64)  # something new
    ok = torch.ones(h, w, dtype=torch.bool)
    refs = [(scene, ok), (scene.roll(1, dims=0), ok)]
    outside = torch.ones(h, w, dtype=torch.bool)
    outside[8:22, 8:22] = False
    judged, explained = explained_pixels(photo, [refs], outside, ConsistencyConfig())
    assert bool(judged.all())
    assert not bool(explained[11:19, 11:19].any())
    assert float(explained[30:, 30:].double().mean()) > 0.95
    _, without_gain = explained_pixels(photo, [refs], outside, ConsistencyConfig(match_gain=False))
    assert float(without_gain[30:, 30:].double().mean()) < 0.5, "the light change alone must matter"


def _photos(model: GaussianModel, cams) -> BaselinePhotos:  # type: ignore[no-untyped-def]
    with torch.no_grad():
        return BaselinePhotos.from_pairs([(c, rasterize(model, c).color.clamp(0, 1).float()) for c in cams])


CONSISTENT = DetectConfig(consistency=ConsistencyConfig(enabled=True))


def test_a_cube_the_baseline_renders_wrong_but_its_photos_show_right_is_dropped() -> None:
    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    # The baseline's model draws the cube in another colour than its photos (and the batch) show it.
    wrong = replace(obj, sh=obj.sh.flip(-1)).with_sh_degree(room.sh_degree)
    model = GaussianModel.cat([room, wrong])
    cams = _views(cam)
    photos = _photos(scene, _orbit(cam, (-20.0, -6.0, 6.0, 20.0)))
    same, _ = _both_states(cams, room, scene)
    views = list(zip(cams, same, strict=True))
    plain = detect_changes(model, views, DetectConfig(), baseline_photos=photos)
    assert plain.objects, "the render error must look like a change without the test"
    checked = detect_changes(model, views, CONSISTENT, baseline_photos=photos)
    before = sum(int(v.change.sum()) for v in plain.views)
    after = sum(int(v.change.sum()) for v in checked.views)
    assert after < 0.01 * before, (before, after, [checked.evidence.get(o.id) for o in checked.objects])
    # What is left no baseline photo could judge (a few pixels at the image border); it stays.
    assert all(checked.evidence[o.id].judged == 0 for o in checked.objects)
    assert any(e.judged > 1000 and e.explained_share > 0.9 for e in checked.evidence.values())


@pytest.mark.parametrize("depths", [1, 6])
def test_a_real_removal_and_a_real_addition_stay(depths: int) -> None:
    consistent = DetectConfig(consistency=ConsistencyConfig(enabled=True, depths=depths))
    cam, room, obj = _scene_with_object()
    with_obj = GaussianModel.cat([room, obj])
    cams = _views(cam)
    photo_cams = _orbit(cam, (-20.0, -6.0, 6.0, 20.0))
    present, gone = _both_states(cams, room, with_obj)
    removal = detect_changes(with_obj, list(zip(cams, gone, strict=True)), consistent,
                             baseline_photos=_photos(with_obj, photo_cams))  # fmt: skip
    addition = detect_changes(room, list(zip(cams, present, strict=True)), consistent,
                              baseline_photos=_photos(room, photo_cams))  # fmt: skip
    for result, kind in ((removal, "removal"), (addition, "addition")):
        assert result.objects and all(o.label == kind for o in result.objects), result.objects
        assert result.evidence and all(e.judged_share > 0.3 for e in result.evidence.values())
        # The object itself is not explained; a fragment of a few pixels at its edge may be.
        real = [e for e in result.evidence.values() if e.pixels >= 100]
        assert real and all(e.explained_share < 0.5 for e in real), result.evidence


@pytest.mark.parametrize("depths", [1, 6])
def test_a_cube_the_baseline_renders_as_a_ghost_is_explained_by_the_depth_sweep_only(depths: int) -> None:
    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    ghost = replace(obj, opacity_logits=torch.full_like(obj.opacity_logits, -4.0))  # 2% opaque splats
    model = GaussianModel.cat([room, ghost])
    cams = _views(cam)
    photos = _photos(scene, _orbit(cam, (-30.0, -18.0, 18.0, 30.0)))
    same, _ = _both_states(cams, room, scene)
    cfg = DetectConfig(consistency=ConsistencyConfig(enabled=True, depths=depths))
    found = detect_changes(model, list(zip(cams, same, strict=True)), cfg, baseline_photos=photos)
    big = [e for e in found.evidence.values() if e.pixels > 1000]
    assert big, found.evidence
    if depths == 1:  # the wall behind the ghost is what the photos are looked up at: not the cube
        assert found.objects and all(e.explained_share < 0.5 for e in big), found.evidence
    else:
        assert all(e.explained_share > 0.5 for e in big), found.evidence
        assert sum(int(v.change.sum()) for v in found.views) < 0.1 * sum(e.pixels for e in big)
