"""Removing an object redraws what its Gaussians drew around it (`update/footprint.py`).

The toy room's cube gets a halo: faint, large Gaussians centred inside it that also brighten the
wall around it, as a trained object's splats spill over its outline. The photos after the removal
show the room with the halo still on the wall (the halo was the wall's appearance); detection
removes the cube and its halo, since both are centred in it.
"""

import math
from dataclasses import replace

import torch

from scar3d_core.eval.metrics import psnr
from scar3d_core.render import rasterize, render_values
from scar3d_core.scene.camera import look_at
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.update import UpdateConfig, UpdateView, update_scene
from scar3d_core.update.footprint import FootprintConfig, anchor_cameras, footprint
from tests.detect.test_detect import _scene_with_object

FAST = UpdateConfig(iterations=80)


def _orbit(cam, angles_deg):  # type: ignore[no-untyped-def]
    """Cameras 2 m from the cube, turned about it by each angle."""
    target = (cam.world_from_cam.double() @ torch.tensor([0.0, 0.0, 2.0, 1.0], dtype=torch.float64))[:3]
    out = []
    for k, a in enumerate(angles_deg):
        angle = math.radians(a)
        offset = torch.tensor([math.sin(angle) * 2.0, 0.0, 2.0 - math.cos(angle) * 2.0], dtype=torch.float64)
        eye = (cam.world_from_cam.double() @ torch.cat([offset, torch.ones(1, dtype=torch.float64)]))[:3]
        up = -cam.rotation.double()[1]
        out.append(replace(cam, name=f"o{k}.png", cam_from_world=look_at(eye, target, up)))
    return out


def _halo_case():  # type: ignore[no-untyped-def]
    cam, room, cube = _scene_with_object()
    g = torch.Generator().manual_seed(3)
    n = 60
    centre = cube.means.mean(0)
    halo = GaussianModel(
        means=centre + (torch.rand(n, 3, generator=g) - 0.5) * 0.4,
        quats=torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1),
        log_scales=torch.full((n, 3), math.log(0.2)),
        opacity_logits=torch.full((n,), -2.5),
        sh=torch.full((n, 1, 3), 1.2),
    ).with_sh_degree(room.sh_degree)
    truth = GaussianModel.cat([room, halo])  # the room as it looks: the halo is the wall's light
    baseline = GaussianModel.cat([room, halo, cube])
    removed = torch.arange(len(room), len(baseline))
    return cam, room, cube, truth, baseline, removed


def _views(baseline, truth, n_room, cams):  # type: ignore[no-untyped-def]
    values = torch.zeros(len(baseline), 1)
    values[n_room:] = 1.0
    views = []
    for c in cams:
        mask = render_values(baseline, c, values)[0][..., 0] > 0.5
        with torch.no_grad():
            photo = rasterize(truth, c).color.clamp(0, 1).float()
        views.append(UpdateView(c, photo, torch.zeros_like(mask), mask))
    return views


def test_the_footprint_splits_the_object_from_its_ring() -> None:
    cam, room, cube, _, baseline, removed = _halo_case()
    gone = torch.zeros(len(baseline), dtype=torch.bool)
    gone[removed] = True
    f = footprint(baseline, cam, gone, FootprintConfig())
    values = torch.zeros(len(baseline), 1)
    values[len(baseline) - len(cube) :] = 1.0
    cube_px = render_values(baseline, cam, values)[0][..., 0] > 0.5
    assert not bool((f.ring & f.object).any())
    assert bool(f.object[cube_px].float().mean() > 0.9)  # the cube's pixels are the object ...
    assert int(f.ring.sum()) > int(cube_px.sum())  # ... and the halo spreads well beyond them
    assert not bool(f.ring[:4, :4].any())  # ... but not over the whole view


def test_anchor_cameras_see_the_removed_gaussians() -> None:
    cam, _, _, _, baseline, removed = _halo_case()
    eye, back, up = cam.center.double(), -cam.rotation.double()[2], -cam.rotation.double()[1]
    away = replace(cam, name="away.png", cam_from_world=look_at(eye, eye + 5 * back, up))  # behind it
    cams = [away, *_orbit(cam, [-30, 0, 30])]
    chosen = anchor_cameras(baseline, removed, cams, 2)
    assert len(chosen) == 2 and away not in chosen
    assert anchor_cameras(baseline, removed, [away], 3) == []
    assert anchor_cameras(baseline, removed, cams, 0) == []


def test_a_removal_redraws_the_ring_in_views_the_batch_did_not_see() -> None:
    cam, room, _, truth, baseline, removed = _halo_case()
    views = _views(baseline, truth, len(room) + 0, _orbit(cam, [-6, -2, 2, 6]))
    # Views the batch does not have: the anchors, and a test view between them.
    anchors = _orbit(cam, [-40, -25, 25, 40])
    test = _orbit(cam, [-32])[0]
    gone = torch.zeros(len(baseline), dtype=torch.bool)
    gone[removed] = True
    ring = footprint(baseline, test, gone, FootprintConfig()).ring
    with torch.no_grad():
        wanted = rasterize(truth, test).color.clamp(0, 1)
    scores = {}
    # The footprint on its own: fill seeds on one plane per component (the rule before
    # `fill_depth_tolerance`), with and without it; then the default, whose fill seeds lie on the
    # surface behind the removed Gaussians and redraw this ring better still.
    plane = replace(FAST, fill_depth_tolerance=0.0)
    off = replace(plane, footprint=FootprintConfig(enabled=False))
    for name, cfg in (("off", off), ("on", plane), ("default", FAST)):
        out = update_scene(baseline, views, removed, cfg, anchors=anchors)
        for key, value in out.model.parameters().items():  # the room comes first, untouched
            assert torch.equal(value[: len(room)], room.parameters()[key]), key
        with torch.no_grad():
            scores[name] = psnr(rasterize(out.model, test).color.clamp(0, 1), wanted, ring)
    assert scores["on"] > scores["off"] + 2.0, scores
    assert scores["default"] > scores["on"] + 2.0, scores
