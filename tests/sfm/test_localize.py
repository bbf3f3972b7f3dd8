"""Localization against a small baseline built from a generated walk (slow: SfM + a short training)."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image
from typer.testing import CliRunner

from scar3d_core.cli import app
from scar3d_core.detect.result import read_result
from scar3d_core.pipeline import (
    cameras_into_bundle_frame,
    registration_errors,
)
from scar3d_core.render import rasterize
from scar3d_core.scene.bundle import FEATURE_INDEX, load_bundle
from scar3d_core.scene.imageio import load_image, save_image
from scar3d_core.scene.random_scene import surface_scene
from scar3d_core.sfm.features import FeatureConfig
from scar3d_core.sfm.index import FeatureIndex, load_or_build_index
from scar3d_core.sfm.localize import LocalizeConfig, localize
from scar3d_core.sfm.refine import se3_exp
from tests.conftest import SyntheticSite

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def site(synthetic_site: SyntheticSite):  # type: ignore[no-untyped-def]
    """The session's synthetic site (tests/conftest.py) and its true cameras in the bundle's frame."""
    scene, bundle = synthetic_site.scene, synthetic_site.bundle
    return scene, bundle, cameras_into_bundle_frame(bundle, scene.cameras)  # type: ignore[attr-defined]


def _post(scene) -> dict[str, Path]:  # type: ignore[no-untyped-def]
    folder = scene.root / "post" / "images"
    return {p.name: p for p in sorted(folder.iterdir())}


def test_the_bundle_carries_a_feature_index_tied_to_its_points(site) -> None:  # type: ignore[no-untyped-def]
    _, bundle, _ = site
    index = FeatureIndex.load(bundle.sfm_dir / FEATURE_INDEX)
    assert len(index.names) == len(bundle.cameras)
    rebuilt = load_or_build_index(bundle.root, {"files": {}}, cache_dir=None)  # the bundle's own
    assert rebuilt.names == index.names
    # Recomputed keypoints must be tied to most of the model's 3D keypoints (same SIFT, same grey).
    from scar3d_core.colmap_import import pycolmap

    rec = pycolmap.Reconstruction(str(bundle.sfm_dir))
    image = next(im for im in rec.images.values() if im.name == index.names[0])
    with_3d = sum(p.has_point3D() for p in image.points2D)
    assert len(index.descriptors[0]) >= 0.95 * with_3d
    seen = index.points[index.point_rows[0]]
    uv, z = index.cameras[0].project(torch.from_numpy(seen))
    assert bool((z > 0).all()) and float(uv[:, 0].min()) >= 0 and float(uv[:, 0].max()) <= 320


def test_post_change_views_register_accurately(site) -> None:  # type: ignore[no-untyped-def]
    scene, bundle, _ = site
    regs = localize(bundle, _post(scene))
    assert all(r.registered for r in regs), [r.reason for r in regs]
    errors = registration_errors(bundle, regs, scene.cameras)
    assert errors["median_pnp_rotation_deg"] < 0.3, errors
    assert errors["median_refined_center_px"] < 1.0, errors
    for reg in regs:
        assert reg.num_inliers >= 30 and reg.neighbors and reg.intrinsics_source == "baseline"
        assert reg.refinement is not None
        if reg.refinement.accepted:  # a refinement is kept only when it lowered the cost
            assert reg.refinement.cost_after <= reg.refinement.cost_before
        else:
            assert torch.equal(reg.camera.cam_from_world, reg.pnp_cam_from_world) and reg.refinement.reason


def test_a_refinement_that_leaves_the_pnp_inliers_is_rejected(site, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """`max_refined_inlier_error_px`: a photometric refinement that moved the pose 0.8 deg (as one
    did on a blurry baseline) and claims a lower cost is rejected for the PnP inliers' sake; one that
    moved it 0.01 deg is kept."""
    import scar3d_core.sfm.localize as localize_module

    scene, bundle, _ = site
    name, path = next(iter(_post(scene).items()))
    real = localize_module.refine_pose

    def turned(degrees: float):  # type: ignore[no-untyped-def]
        def refine(model, camera, photo, config):  # type: ignore[no-untyped-def]
            result = real(model, camera, photo, config)
            twist = np.array([0.0, 0.0, 0.0, 0.0, math.radians(degrees), 0.0])
            pose = torch.from_numpy(se3_exp(twist)) @ camera.cam_from_world.double()
            return replace(result, cam_from_world=pose, accepted=True, reason="", cost_after=0.0,
                           inlier_fraction_after=1.0)  # fmt: skip

        return refine

    monkeypatch.setattr(localize_module, "refine_pose", turned(0.8))
    reg = localize(bundle, {name: path})[0]
    assert reg.registered and reg.refinement is not None and not reg.refinement.accepted
    assert "reprojection error" in reg.refinement.reason
    assert torch.equal(reg.camera.cam_from_world, reg.pnp_cam_from_world)
    # What it reports is of the kept (PnP) pose, not the rejected one.
    assert reg.refinement.inlier_fraction == reg.refinement.inlier_fraction_before < 1.0
    # The test off: the turned pose is kept.
    off = localize(bundle, {name: path}, LocalizeConfig(max_refined_inlier_error_px=math.inf))[0]
    assert off.refinement is not None and off.refinement.accepted
    assert off.refinement.inlier_fraction == 1.0
    assert not torch.equal(off.camera.cam_from_world, off.pnp_cam_from_world)
    monkeypatch.setattr(localize_module, "refine_pose", turned(0.01))
    small = localize(bundle, {name: path})[0]
    assert small.refinement is not None and small.refinement.accepted


def test_bad_photos_fail_with_reasons_and_do_not_stop_the_batch(site, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    scene, bundle, _ = site
    good = _post(scene)
    first = load_image(next(iter(good.values())))
    save_image(tmp_path / "blank.png", torch.full_like(first, 0.5))
    blurred = F.avg_pool2d(first.permute(2, 0, 1)[None], 15, stride=1, padding=7, count_include_pad=False)
    save_image(tmp_path / "blurred.png", blurred[0].permute(1, 2, 0))
    other_cam = bundle.cameras[0]
    with torch.no_grad():
        other = rasterize(surface_scene(20000, other_cam, seed=9), other_cam).color.clamp(0, 1)
    save_image(tmp_path / "elsewhere.png", other)
    (tmp_path / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 50)
    bad = {n: tmp_path / n for n in ("blurred.png", "elsewhere.png", "corrupt.png")}
    batch = {"blank.png": tmp_path / "blank.png", **good, **bad}
    regs = {r.name: r for r in localize(bundle, batch, LocalizeConfig())}
    assert list(regs) == list(batch)
    assert all(regs[n].registered for n in good)
    assert "blank" in regs["blank.png"].reason
    assert "blurred" in regs["blurred.png"].reason
    assert not regs["elsewhere.png"].registered
    assert "matches" in regs["elsewhere.png"].reason or "pose" in regs["elsewhere.png"].reason
    assert "not a readable image" in regs["corrupt.png"].reason
    assert all(regs[n].camera is None for n in ("blank.png", "blurred.png", "elsewhere.png", "corrupt.png"))


def test_pose_priors_seed_the_search_but_are_not_trusted(site) -> None:  # type: ignore[no-untyped-def]
    scene, bundle, truth = site
    post = _post(scene)
    names = list(post)[:2]
    near = se3_exp(np.array([0.01, 0.0, 0.0, 0.0, math.radians(1.0), 0.0]))
    far = se3_exp(np.array([0.0, 0.0, 0.0, 0.0, math.radians(60.0), 0.0]))
    priors = {
        names[0]: torch.from_numpy(near @ truth[Path(names[0]).stem].cam_from_world.numpy()),
        names[1]: torch.from_numpy(far @ truth[Path(names[1]).stem].cam_from_world.numpy()),
    }
    regs = localize(bundle, {n: post[n] for n in names}, LocalizeConfig(num_neighbors=2), priors=priors)
    assert all(r.registered for r in regs)
    assert (
        regs[0].prior_deviation is not None
        and regs[0].prior_deviation["rotation_deg"] < 3
        and not regs[0].reason
    )
    assert regs[1].prior_deviation is not None and regs[1].prior_deviation["rotation_deg"] > 50
    assert "prior" in regs[1].reason
    assert len(regs[0].neighbors) > 2  # the views near the prior were added to the retrieved ones


def test_given_intrinsics_and_a_cached_index(site, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    scene, bundle, _ = site
    name, path = next(iter(_post(scene).items()))
    cam = scene.cameras[Path(name).stem]
    # A copy of the bundle without its feature index: the index is built and cached.
    stripped = tmp_path / "bundle"
    import shutil

    shutil.copytree(bundle.root, stripped)
    (stripped / "sfm" / FEATURE_INDEX).unlink()
    manifest = json.loads((stripped / "manifest.json").read_text())
    manifest["files"].pop(f"sfm/{FEATURE_INDEX}")
    (stripped / "manifest.json").write_text(json.dumps(manifest))
    cfg = LocalizeConfig(cache_dir=str(tmp_path / "cache"))
    regs = localize(
        load_bundle(stripped), {name: path}, cfg, intrinsics={name: (cam.fx, cam.fy, cam.cx, cam.cy)}
    )
    assert regs[0].registered and regs[0].intrinsics_source == "given"
    assert regs[0].camera is not None and regs[0].camera.fx == cam.fx
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1


def test_cli_register_writes_registrations_and_errors(site, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    scene, bundle, _ = site
    out = tmp_path / "reg.json"
    args = ["register", str(bundle.root), str(scene.root / "post" / "images"), "--out", str(out)]
    result = CliRunner().invoke(app, args + ["--ground-truth", str(scene.root / "cameras.json")])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert [r["status"] for r in data["registrations"]] == ["registered"] * 4
    assert data["errors"]["registered"] == 4 and "median rotation error" in result.output
    missing = CliRunner().invoke(app, ["register", str(tmp_path / "nope"), str(tmp_path), "--out", str(out)])
    assert missing.exit_code == 2 and "no such bundle" in missing.output
    # LocalizeConfig fields from --config (the service's "localize"): refinement off there.
    config = tmp_path / "localize.json"
    config.write_text(json.dumps({"refine": {"enabled": False}}))
    assert CliRunner().invoke(app, args + ["--config", str(config)]).exit_code == 0
    assert [r["refinement"] for r in json.loads(out.read_text())["registrations"]] == [None] * 4
    config.write_text(json.dumps({"ransac_error": 4}))
    wrong = CliRunner().invoke(app, args + ["--config", str(config)])
    assert wrong.exit_code == 2 and "ransac_error" in wrong.output


def test_cli_detect_writes_the_change_result_bundle(site, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    scene, bundle, _ = site
    out = tmp_path / "result"
    args = ["detect", str(bundle.root), str(scene.root / "post" / "images"), "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "result.json").read_text())
    assert doc["format"] == "scar3d-change-result" and len(doc["views"]) == 4
    for view in doc["views"]:
        assert view["status"] == "registered"
        assert set(view["masks"]) == {"change", "addition", "removal", "photo", "render"}
        for kind, rel in view["masks"].items():
            image = np.array(Image.open(out / rel))
            if kind in ("photo", "render"):
                assert image.shape == (240, 320, 3)
            else:
                assert image.shape == (240, 320) and set(np.unique(image)) <= {0, 255}
    for obj in doc["objects"]:
        assert obj["label"] in ("addition", "removal") and len(obj["box_min"]) == 3 and obj["views"]
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 2 and "already exists" in again.output
    # Residual voting is on by default (its time is in the summary line). A config file (the
    # service's 'detect' section) turns it off; an option overrides the file.
    assert "residual" in result.output.splitlines()[-1], result.output
    config = tmp_path / "detect.json"
    config.write_text(json.dumps({"residual": {"enabled": False}, "stage": "3d"}))
    other = ["detect", str(bundle.root), str(scene.root / "post" / "images"), "--out", str(tmp_path / "r2")]
    # Masks at extra cameras: the scene's cameras.json is in its own frame and lists the baseline's
    # views, so --align-targets maps it; its other entries (the post, test and walk views' true cameras)
    # are the targets.
    targets = ["--targets", str(scene.root / "cameras.json"), "--align-targets"]
    # Registration's settings from --localize-config (the service's 'localize'): refinement off.
    localize_config = tmp_path / "localize.json"
    localize_config.write_text(json.dumps({"refine": {"enabled": False}}))
    options = ["--config", str(config), "--stage", "full", "--localize-config", str(localize_config)]
    with_config = CliRunner().invoke(app, other + options + targets)
    assert with_config.exit_code == 0, with_config.output
    summary = with_config.output.splitlines()[-1]
    assert "residual" not in summary and "pruning" in summary and "targets" in summary, with_config.output
    r2 = json.loads((tmp_path / "r2" / "result.json").read_text())
    assert [v["refinement"] for v in r2["views"]] == [None] * 4
    assert all(v["refinement"] is not None for v in doc["views"])
    held_out = [n for split, names in scene.splits.items() if split != "pre" for n in names]
    assert sorted(t["name"] for t in r2["targets"]) == sorted(held_out)
    for target in r2["targets"]:
        assert set(target["masks"]) == {"change", "addition", "removal", "render"}
        change = np.array(Image.open(tmp_path / "r2" / target["masks"]["change"])) > 0
        assert change.shape == (240, 320) and abs(change.mean() - target["changed_fraction"]) < 1e-9
        assert {r["object"] for r in target["regions"]} <= {o["id"] for o in r2["objects"]}
    # The batch views see the removal (the fixture's docstring); so do the targets at their true cameras.
    removed = {o["id"] for o in r2["objects"] if o["label"] == "removal"}
    assert removed and any(r["object"] in removed for t in r2["targets"] for r in t["regions"]), r2["targets"]
    flat = tmp_path / "flat.json"
    flat.write_text("[]")
    empty = CliRunner().invoke(app, other[:-1] + [str(tmp_path / "r3"), "--targets", str(flat)])
    assert empty.exit_code == 2 and "no target cameras" in empty.output and not (tmp_path / "r3").exists()

    # The update writes version n + 1; the baseline Gaussians that are not removed are copied as they are.
    v2 = tmp_path / "v2"
    updated = CliRunner().invoke(
        app, ["update", str(bundle.root), str(out), "--out", str(v2), "--iterations", "20"]
    )
    assert updated.exit_code == 0, updated.output
    new = load_bundle(v2)
    assert new.version == bundle.version + 1 and new.manifest["parent"] == bundle.version
    assert len(new.manifest["update"]["views"]) == 4 and (v2 / "sfm" / "points3D.bin").is_file()
    # The fold used the features registration extracted (the result's features.npz), not a second pass.
    assert new.manifest["update"]["fold"]["features_reused"] == 4, new.manifest["update"]["fold"]
    stored = read_result(out)
    assert set(stored.features(FeatureConfig())) == {v["name"] for v in doc["views"]}
    assert stored.features(FeatureConfig(peak_threshold=0.01)) == {}  # other settings: extract again
    # Re-baselining: the batch's views joined the bundle (photos, cameras, the registration model).
    fold = new.manifest["update"]["fold"]
    assert fold["views"] == 4 and fold["tied_to_known_points"] > 100 and fold["new_points"] > 0, fold
    assert (v2 / "sfm" / "folds" / "00000002.npz").is_file() and (v2 / "sfm" / "features.npz").is_file()
    added = [c.name for c in new.cameras[len(bundle.cameras) :]]
    assert added == [f"v2_{Path(v['name']).stem}.png" for v in doc["views"]], added
    assert all((v2 / "images" / name).is_file() for name in added)
    again_regs = localize(new, _post(scene))
    assert all(r.registered for r in again_regs) and any(
        n.startswith("v2_") for r in again_regs for n in r.neighbors
    ), [(r.reason, r.neighbors) for r in again_regs]
    with np.load(out / "gaussians.npz") as arrays:
        removed = {int(i) for k in arrays.files for i in arrays[k]}
    # Every baseline Gaussian is either deleted (detection selected it and the photos support it,
    # `update/verify.py`) or copied bit for bit, in its order; the new Gaussians follow.
    record = new.manifest["update"]
    assert 0 <= record["removed"] <= len(removed) and record["verified"]["masked_pixels"] > 0
    rows = lambda m: torch.cat([v.reshape(len(m), -1) for v in m.parameters().values()], 1).numpy()  # noqa: E731
    old_rows, new_rows = rows(bundle.model), rows(new.model)[: len(bundle.model) - record["removed"]]
    j = 0  # new_rows is a subsequence of old_rows, in order
    for row in old_rows:
        if j < len(new_rows) and np.array_equal(row, new_rows[j]):
            j += 1
    assert j == len(new_rows)
    kept = {old_rows[i].tobytes() for i in range(len(old_rows)) if i not in removed}
    assert kept <= {r.tobytes() for r in new_rows}  # nothing detection kept is lost
    unverified = tmp_path / "update.json"
    unverified.write_text(json.dumps({"verify": {"enabled": False}, "iterations": 5}))
    v2b = tmp_path / "v2b"
    plain = CliRunner().invoke(app, ["update", str(bundle.root), str(out), "--out", str(v2b), "--config",
                                     str(unverified), "--no-fold"])  # fmt: skip
    assert plain.exit_code == 0, plain.output
    plain_record = load_bundle(v2b).manifest["update"]
    assert plain_record["removed"] == len(removed) and plain_record["iterations"] == 5, plain_record
    stale = CliRunner().invoke(app, ["update", str(v2), str(out), "--out", str(tmp_path / "v3")])
    assert stale.exit_code == 2 and "computed against version 1" in stale.output

    # A re-fit of version 2 from all its photos: the baseline's (stale where the batch found changes)
    # and the batch's own.
    v3 = tmp_path / "v3"
    refit = CliRunner().invoke(app, ["refit", str(v2), "--out", str(v3), "--iterations", "30"])
    assert refit.exit_code == 0, refit.output
    third = load_bundle(v3)
    rep = third.manifest["refit"]
    assert third.version == 3 and third.manifest["parent"] == 2 and rep["iterations"] == 30
    assert rep["photos"] + rep["photos_left_out"] == len(new.cameras) and rep["folded_photos"] == 4
    assert (rep["stale_fraction"] > 0) == bool(doc["objects"]), rep
    assert [c.name for c in third.cameras] == [c.name for c in new.cameras]
    assert (v3 / "sfm" / "folds" / "00000002.npz").is_file()
    again = CliRunner().invoke(app, ["refit", str(v2), "--out", str(v3)])
    assert again.exit_code == 2 and "already exists" in again.output
