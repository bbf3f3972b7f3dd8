"""Change masks only where the baseline's photos saw the surface (detect/reference.py, support)."""

from dataclasses import replace

import torch

from scar3d_core.detect import DetectConfig, detect_changes
from scar3d_core.detect.reference import (
    BaselinePhotos,
    ReferenceConfig,
    SupportConfig,
    SupportCounter,
    backproject,
    seen_by,
    surface_depth,
    warp,
)
from scar3d_core.render import rasterize
from scar3d_core.scene.camera import look_at
from scar3d_core.scene.gaussians import GaussianModel
from tests.detect.test_detect import _scene_with_object, _views
from tests.detect.test_residual import _removal


def test_seen_by_is_the_occlusion_test_of_warp() -> None:
    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    post, neighbour = _views(cam, 4)[0], _views(cam, 4)[3]
    with torch.no_grad():
        here, there = rasterize(scene, post), rasterize(scene, neighbour)
    cfg = ReferenceConfig()
    depth, seen_depth = surface_depth(here).double(), surface_depth(there).double()
    valid = (here.alpha >= cfg.min_alpha) & (depth > 0)
    points = backproject(post, depth)
    _, ok = warp(points, valid, neighbour, there.color, seen_depth, there.alpha, cfg)
    seen = seen_by(points, valid, neighbour, seen_depth, there.alpha, cfg)
    assert int(ok.sum()) > 0.3 * ok.numel() and int((~ok).sum()) > 0, "both outcomes occur"
    # The two read the neighbour's pixel through different lookups (grid_sample's nearest, floor),
    # which may differ only where a projection lies on a pixel's edge.
    assert float((seen == ok).double().mean()) > 0.995


def test_support_counts_the_photos_that_see_each_pixel_s_surface() -> None:
    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    post = _views(cam, 4)[1]
    # Two copies of the post camera see every opaque pixel of it; a camera turned far away sees none.
    target = (post.world_from_cam.double() @ torch.tensor([0.0, 0.0, -3.0, 1.0], dtype=torch.float64))[:3]
    away = replace(
        post,
        name="away.png",
        cam_from_world=look_at(post.center.double(), target, -post.rotation[1].double()),
    )
    copies = [replace(post, name=f"copy{k}.png") for k in range(2)]
    photos = BaselinePhotos.from_pairs([(c, torch.zeros(c.height, c.width, 3)) for c in [*copies, away]])
    with torch.no_grad():
        out = rasterize(scene, post)
    depth = surface_depth(out).double()
    counter = SupportCounter(scene, photos, ReferenceConfig(), SupportConfig(views=3))
    counts = counter.counts(post, depth, out.alpha)
    opaque = (out.alpha >= ReferenceConfig().min_alpha) & (depth > 0)
    assert bool(opaque.any()) and bool((counts[opaque] == 2).all())
    assert bool((counts[~opaque] == 0).all())
    # Only one copy: below `min_views` 2 nowhere supported; with `min_views` 1 everywhere opaque.
    one = BaselinePhotos.from_pairs([(copies[0], torch.zeros(post.height, post.width, 3))])
    assert not bool(SupportCounter(scene, one, ReferenceConfig(), SupportConfig(grow_px=0)).supported(
        post, depth, out.alpha).any())  # fmt: skip
    lenient = SupportCounter(scene, one, ReferenceConfig(), SupportConfig(min_views=1, grow_px=0))
    assert torch.equal(lenient.supported(post, depth, out.alpha), opaque)


def test_a_change_where_no_baseline_photo_saw_the_scene_is_dropped() -> None:
    """The cube is removed. Baseline photos that see it: found. Baseline photos that look elsewhere
    (the post views turned around): M has no support anywhere, nothing is found; with the support
    test off (the default) it is found again."""
    scene, _, cams, removed, unchanged = _removal()
    views = list(zip(cams, removed, strict=True))
    seeing = BaselinePhotos.from_pairs(list(zip(cams, unchanged, strict=True)))
    turned = []
    for c in cams:
        behind = (c.world_from_cam.double() @ torch.tensor([0.0, 0.0, -3.0, 1.0], dtype=torch.float64))[:3]
        turned.append(replace(c, cam_from_world=look_at(c.center.double(), behind, -c.rotation[1].double())))
    elsewhere = BaselinePhotos.from_pairs([(c, torch.zeros(c.height, c.width, 3)) for c in turned])
    cfg = replace(DetectConfig(), support=SupportConfig(enabled=True))
    assert {o.label for o in detect_changes(scene, views, cfg, baseline_photos=seeing).objects} == {"removal"}
    unseen = detect_changes(scene, views, cfg, baseline_photos=elsewhere)
    assert not unseen.objects and all(not bool(v.change.any()) for v in unseen.views)
    assert "support" in unseen.seconds
    assert detect_changes(scene, views, DetectConfig(), baseline_photos=elsewhere).objects  # off by default
