"""The update evaluation's second batch reads the photos the next version carries."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import torch

from scar3d_core.detect.reference import BaselinePhotos
from scar3d_core.eval.update_eval import FOLDED_PREFIX, photos_after_update
from scar3d_core.scene.imageio import save_image
from scar3d_core.scene.random_scene import default_camera


def test_the_next_version_carries_the_baseline_photos_and_the_batch(tmp_path: Path) -> None:
    base_cam = replace(default_camera(8, 6), name="view_0")
    # The batch's view has the name of a baseline photo.
    batch_cam = replace(default_camera(8, 6, fov_x_deg=50.0), name="view_0")
    stored = torch.full((6, 8, 3), 0.25)
    save_image(tmp_path / "view_0.png", stored)
    bundle = SimpleNamespace(cameras=[base_cam], image_path=lambda name: tmp_path / f"{name}.png")
    detection = SimpleNamespace(views=[SimpleNamespace(camera=batch_cam)])
    photo = torch.full((6, 8, 3), 0.75)
    after = photos_after_update(BaselinePhotos.of_bundle(bundle), detection, [photo])  # type: ignore[arg-type]
    assert [c.name for c in after.cameras] == ["view_0", f"{FOLDED_PREFIX}view_0"]
    folded = after.cameras[1]
    assert folded.fx == batch_cam.fx and torch.equal(folded.cam_from_world, batch_cam.cam_from_world)
    assert torch.allclose(after.photo(0), stored, atol=1 / 255)  # the baseline's photo, from its file
    assert torch.equal(after.photo(1), photo)  # the batch's, not the baseline photo of that name
