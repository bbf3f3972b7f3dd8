"""A re-fit's stale regions (train/refit.py) and the masked loss they use."""

import torch

from scar3d_core.eval import psnr
from scar3d_core.render import rasterize
from scar3d_core.scene import Camera, look_at
from scar3d_core.train import train_baseline
from scar3d_core.train.baseline import image_loss
from scar3d_core.train.refit import Change, box_rectangle, current_masks
from tests.train.test_baseline import SMALL, _views


def _camera() -> Camera:
    pose = look_at(torch.tensor([0.0, -5.0, 0.0]), torch.zeros(3))
    return Camera(100, 80, 100.0, 100.0, 50.0, 40.0, pose, "c")


def test_a_box_covers_its_projection_and_nothing_behind_the_camera() -> None:
    cam = _camera()
    lo, hi = torch.tensor([-0.5, -0.5, -0.5]), torch.tensor([0.5, 0.5, 0.5])
    rect = box_rectangle(cam, lo, hi)
    assert rect is not None
    x0, y0, x1, y1 = rect
    # The nearest face (at depth 4.5) spans +-0.5 * 100 / 4.5 = 11.1 px around the centre.
    assert (x0, x1) == (50 - 12, 50 + 12) and (y0, y1) == (40 - 12, 40 + 12), rect
    for point in torch.cartesian_prod(*[torch.linspace(-0.5, 0.5, 5)] * 3):
        uv, _ = cam.project(point[None].double())
        assert x0 <= float(uv[0, 0]) <= x1 and y0 <= float(uv[0, 1]) <= y1
    behind = torch.tensor([0.0, -8.0, 0.0])
    assert box_rectangle(cam, behind - 0.5, behind + 0.5) is None
    aside = torch.tensor([40.0, 0.0, 0.0])  # in front, far off to the side: off the image
    assert box_rectangle(cam, aside - 0.5, aside + 0.5) is None


def test_only_later_changes_make_a_photo_stale() -> None:
    cam = _camera()
    change = Change(3, (-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))
    old, same, newer = current_masks([cam, cam, cam], [0, 3, 4], [change], margin=0.0)
    assert not bool(old[40, 50]) and bool(old[0, 0]) and float(old.float().mean()) < 1.0
    assert bool(same.all()) and bool(newer.all())
    grown = current_masks([cam], [0], [change], margin=0.5)[0]
    assert int((~grown).sum()) > int((~old).sum())


def test_the_masked_loss_ignores_left_out_pixels() -> None:
    gen = torch.Generator().manual_seed(0)
    image = torch.rand(30, 40, 3, generator=gen)
    target = image.clone()
    target[10:20, 15:25] = 1.0
    keep = torch.ones(30, 40, dtype=torch.bool)
    keep[5:25, 10:30] = False  # the changed square and the SSIM window around it
    assert float(image_loss(image, target, 0.2, keep)) < 1e-6
    assert float(image_loss(image, target, 0.2)) > 0.01
    assert float(image_loss(image, target, 0.2, torch.zeros_like(keep))) == 0.0


def test_training_with_masks_does_not_fit_the_stale_pixels() -> None:
    """One view's photo has a stale square (an object since removed); left out of the loss, the
    re-fit renders the current scene there (seen by the other views) instead."""
    cams, images, pts, cols = _views()
    stale = [im.clone() for im in images]
    stale[1][8:24, 14:34] = torch.tensor([1.0, 0.0, 1.0])
    keep = torch.ones(36, 48, dtype=torch.bool)
    keep[6:26, 12:36] = False
    plain = train_baseline(cams, stale, pts, cols, SMALL)
    masked = train_baseline(cams, stale, pts, cols, SMALL, masks=[None, keep, None])
    with torch.no_grad():
        region = ~keep
        p_plain = psnr(rasterize(plain.model, cams[1]).color.clamp(0, 1), images[1], region)
        p_masked = psnr(rasterize(masked.model, cams[1]).color.clamp(0, 1), images[1], region)
    assert p_masked > p_plain + 3.0, (p_plain, p_masked)
