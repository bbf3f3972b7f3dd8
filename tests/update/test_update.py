"""The local scene update on the toy scene of the detection tests: a cube removed, a cube added."""

import torch

from scar3d_core.eval.metrics import psnr
from scar3d_core.render import rasterize, render_values
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.update import UpdateConfig, UpdateView, update_scene
from tests.detect.test_detect import _scene_with_object, _views

FAST = UpdateConfig(iterations=120)


def _object_masks(with_obj: GaussianModel, n_room: int, cams):  # type: ignore[no-untyped-def]
    values = torch.zeros(len(with_obj), 1)
    values[n_room:] = 1.0
    return [render_values(with_obj, c, values)[0][..., 0] > 0.5 for c in cams]


def removal_case():  # type: ignore[no-untyped-def]
    """The toy room with its cube, photographed without it: (room, cube, room + cube, cameras,
    photos [H, W, 3], the cube's masks [H, W] bool)."""
    cam, room, obj = _scene_with_object()
    with_obj = GaussianModel.cat([room, obj])
    cams = _views(cam)
    with torch.no_grad():
        photos = [rasterize(room, c).color.clamp(0, 1).float() for c in cams]
    return room, obj, with_obj, cams, photos, _object_masks(with_obj, len(room), cams)


def test_a_removal_deletes_the_object_and_keeps_the_rest_bit_for_bit() -> None:
    room, obj, with_obj, cams, photos, masks = removal_case()
    views = [UpdateView(c, p, torch.zeros_like(m), m) for c, p, m in zip(cams, photos, masks, strict=True)]
    removed = torch.arange(len(room), len(with_obj))
    out = update_scene(with_obj, views, removed, FAST)
    assert out.removed == len(obj)
    for name, value in out.model.parameters().items():  # the room comes first, untouched
        assert torch.equal(value[: len(room)], room.parameters()[name]), name
    with torch.no_grad():
        after = [rasterize(out.model, c).color.clamp(0, 1) for c in cams]
        before = [rasterize(with_obj, c).color.clamp(0, 1) for c in cams]
    for a, b, p, m in zip(after, before, photos, masks, strict=True):
        assert psnr(a, p, m) > psnr(b, p, m) + 5.0


def addition_case():  # type: ignore[no-untyped-def]
    """The toy room without its cube, photographed with it: (room, cameras, photos [H, W, 3], the
    cube's masks [H, W] bool, the post views with those masks as additions)."""
    cam, room, obj = _scene_with_object()
    with_obj = GaussianModel.cat([room, obj])
    cams = _views(cam)
    with torch.no_grad():
        photos = [rasterize(with_obj, c).color.clamp(0, 1).float() for c in cams]
    masks = _object_masks(with_obj, len(room), cams)
    views = [UpdateView(c, p, m, torch.zeros_like(m)) for c, p, m in zip(cams, photos, masks, strict=True)]
    return room, cams, photos, masks, views


def test_an_addition_is_fitted_inside_its_masks_only() -> None:
    room, cams, photos, masks, views = addition_case()
    out = update_scene(room, views, torch.zeros(0, dtype=torch.int64), FAST)
    assert out.removed == 0 and 0 < out.added <= out.seeded
    for name, value in out.model.parameters().items():
        assert torch.equal(value[: len(room)], room.parameters()[name]), name
    with torch.no_grad():
        after = [rasterize(out.model, c).color.clamp(0, 1) for c in cams]
        before = [rasterize(room, c).color.clamp(0, 1) for c in cams]
    for a, b, p, m in zip(after, before, photos, masks, strict=True):
        assert psnr(a, p, m) > psnr(b, p, m) + 3.0
        outside = ~torch.nn.functional.max_pool2d(m[None, None].float(), 9, 1, 4)[0, 0].bool()
        assert psnr(a, b, outside) > 35.0  # the rest of the view is (nearly) the baseline's


def test_no_change_returns_the_baseline() -> None:
    cam, room, _ = _scene_with_object()
    cams = _views(cam, 2)
    empty = torch.zeros(cam.height, cam.width, dtype=torch.bool)
    views = [UpdateView(c, torch.zeros(c.height, c.width, 3), empty, empty) for c in cams]
    out = update_scene(room, views, torch.zeros(0, dtype=torch.int64), FAST)
    assert out.added == 0 and out.removed == 0 and len(out.model) == len(room)
    assert torch.equal(out.model.means, room.means)


def test_finetune_fits_the_photos_it_is_given() -> None:
    from scar3d_core.update.compare import FinetuneConfig, finetune

    cam, room, obj = _scene_with_object()
    cams = _views(cam, 2)
    with torch.no_grad():
        photos = [rasterize(GaussianModel.cat([room, obj]), c).color.clamp(0, 1).float() for c in cams]
        before = [psnr(rasterize(room, c).color.clamp(0, 1), p) for c, p in zip(cams, photos, strict=True)]
    tuned = finetune(room, cams, photos, FinetuneConfig(iterations=60))
    with torch.no_grad():
        after = [psnr(rasterize(tuned, c).color.clamp(0, 1), p) for c, p in zip(cams, photos, strict=True)]
    assert all(a > b + 1.0 for a, b in zip(after, before, strict=True)), (before, after)
    assert not torch.equal(tuned.means, room.means)


def test_densification_adds_new_gaussians_inside_the_change_only() -> None:
    """Sparse seeds (one per 6 pixels) densified during the fit: more Gaussians are fitted, every
    one descends from a seed, the baseline stays bit for bit, and the masks are fitted at least as
    well as without densification."""
    from dataclasses import replace

    from scar3d_core.update.scene_update import DensifyConfig

    room, cams, photos, masks, views = addition_case()
    sparse = replace(FAST, seed_stride=6, seed_scale=0.5)
    grow = replace(sparse, densify=DensifyConfig(every=20, start=20, until=100, grad_threshold=1e-5))
    plain = update_scene(room, views, torch.zeros(0, dtype=torch.int64), sparse)
    dense = update_scene(room, views, torch.zeros(0, dtype=torch.int64), grow)
    assert dense.seeded > plain.seeded  # `seeded` counts the fitted Gaussians before selection
    for name, value in dense.model.parameters().items():
        assert torch.equal(value[: len(room)], room.parameters()[name]), name
    with torch.no_grad():
        fit_plain = [rasterize(plain.model, c).color.clamp(0, 1) for c in cams]
        fit_dense = [rasterize(dense.model, c).color.clamp(0, 1) for c in cams]
    pairs = zip(fit_dense, fit_plain, photos, masks, strict=True)
    gain = [psnr(d, p, m) - psnr(a, p, m) for d, a, p, m in pairs]
    assert sum(gain) / len(gain) > -0.5, gain


def test_fill_seeds_go_where_the_removed_object_hid_the_surface() -> None:
    """`fill_depth_tolerance`: seeds on a removal's pixels lie on the surface the baseline renders
    behind the removed object, not on one plane facing the camera at the surrounding depth."""
    from dataclasses import replace

    from scar3d_core.detect.reference import surface_depth
    from scar3d_core.update.scene_update import _seed

    room, _, _, cams, photos, masks = removal_case()
    cam = cams[0]  # 12 degrees off the wall's normal: the wall's depth varies across the mask
    view = UpdateView(cam, photos[0], torch.zeros_like(masks[0]), masks[0])
    with torch.no_grad():
        wall = surface_depth(rasterize(room, cam)).double()

    def off_the_wall(tolerance: float) -> float:
        seeds, fills = _seed(room, [view], replace(FAST, fill_depth_tolerance=tolerance))
        assert len(seeds) > 20 and bool(fills.all())
        uv, z = cam.project(seeds.means.double())
        u, v = uv[:, 0].long().clamp(0, cam.width - 1), uv[:, 1].long().clamp(0, cam.height - 1)
        return float(((z - wall[v, u]).abs() / wall[v, u]).max())

    assert off_the_wall(FAST.fill_depth_tolerance) < 1e-3  # each seed at the depth rendered at its pixel
    assert off_the_wall(0.0) > 0.01  # off: one depth for the whole component


def test_addition_seeds_no_other_view_agrees_with_are_dropped() -> None:
    """`min_seed_views`: a blob masked as an addition in one view only (no other view's mask holds
    its points at any depth) gets no seeds at 2; the cube, masked in all four views, keeps its own."""
    from dataclasses import replace

    from scar3d_core.update.scene_update import _seed

    room, cams, photos, masks, views = addition_case()
    blob = torch.zeros_like(masks[0])
    blob[4:20, 4:20] = True  # a corner of the first view, far from the cube
    assert not bool((blob & masks[0]).any())
    views[0] = replace(views[0], addition=masks[0] | blob)

    def seeds_in(cfg: UpdateConfig) -> tuple[int, int]:
        seeds, fills = _seed(room, views, cfg)
        assert not bool(fills.any())  # additions only
        uv, z = cams[0].project(seeds.means.double())
        u, v = uv[:, 0].floor().long(), uv[:, 1].floor().long()
        inside = (z > 0) & (u >= 0) & (u < cams[0].width) & (v >= 0) & (v < cams[0].height)
        on_blob = torch.zeros_like(inside)
        on_blob[inside] = blob[v[inside], u[inside]]
        on_cube = torch.zeros_like(inside)
        on_cube[inside] = masks[0][v[inside], u[inside]]
        return int(on_blob.sum()), int(on_cube.sum())

    blob_all, cube_all = seeds_in(replace(FAST, min_seed_views=0))
    blob_agreed, cube_agreed = seeds_in(FAST)
    assert FAST.min_seed_views == 2 and blob_all >= 16  # off: a seed every 2 px on the 16 x 16 blob
    assert blob_agreed == 0
    assert cube_agreed >= 0.8 * cube_all > 0, (cube_agreed, cube_all)
    views[:] = views[:2]  # two views: the other one agreeing is enough
    blob_two, cube_two = seeds_in(FAST)
    cube_two_all = seeds_in(replace(FAST, min_seed_views=0))[1]
    assert blob_two == 0 and cube_two >= 0.8 * cube_two_all > 0, (blob_two, cube_two, cube_two_all)
