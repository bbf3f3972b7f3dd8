import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from scar3d_core.cli import app
from scar3d_core.errors import Scar3dError
from scar3d_core.pipeline import cameras_into_bundle_frame, import_baseline
from scar3d_core.render import rasterize
from scar3d_core.scene import look_at
from scar3d_core.scene.bundle import load_bundle
from scar3d_core.scene.colmap import write_colmap_text
from scar3d_core.scene.gaussians import morton_codes
from scar3d_core.scene.imageio import save_image
from scar3d_core.scene.random_scene import default_camera, surface_scene
from scar3d_core.sfm.model import read_sfm_model
from tests.scene.test_ply import _reference_ply


def _external_scene(tmp_path: Path):  # type: ignore[no-untyped-def]
    """A scene 'trained elsewhere': a reference-layout PLY, a COLMAP text model and images."""
    ref = default_camera(40, 30)
    model = surface_scene(800, ref, seed=2).with_sh_degree(1)
    fields = {"x": model.means[:, 0], "y": model.means[:, 1], "z": model.means[:, 2]}
    fields |= {n: torch.zeros(len(model)) for n in ("nx", "ny", "nz")}
    fields |= {f"f_dc_{c}": model.sh[:, 0, c] for c in range(3)}
    rest = model.sh[:, 1:, :].transpose(1, 2).reshape(len(model), -1)
    fields |= {f"f_rest_{i}": rest[:, i] for i in range(rest.shape[1])}
    fields |= {"opacity": model.opacity_logits}
    fields |= {f"scale_{i}": model.log_scales[:, i] for i in range(3)}
    fields |= {f"rot_{i}": model.quats[:, i] for i in range(4)}
    _reference_ply(tmp_path / "point_cloud.ply", {k: v.numpy().astype(np.float32) for k, v in fields.items()})
    eyes = [[-0.8, -0.6, 1.5], [-0.6, -0.7, 1.4], [-0.7, -0.4, 1.7]]  # not collinear: frames can be aligned
    target = torch.tensor([2.0, 1.6, 0.9])
    cams = [replace(ref, name=f"img{i}.png", cam_from_world=look_at(torch.tensor(e), target))
            for i, e in enumerate(eyes)]  # fmt: skip
    (tmp_path / "images").mkdir()
    for cam in cams:
        save_image(tmp_path / "images" / cam.name, torch.rand(30, 40, 3))
    write_colmap_text(tmp_path / "sparse", cams)
    return model, cams


def test_import_renders_like_the_original(tmp_path: Path) -> None:
    model, cams = _external_scene(tmp_path)
    bundle = import_baseline(
        tmp_path / "point_cloud.ply", tmp_path / "sparse", tmp_path / "images", tmp_path / "b"
    )
    again = load_bundle(bundle.root, verify_hashes=True)
    assert sorted(p.name for p in (again.root / "sfm").iterdir())[:3] == [
        "cameras.bin",
        "frames.bin",
        "images.bin",
    ]
    for cam in cams:
        with torch.no_grad():
            expected = rasterize(model, cam).color
            got = rasterize(again.model, again.camera(cam.name)).color
        assert (got - expected).abs().max() < 1e-5
    codes = morton_codes(again.model.means)
    assert torch.equal(codes, torch.sort(codes).values)  # imported in space order


def test_import_errors(tmp_path: Path) -> None:
    _external_scene(tmp_path)
    (tmp_path / "images" / "img1.png").unlink()
    with pytest.raises(Scar3dError, match="images of the COLMAP model are not in"):
        import_baseline(
            tmp_path / "point_cloud.ply", tmp_path / "sparse", tmp_path / "images", tmp_path / "b"
        )
    with pytest.raises(Scar3dError, match="not a readable COLMAP model"):
        import_baseline(
            tmp_path / "point_cloud.ply", tmp_path / "images", tmp_path / "images", tmp_path / "b"
        )
    args = ["baseline", "import", "--ply", str(tmp_path / "sparse" / "cameras.txt"),
            "--colmap", str(tmp_path / "sparse"), "--images", str(tmp_path / "images"),
            "--out", str(tmp_path / "c")]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "not a PLY file" in result.output


def test_cameras_map_into_the_bundle_frame(tmp_path: Path) -> None:
    model, cams = _external_scene(tmp_path)
    bundle = import_baseline(
        tmp_path / "point_cloud.ply", tmp_path / "sparse", tmp_path / "images", tmp_path / "b"
    )
    # The same cameras expressed in another frame: x' = 2 R x + t.
    rot = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    t = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    other = {}
    for cam in cams:
        pose = cam.cam_from_world.clone()
        new = torch.eye(4, dtype=torch.float64)
        new[:3, :3] = pose[:3, :3] @ rot.T
        new[:3, 3] = 2.0 * pose[:3, 3] - new[:3, :3] @ t
        other[Path(cam.name).stem] = cam.with_pose(new)
    mapped = cameras_into_bundle_frame(bundle, other)
    for cam in cams:
        assert torch.allclose(mapped[Path(cam.name).stem].cam_from_world, cam.cam_from_world, atol=1e-9)
    (tmp_path / "gt.json").write_text(json.dumps({n: c.to_dict() for n, c in other.items()}))
    args = ["baseline", "eval", str(bundle.root), "--test-images", str(tmp_path / "images"),
            "--test-cameras", str(tmp_path / "gt.json")]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "3 views: PSNR" in result.output


@pytest.mark.slow
def test_cli_baseline_build_then_eval(tmp_path: Path) -> None:
    from scar3d_core.synthetic import ScenarioConfig, generate_scenario
    from scar3d_core.synthetic.cameras import CameraConfig

    config = replace(
        ScenarioConfig(layout_seed=2), cameras=CameraConfig(pre_views=24, post_views=1, test_views=0)
    )
    scene = generate_scenario(tmp_path / "scene", config)
    out = tmp_path / "bundle"
    # A BaselineConfig file (pose corrections on from iteration 30); --iterations overrides its 1000.
    config = tmp_path / "baseline.json"
    config.write_text(json.dumps({"train": {"iterations": 1000, "pose_lr": 1e-3, "pose_from": 30}}))
    args = ["baseline", "build", str(scene / "pre" / "images"), "--out", str(out), "--iterations", "60",
            "--holdout-every", "6", "--site", "room2", "--config", str(config)]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "registered" in result.output and "held-out views" in result.output
    bundle = load_bundle(out, verify_hashes=True)
    assert bundle.manifest["site"] == "room2" and bundle.manifest["build"]["registered"] >= 22
    assert bundle.manifest["build"]["iterations"] == 60
    assert (out / "sfm" / "points3D.bin").exists() and len(bundle.cameras) >= 22
    # The trained photos' corrected poses are the bundle's; the held-out ones keep the SfM pose.
    sfm = {c.name: c.cam_from_world for c in read_sfm_model(out / "sfm").cameras}
    moved = [
        not torch.allclose(c.cam_from_world, sfm[c.name].to(c.cam_from_world.dtype)) for c in bundle.cameras
    ]
    assert not any(moved[::6]) and sum(moved) >= len(moved) // 2, moved
    args = ["baseline", "eval", str(out), "--test-images", str(scene / "pre" / "images"),
            "--test-cameras", str(scene / "cameras.json")]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    psnr_db = float(result.output.split("PSNR ")[1].split(" dB")[0])
    assert psnr_db > 15.0  # 60 iterations: a rough fit, but a fit in the right frame


def test_cli_baseline_build_rejects_a_config_with_an_unknown_field(tmp_path: Path) -> None:
    config = tmp_path / "baseline.json"
    config.write_text(json.dumps({"train": {"pose_rate": 1e-3}}))
    images = tmp_path / "images"
    images.mkdir()
    args = ["baseline", "build", str(images), "--out", str(tmp_path / "bundle"), "--config", str(config)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code != 0 and "pose_rate" in result.output, result.output
    assert not (tmp_path / "bundle").exists()
