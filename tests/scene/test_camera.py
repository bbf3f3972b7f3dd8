import math

import pytest
import torch

from scar3d_core.errors import CameraError
from scar3d_core.scene import Camera, look_at, rigid_inverse


def test_optical_axis_projects_to_principal_point() -> None:
    cam = Camera(64, 48, 50.0, 52.0, 30.5, 25.25, look_at(torch.tensor([1.0, 2.0, 3.0]), torch.zeros(3)))
    point_ahead = cam.center + 2.0 * (torch.zeros(3) - cam.center) / cam.center.norm()
    uv, z = cam.project(point_ahead[None])
    assert torch.allclose(uv[0], torch.tensor([30.5, 25.25], dtype=uv.dtype), atol=1e-9)
    assert z.item() == pytest.approx(2.0)


def test_look_at_axes_are_opencv() -> None:
    pose = look_at(torch.tensor([0.0, -2.0, 1.0]), torch.tensor([0.0, 0.0, 1.0]))
    cam = Camera.from_fov(40, 30, 90.0, pose)
    # A point above the target (world +z) appears in the upper half of the image (small v).
    uv, _ = cam.project(torch.tensor([[0.0, 0.0, 1.5], [0.5, 0.0, 1.0]], dtype=torch.float64))
    assert uv[0, 1] < cam.cy and uv[0, 0] == pytest.approx(cam.cx)
    # A point to the world's +x, seen from -y looking along +y, is on the right.
    assert uv[1, 0] > cam.cx
    assert torch.allclose(pose @ rigid_inverse(pose), torch.eye(4, dtype=torch.float64), atol=1e-12)
    assert cam.fov_x == pytest.approx(math.pi / 2)


def test_dict_round_trip_and_c2w() -> None:
    pose = look_at(torch.tensor([0.3, -1.0, 2.0]), torch.tensor([0.0, 0.5, 0.2]))
    cam = Camera(32, 24, 20.0, 21.0, 16.0, 12.0, pose, "a")
    again = Camera.from_dict(cam.to_dict())
    assert again.name == "a" and torch.allclose(again.cam_from_world, pose)
    c2w = rigid_inverse(pose)[:3].tolist()
    d = {k: v for k, v in cam.to_dict().items() if k != "cam_from_world"} | {"c2w_opencv": c2w}
    assert torch.allclose(Camera.from_dict(d).cam_from_world, pose, atol=1e-12)


def test_scaled_keeps_the_ray_through_each_pixel_corner() -> None:
    cam = Camera.from_fov(64, 48, 60.0, torch.eye(4, dtype=torch.float64))
    small = cam.scaled(32, 24)
    p = torch.tensor([[0.3, -0.2, 2.0]], dtype=torch.float64)
    assert torch.allclose(small.project(p)[0], cam.project(p)[0] / 2)


def test_bad_cameras_are_clear_errors() -> None:
    with pytest.raises(CameraError, match="focal"):
        Camera(10, 10, 0.0, 1.0, 5.0, 5.0, torch.eye(4))
    with pytest.raises(CameraError, match="missing fields"):
        Camera.from_dict({"width": 3})
    with pytest.raises(CameraError, match="cam_from_world"):
        Camera.from_dict({"width": 3, "height": 3, "fx": 1, "fy": 1, "cx": 1, "cy": 1})


def test_look_at_is_a_rotation() -> None:
    for eye, target in [([0.0, -2.0, 1.0], [0.3, 0.0, 0.2]), ([0.0, 0.0, 3.0], [0.0, 0.0, 0.0])]:
        pose = look_at(torch.tensor(eye), torch.tensor(target))
        assert torch.linalg.det(pose[:3, :3]).item() == pytest.approx(1.0)
        forward = pose[2, :3]  # camera z axis in world coordinates
        direction = torch.tensor(target, dtype=torch.float64) - torch.tensor(eye, dtype=torch.float64)
        assert torch.allclose(forward, direction / direction.norm())
