"""The update evaluation's second batch reads the photos the next version carries."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from scar3d_core.detect.reference import BaselinePhotos
from scar3d_core.eval.update_eval import FOLDED_PREFIX, photos_after_update
from scar3d_core.scene.imageio import save_image
from scar3d_core.scene.random_scene import default_camera
from tests.conftest import SyntheticSite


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


@pytest.mark.slow
def test_our_row_updates_the_changed_region_and_its_second_batch_finds_nothing(
    synthetic_site: SyntheticSite,
) -> None:
    """The whole of `evaluate_update`'s "ours" row on the shared site: its removal detected from
    the registered post photos, the scene updated, scored on views of the post-change state (the
    post views here: the site has no test views) and a second batch run against the update."""
    from scar3d_core.eval.update_eval import UpdateEvalConfig, evaluate_update, score_model
    from scar3d_core.pipeline import cameras_into_bundle_frame, detect_registered, register_batch
    from scar3d_core.update.scene_update import UpdateConfig

    site = synthetic_site
    bundle, scene = site.bundle, site.scene
    regs = register_batch(bundle, site.post_images)  # type: ignore[arg-type]
    detection, views = detect_registered(bundle, regs, site.post_images)  # type: ignore[arg-type]
    assert detection.objects, "the site's removal should be detected"
    held = [Path(v.camera.name).stem for v in detection.views]
    post_state = replace(scene, splits={"post": held, "test": held})  # type: ignore[type-var]
    mapped = cameras_into_bundle_frame(bundle, scene.cameras)  # type: ignore[arg-type, attr-defined]
    # 100 fitting steps (the default 300): enough for a removal's fill on this small site.
    cfg = UpdateEvalConfig(update=UpdateConfig(iterations=100), rows=("ours",))
    out = evaluate_update(bundle, post_state, mapped, detection, [p for _, p in views], cfg)  # type: ignore[arg-type]
    truth = [post_state.image(n) for n in held]
    changes = [add | rem for add, rem in (post_state.masks(n) for n in held)]
    base = score_model(bundle.model, [mapped[n] for n in held], truth, changes, cfg)  # type: ignore[attr-defined]
    ours = out["scores"]["ours"]
    assert out["ours"]["removed"] > 0 and out["seconds"]["ours"] > 0
    assert ours["crop_psnr"] > base["crop_psnr"] + 3.0, (base, ours)  # the removed object's place redrawn
    assert abs(ours["unchanged_psnr"] - base["unchanged_psnr"]) < 0.5, (base, ours)
    # The same views against the updated scene (and the photos it carries): nothing left to find.
    assert out["second_batch_objects"] == 0, out
    assert "second_batch_objects_on_baseline" not in out  # that needs the baseline row
