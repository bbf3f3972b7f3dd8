"""Parts of localization that need no baseline: intrinsics, image checks, prior ranking."""

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image

from scar3d_core.render import rasterize
from scar3d_core.scene.camera import Camera, look_at
from scar3d_core.scene.random_scene import default_camera, surface_scene
from scar3d_core.sfm.align import nearest_views
from scar3d_core.sfm.localize import _Failed, _intrinsics, sharpness


class _Ctx:
    def __init__(self, ref: Camera) -> None:
        self.reference = ref


REF = Camera(320, 240, 250.0, 250.0, 160.0, 120.0, torch.eye(4, dtype=torch.float64), "ref")


def test_intrinsics_from_exif_given_or_the_baseline(tmp_path: Path) -> None:
    exif = Image.Exif()
    exif[0xA405] = 28  # FocalLengthIn35mmFilm
    path = tmp_path / "photo.jpg"
    Image.fromarray(np.zeros((300, 400, 3), np.uint8)).save(path, exif=exif)
    cam, source = _intrinsics("photo.jpg", path, 400, 300, _Ctx(REF), {})  # type: ignore[arg-type]
    assert source == "exif" and cam.fx == pytest.approx(28 / 36 * 400) and (cam.cx, cam.cy) == (200.0, 150.0)
    cam, source = _intrinsics("p.png", torch.zeros(1), 640, 480, _Ctx(REF), {})  # type: ignore[arg-type]
    assert source == "baseline" and cam.fx == 500.0 and cam.cx == 320.0  # the baseline camera, scaled
    cam, source = _intrinsics("p.png", torch.zeros(1), 640, 480, _Ctx(REF), {"p.png": (1.0, 2.0, 3.0, 4.0)})  # type: ignore[arg-type]
    assert source == "given" and (cam.fx, cam.fy, cam.cx, cam.cy) == (1.0, 2.0, 3.0, 4.0)
    with pytest.raises(_Failed, match="aspect ratio"):
        _intrinsics("p.png", torch.zeros(1), 640, 360, _Ctx(REF), {})  # type: ignore[arg-type]


def test_detail_ratio_flags_blur_but_not_low_contrast() -> None:
    cam = default_camera(320, 240)
    with torch.no_grad():
        image = rasterize(surface_scene(20000, cam, seed=4), cam).color.clamp(0, 1)
    blurred = F.avg_pool2d(image.permute(2, 0, 1)[None], 5, stride=1, padding=2)[0].permute(1, 2, 0)
    dull = image * 0.2 + 0.4  # a low-contrast (e.g. dim, textureless) but sharp photo
    assert sharpness(blurred) < 0.35 * sharpness(image)
    assert sharpness(dull) == pytest.approx(sharpness(image), rel=1e-6)


def test_priors_rank_the_nearest_baseline_views_first() -> None:
    target = torch.zeros(3, dtype=torch.float64)
    eyes = [[3.0, 0.0, 1.0], [0.0, 3.0, 1.0], [-3.0, 0.0, 1.0]]
    cams = [REF.with_pose(look_at(torch.tensor(e, dtype=torch.float64), target)) for e in eyes]
    prior = look_at(torch.tensor([0.2, 2.8, 1.0], dtype=torch.float64), target)
    assert nearest_views(prior, cams, 6.0)[0] == 1
