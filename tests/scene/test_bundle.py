import json
from pathlib import Path

import pytest
import torch

from scar3d_core.scene import Camera, look_at
from scar3d_core.scene.bundle import BundleError, load_bundle, write_bundle
from scar3d_core.scene.colmap import write_colmap_text
from scar3d_core.scene.imageio import save_image
from scar3d_core.scene.random_scene import surface_scene


@pytest.fixture()
def parts(tmp_path: Path):  # type: ignore[no-untyped-def]
    cams = [
        Camera.from_fov(
            32, 24, 60.0, look_at(torch.tensor([0.3 * i, -2.0, 1.0]), torch.zeros(3)), f"v{i}.png"
        )
        for i in range(3)
    ]
    images = tmp_path / "images"
    for cam in cams:
        save_image(images / cam.name, torch.rand(24, 32, 3))
    write_colmap_text(tmp_path / "sparse", cams)
    model = surface_scene(200, cams[0], seed=1)
    return model, cams, tmp_path / "sparse", images


def test_write_then_load(tmp_path: Path, parts) -> None:  # type: ignore[no-untyped-def]
    model, cams, sparse, images = parts
    bundle = write_bundle(tmp_path / "b1", model, cams, sparse, images, site="lab", version=1)
    again = load_bundle(tmp_path / "b1", verify_hashes=True)
    assert again.version == 1 and again.manifest["site"] == "lab" and again.manifest["parent"] is None
    assert again.manifest["counts"]["gaussians"] == 200
    assert [c.name for c in again.cameras] == [c.name for c in cams]
    assert torch.equal(again.model.means, model.means)
    assert set(again.manifest["files"]) >= {"scene.ply", "cameras.json", "sfm/images.txt", "images/v0.png"}
    assert bundle.root == tmp_path / "b1"
    assert not list(tmp_path.glob(".b1.*")), "no temporary folder is left behind"


def test_missing_and_inconsistent_parts_are_named(tmp_path: Path, parts) -> None:  # type: ignore[no-untyped-def]
    model, cams, sparse, images = parts
    with pytest.raises(BundleError, match="not a COLMAP model"):
        write_bundle(tmp_path / "x", model, cams, tmp_path, images)
    ghost = cams + [Camera.from_fov(32, 24, 60.0, torch.eye(4, dtype=torch.float64), "ghost.png")]
    with pytest.raises(BundleError, match="images named in the cameras are not in"):
        write_bundle(tmp_path / "y", model, ghost, sparse, images)
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()

    write_bundle(tmp_path / "b", model, cams, sparse, images)
    with pytest.raises(BundleError, match="already exists"):
        write_bundle(tmp_path / "b", model, cams, sparse, images)
    (tmp_path / "b" / "images" / "v1.png").unlink()
    with pytest.raises(BundleError, match="missing images/v1.png"):
        load_bundle(tmp_path / "b")
    (tmp_path / "b" / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(BundleError, match="format is 'other'"):
        load_bundle(tmp_path / "b")
    with pytest.raises(BundleError, match="no such bundle folder"):
        load_bundle(tmp_path / "nothing")


def test_tampered_file_fails_hash_check(tmp_path: Path, parts) -> None:  # type: ignore[no-untyped-def]
    model, cams, sparse, images = parts
    write_bundle(tmp_path / "b", model, cams, sparse, images)
    (tmp_path / "b" / "cameras.json").write_text((tmp_path / "b" / "cameras.json").read_text() + " ")
    load_bundle(tmp_path / "b")  # structure is fine
    with pytest.raises(BundleError, match="do not match their manifest hashes"):
        load_bundle(tmp_path / "b", verify_hashes=True)
