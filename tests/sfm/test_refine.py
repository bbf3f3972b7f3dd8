import math

import numpy as np
import pytest
import torch

from scar3d_core.render import rasterize
from scar3d_core.scene.random_scene import default_camera, surface_scene
from scar3d_core.sfm.align import centre_displacement_px, relative_rotation_deg
from scar3d_core.sfm.refine import RefineConfig, refine_pose, se3_exp, se3_exp_torch


@pytest.fixture(scope="module")
def scene():  # type: ignore[no-untyped-def]
    cam = default_camera(160, 120)
    model = surface_scene(12000, cam, seed=3)
    with torch.no_grad():
        photo = rasterize(model, cam).color.clamp(0, 1).float()
    return model, cam, photo


def _perturbed(cam, seed: int, rot_deg: float = 0.5, trans: float = 0.01):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    xi = np.concatenate([rng.normal(0, trans, 3), rng.normal(0, math.radians(rot_deg), 3)])
    return cam.with_pose(torch.from_numpy(se3_exp(xi) @ cam.cam_from_world.double().numpy()))


def _errors(model, est, truth) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    points = model.means.double().numpy()
    return relative_rotation_deg(est, truth), centre_displacement_px(est, truth, points)


def _changed(photo: torch.Tensor) -> torch.Tensor:
    """A third of the image replaced (an object appeared) and the lighting changed."""
    out = photo.clone()
    out[20:100, 20:90] = torch.tensor([0.9, 0.2, 0.1])
    return (out * torch.tensor([0.8, 0.85, 0.9]) + 0.05).clamp(0, 1)


def test_se3_exp_agrees_with_its_torch_twin_and_is_a_rotation() -> None:
    xi = np.array([0.0, 0.0, 0.0, 0.3, -0.2, 0.5])
    a = se3_exp(xi)
    b = se3_exp_torch(torch.from_numpy(xi)).numpy()
    assert np.allclose(a[:3, :3], b[:3, :3], atol=1e-12)
    assert np.allclose(a[:3, :3] @ a[:3, :3].T, np.eye(3), atol=1e-12)
    angle = np.degrees(np.arccos((np.trace(a[:3, :3]) - 1) / 2))
    assert math.isclose(angle, np.degrees(np.linalg.norm(xi[3:])))


@pytest.mark.parametrize("seed", [0, 1])
def test_direct_refinement_recovers_a_perturbed_pose(scene, seed: int) -> None:  # type: ignore[no-untyped-def]
    model, cam, photo = scene
    start = _perturbed(cam, seed)
    rot0, px0 = _errors(model, start, cam)
    result = refine_pose(model, start, photo)
    rot, px = _errors(model, cam.with_pose(result.cam_from_world), cam)
    assert px0 > 1.0 and result.accepted
    assert rot < 0.01 and px < 0.02, (rot0, px0, rot, px)


def test_changed_regions_and_lighting_are_outliers(scene) -> None:  # type: ignore[no-untyped-def]
    model, cam, photo = scene
    start = _perturbed(cam, 2)
    _, px0 = _errors(model, start, cam)
    result = refine_pose(model, start, _changed(photo))
    rot, px = _errors(model, cam.with_pose(result.cam_from_world), cam)
    # From 1.6 deg / 5.8 px off to a fraction of a pixel; the small remaining rotation is traded
    # against translation (a narrow view of a box room constrains the image motion, not the two
    # separately). Where it stops depends on the CPU's float rounding: under 0.1 px on the Intel Xeon of
    # earlier runs, 0.18 px on an AMD EPYC (other start poses there: 0.16-0.33 px).
    assert result.accepted and rot < 0.2 and px < 0.3 and px < 0.1 * px0, (rot, px, px0)


def test_a_good_pose_is_not_made_worse_by_a_change(scene) -> None:  # type: ignore[no-untyped-def]
    model, cam, photo = scene
    result = refine_pose(model, cam, _changed(photo))
    rot, px = _errors(model, cam.with_pose(result.cam_from_world), cam)
    assert rot < 0.05 and px < 0.05, (rot, px)


def test_a_photo_of_another_scene_keeps_the_initial_pose(scene) -> None:  # type: ignore[no-untyped-def]
    model, cam, _ = scene
    other = surface_scene(12000, cam, seed=11)
    with torch.no_grad():
        photo = rasterize(other, cam).color.clamp(0, 1).float().flip(1)
    start = _perturbed(cam, 3)
    result = refine_pose(model, start, photo, RefineConfig(max_rotation_deg=0.3))
    if not result.accepted:
        assert torch.equal(result.cam_from_world, start.cam_from_world.double()) and result.reason
    else:  # it may lower the cost a little by chance, but only within the allowed motion
        assert result.rotation_change_deg <= 0.3


def test_rasterizer_reference_agrees_with_the_direct_method(scene) -> None:  # type: ignore[no-untyped-def]
    model, cam, photo = scene
    start = _perturbed(cam, 4, rot_deg=0.3, trans=0.005)
    small = RefineConfig(levels=(0.5, 1.0))
    fast = refine_pose(model, start, photo, small)
    reference = RefineConfig(method="rasterizer", levels=(0.5, 1.0), iterations=15)
    slow = refine_pose(model, start, photo, reference)
    _, px_fast = _errors(model, cam.with_pose(fast.cam_from_world), cam)
    _, px_slow = _errors(model, cam.with_pose(slow.cam_from_world), cam)
    _, px0 = _errors(model, start, cam)
    assert fast.accepted and slow.accepted
    assert px_slow < 0.5 * px0 and px_fast < 0.05, (px0, px_fast, px_slow)
    assert (
        centre_displacement_px(
            cam.with_pose(fast.cam_from_world),
            cam.with_pose(slow.cam_from_world),
            model.means.double().numpy(),
        )
        < 0.5 * px0
    )


def test_bad_arguments_are_errors(scene) -> None:  # type: ignore[no-untyped-def]
    model, cam, photo = scene
    with pytest.raises(ValueError, match="unknown refinement method"):
        refine_pose(model, cam, photo, RefineConfig(method="magic"))
    with pytest.raises(ValueError, match="photo is"):
        refine_pose(model, cam, photo[:10])
