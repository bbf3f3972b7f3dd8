"""Removal regions filled in 3D (`detect/fill.py`): a turned box's slivers grow to the whole box."""

import math

import torch

from scar3d_core.detect.fill import (
    RemovalFillConfig,
    fill_removal,
    fill_removal_reference,
    up_direction,
    upright_frame,
)
from scar3d_core.scene.camera import Camera, look_at


def _room(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Centres of a floor (z = 0, 4 x 4), a box standing on it (0.6 x 0.4 x 0.5, turned 30
    degrees about z) and a wall behind it; the indices of the box's and of its corner slivers'."""
    g = torch.Generator().manual_seed(seed)
    floor = torch.cat([torch.rand(800, 2, generator=g) * 4 - 2, torch.zeros(800, 1)], 1)
    size = torch.tensor([0.6, 0.4, 0.5])
    local = (torch.rand(400, 3, generator=g) - 0.5) * size + torch.tensor([0, 0, 0.25])
    turn = math.radians(30)
    rot = torch.tensor([[math.cos(turn), -math.sin(turn), 0], [math.sin(turn), math.cos(turn), 0], [0, 0, 1]])
    box = local @ rot.T
    wall = torch.cat([torch.rand(300, 1, generator=g) * 4 - 2, torch.full((300, 1), 1.5),
                      torch.rand(300, 1, generator=g) * 2], 1)  # fmt: skip
    means = torch.cat([floor, box, wall]).double()
    box_ids = torch.arange(800, 1200)
    corners = box_ids[(local[:, 0].abs() > 0.22)]  # the two ends the turn moves most
    return means, box_ids, corners


def test_up_direction_is_the_cameras_mean_up() -> None:
    cams = [Camera(64, 48, 50, 50, 32, 24, look_at(torch.tensor([x, -3.0, 1.5]), torch.zeros(3),
                                                      torch.tensor([0, 0, 1.0])), f"c{i}")
            for i, x in enumerate((-1.0, 0.0, 1.0))]  # fmt: skip
    up = up_direction(cams)
    assert float(up @ torch.tensor([0, 0, 1.0], dtype=torch.float64)) > 0.9
    assert math.isclose(float(up.norm()), 1.0, rel_tol=1e-9)


def test_upright_frame_is_orthonormal_with_up_last() -> None:
    means, box, _ = _room()
    up = torch.tensor([0, 0, 1.0], dtype=torch.float64)
    frame = upright_frame(means[box], up)
    assert torch.allclose(frame @ frame.T, torch.eye(3, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(frame[2], up)
    # the major horizontal axis follows the turned box's long side (30 degrees off x)
    assert abs(float(frame[0, 0])) > 0.8 and abs(float(frame[0, 1])) > 0.4


def test_a_turned_boxs_slivers_fill_to_the_whole_box_not_its_floor_or_wall() -> None:
    means, box, corners = _room()
    up = torch.tensor([0, 0, 1.0], dtype=torch.float64)
    filled = fill_removal(means, corners, up, RemovalFillConfig(enabled=True))
    got = set(filled.tolist())
    assert set(corners.tolist()) <= got
    inside = len(got & set(box.tolist()))
    assert inside >= 0.8 * len(box) > len(corners)
    assert not got & set(range(800))  # the floor it stands on
    assert not got & set(range(1200, 1500))  # the wall behind it
    assert torch.equal(filled, fill_removal_reference(means, corners, up, RemovalFillConfig(enabled=True)))


def test_a_box_that_would_swallow_too_much_is_left_alone() -> None:
    means, _, _ = _room()
    up = torch.tensor([0, 0, 1.0], dtype=torch.float64)
    # a few Gaussians spread over the wall: their box is the wall, hundreds more than they are
    spread = torch.tensor([1200, 1250, 1299, 1210, 1280, 1230, 1270, 1220, 1260, 1240, 1290, 1205])
    cfg = RemovalFillConfig(enabled=True, base_fraction=0.0)
    assert torch.equal(fill_removal(means, spread, up, cfg), spread)
    assert torch.equal(fill_removal(means, spread[:5], up, cfg), spread[:5])  # under min_kept
    assert torch.equal(fill_removal_reference(means, spread, up, cfg), spread)


def test_only_removal_regions_are_filled_and_their_ids_returned() -> None:
    from scar3d_core.detect.detect import DetectConfig, _fill_removals
    from scar3d_core.detect.regions import ADDITION, REMOVAL, Region
    from scar3d_core.scene.gaussians import GaussianModel

    means, _, corners = _room()
    n = len(means)
    quats = torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1)
    scales, sh = torch.full((n, 3), -4.0), torch.zeros(n, 1, 3)
    model = GaussianModel(means.float(), quats, scales, torch.zeros(n), sh)
    cams = [Camera(64, 48, 50, 50, 32, 24, look_at(torch.tensor([0.0, -3.0, 1.5]), torch.zeros(3),
                                                      torch.tensor([0, 0, 1.0])), "c")]  # fmt: skip
    removal = Region(4, REMOVAL, corners.clone(), corners.clone(), 1.0, [0.0] * 3, [0.0] * 3)
    addition = Region(5, ADDITION, corners.clone(), corners.clone(), 0.1, [0.0] * 3, [0.0] * 3)
    cfg = DetectConfig(fill_removals=RemovalFillConfig(enabled=True))
    assert _fill_removals(model, [removal, addition], cams, cfg) == {4}
    assert len(removal.kept) > 2 * len(corners) and set(corners.tolist()) <= set(removal.members.tolist())
    assert torch.equal(addition.kept, corners)
