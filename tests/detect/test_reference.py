"""Warping baseline photos into a post view (detect/reference.py)."""

import pytest
import torch

from scar3d_core.detect.reference import BaselinePhotos, ReferenceConfig, backproject, reference_images
from scar3d_core.render import rasterize
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel
from tests.detect.test_detect import _scene_with_object, _views


def test_backproject_inverts_project() -> None:
    cam, _, _ = _scene_with_object()
    depth = torch.rand(cam.height, cam.width, dtype=torch.float64) * 3 + 1
    points = backproject(cam, depth)
    uv, z = cam.project(points.reshape(-1, 3))
    v, u = torch.meshgrid(torch.arange(cam.height), torch.arange(cam.width), indexing="ij")
    assert torch.allclose(z, depth.reshape(-1), atol=1e-9)
    assert torch.allclose(uv[:, 0], u.reshape(-1).double() + 0.5, atol=1e-6)
    assert torch.allclose(uv[:, 1], v.reshape(-1).double() + 0.5, atol=1e-6)


def test_a_warped_photo_predicts_the_post_view_better_than_the_raw_neighbour() -> None:
    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    post, neighbour = _views(cam, 2)
    with torch.no_grad():
        target = rasterize(scene, post)
        photo = rasterize(scene, neighbour).color.clamp(0, 1)
    photos = BaselinePhotos.from_pairs([(neighbour, photo)])
    cfg = ReferenceConfig(views=1, max_angle_deg=90.0)
    refs = reference_images(scene, post, target.depth, target.alpha, photos, cfg)
    assert len(refs) == 1
    warped, ok = refs[0]
    truth = target.color.clamp(0, 1)
    assert float(ok.double().mean()) > 0.5, "most of the post view is seen unoccluded from the neighbour"
    warped_error = float((warped - truth).abs().mean(-1)[ok].mean())
    raw_error = float((photo - truth).abs().mean(-1)[ok].mean())
    assert warped_error < 0.5 * raw_error, (warped_error, raw_error)


def test_the_render_cache_renders_each_baseline_photo_once_and_changes_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import scar3d_core.detect.reference as reference

    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    views = _views(cam, 4)
    posts, neighbours = views[:2], views[2:]
    with torch.no_grad():
        photos = BaselinePhotos.from_pairs([(n, rasterize(scene, n).color.clamp(0, 1)) for n in neighbours])
        targets = [rasterize(scene, p) for p in posts]
    cfg = ReferenceConfig(views=2, max_angle_deg=90.0)
    calls: list[str] = []

    def counted(model: GaussianModel, camera: Camera, **kwargs: object) -> object:
        calls.append(camera.name)
        return rasterize(model, camera, **kwargs)

    monkeypatch.setattr(reference, "rasterize", counted)
    pairs = list(zip(posts, targets, strict=True))
    plain = [reference_images(scene, p, t.depth, t.alpha, photos, cfg) for p, t in pairs]
    assert len(calls) == 4  # each post view renders both photos
    calls.clear()
    cache: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    cached = [reference_images(scene, p, t.depth, t.alpha, photos, cfg, renders=cache) for p, t in pairs]
    assert len(calls) == 2 and sorted(cache) == [0, 1]
    for a, b in zip(plain, cached, strict=True):
        assert len(a) == len(b) == 2
        for (wa, oka), (wb, okb) in zip(a, b, strict=True):
            assert torch.equal(wa, wb) and torch.equal(oka, okb)


def test_background_hidden_from_the_neighbour_is_not_trusted() -> None:
    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    views = _views(cam, 4)
    post, neighbour = views[0], views[3]
    with torch.no_grad():
        target = rasterize(scene, post)
        seen = rasterize(scene, neighbour)
        background = rasterize(room, neighbour)
    cfg = ReferenceConfig(views=1, max_angle_deg=90.0)
    photos = BaselinePhotos.from_pairs([(neighbour, seen.color)])
    _, ok = reference_images(scene, post, target.depth, target.alpha, photos, cfg)[0]
    # Post pixels on the room's surface as the neighbour sees it, but behind the object there.
    points = backproject(post, target.depth.double())
    uv, z = neighbour.project(points.reshape(-1, 3))
    u = uv[:, 0].long().clamp(0, cam.width - 1)
    v = uv[:, 1].long().clamp(0, cam.height - 1)
    on_room = ((z - background.depth[v, u].double()).abs() < 0.03 * z).reshape(post.height, post.width)
    hidden = on_room & (seen.depth[v, u].double() < 0.8 * z).reshape(post.height, post.width)
    hidden &= target.alpha >= cfg.min_alpha
    assert int(hidden.sum()) > 20, "the geometry must put some background behind the object"
    assert not bool(ok[hidden].any())
    assert bool(ok[on_room & ~hidden].any())


def _object_masks() -> tuple[GaussianModel, GaussianModel, list[Camera], list[torch.Tensor]]:
    """The toy room and its cube, 4 views, and the cube's masks [H, W] bool in each view."""
    from scar3d_core.render import render_values

    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    cams = _views(cam, 4)
    values = torch.zeros(len(scene), 1)
    values[len(room) :] = 1.0
    return room, scene, cams, [render_values(scene, c, values)[0][..., 0] > 0.5 for c in cams]


def test_hull_search_finds_the_object_in_front_of_the_background() -> None:
    from scar3d_core.detect.hull import HullConfig, hull_search

    room, scene, cams, masks = _object_masks()
    with torch.no_grad():
        full = rasterize(scene, cams[0])
        background = rasterize(room, cams[0])
    pick = masks[0] & (full.alpha > 0.9)
    points = backproject(cams[0], background.depth.double())[pick]  # on the wall behind the cube
    best, score, seen = hull_search(
        cams[0], points, list(zip(cams[1:], masks[1:], strict=True)), HullConfig()
    )
    z = cams[0].project(best)[1]
    # Inside every other view's mask (the visual hull of narrow views is long along the ray) and
    # well in front of the wall the search started from.
    assert float(score.median()) > 0.9 and float(seen.median()) == 3
    assert float((background.depth.double()[pick] - z).median()) > 0.3


def test_grown_masks_hold_the_rim_of_an_object_that_another_view_masked_less_of() -> None:
    """Each view's change mask holds a different part of an object: here the other views' masks
    lack a 2-pixel rim. Points on the rim of the first view's mask then fall outside them, unless
    the search grows them by HullConfig.grow_px first (as detection does)."""
    from scar3d_core.detect.components import dilate, erode
    from scar3d_core.detect.hull import HullConfig, hull_search

    room, _, cams, masks = _object_masks()
    with torch.no_grad():
        background = rasterize(room, cams[0])
    config = HullConfig()
    assert config.grow_px >= 2
    rim = masks[0] & ~erode(masks[0], 2)
    points = backproject(cams[0], background.depth.double())[rim]
    partial = [erode(m, 2) for m in masks[1:]]
    _, bare, _ = hull_search(cams[0], points, list(zip(cams[1:], partial, strict=True)), config)
    grown = [dilate(m, config.grow_px) for m in partial]
    _, score, _ = hull_search(cams[0], points, list(zip(cams[1:], grown, strict=True)), config)
    assert float(score.mean()) > float(bare.mean()) + 0.1, (float(score.mean()), float(bare.mean()))
    assert float(score.median()) > 0.9


def test_a_view_whose_baseline_hides_the_object_is_no_miss_with_occlusion() -> None:
    """The last view's mask is empty. With an occluder in front of the object there (its baseline
    depth nearer than the object), `HullConfig.occlusion` counts that view as not seeing the point,
    so the other two views make it consistent; with the wall behind the object there instead, the
    empty mask is a miss with occlusion too."""
    from scar3d_core.detect.hull import HullConfig, hull_search

    room, _, cams, masks = _object_masks()
    with torch.no_grad():
        background = [rasterize(room, c).depth.double() for c in cams]
    pick = masks[0]
    points = backproject(cams[0], background[0])[pick]
    others = list(zip(cams[1:], [*masks[1:3], torch.zeros_like(masks[3])], strict=True))
    wall = background[1:]
    occluder = [*wall[:2], torch.full_like(wall[2], 0.2)]  # a surface 0.2 in front of the last camera
    config = HullConfig(occlusion=True)
    _, plain, plain_seen = hull_search(cams[0], points, others, HullConfig(occlusion=False), occluder)
    _, hidden, hidden_seen = hull_search(cams[0], points, others, config, occluder)
    _, missed, missed_seen = hull_search(cams[0], points, others, config, wall)
    assert float(plain.median()) < 0.7 and float(plain_seen.median()) == 3
    assert float(hidden.median()) > 0.9 and float(hidden_seen.median()) == 2
    assert float(missed.median()) < 0.7 and float(missed_seen.median()) == 3


def test_with_a_prior_the_depth_pick_prefers_a_depth_that_more_views_mask() -> None:
    """Ray 0: depth 1 is seen by one other view, which masks it (1 of 1); depth 3 by four, three of
    which mask it (3 of 4). The raw share (the default) picks depth 1, where a single view's mask
    decides; with `prior_views` 1 depth 3 wins (3/5 > 1/2). Ray 1: depths 0 (2 of 2) and 4 (4 of
    4) tie on the raw share, which picks the lower (median) one; with the prior the better-seen
    depth 4 wins."""
    from scar3d_core.detect.hull import HullConfig, pick_depth

    hits = torch.tensor([[0.0, 1, 0, 3, 0], [2.0, 0, 0, 0, 4]])
    seen = torch.tensor([[4.0, 1, 4, 4, 4], [2.0, 4, 4, 4, 4]])
    assert pick_depth(hits, seen, 0.0).tolist() == [1, 0]
    assert pick_depth(hits, seen, HullConfig().prior_views).tolist() == [1, 0]  # the default: raw
    assert pick_depth(hits, seen, 1.0).tolist() == [3, 4]
