import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from scar3d_core.cli import app
from scar3d_core.scene.camera import Camera, look_at
from scar3d_core.scene.colmap import read_colmap_cameras_text
from scar3d_core.synthetic import (
    CHANGE_TYPES,
    DatasetError,
    ScenarioConfig,
    generate_scenario,
    get_suite,
    load_scene,
)
from scar3d_core.synthetic.cameras import CameraConfig, covered_by
from scar3d_core.synthetic.changes import make_changes
from scar3d_core.synthetic.generate import state_of
from scar3d_core.synthetic.layout import make_layout

SMALL_CAMERA = Camera.from_fov(96, 72, 70.0, torch.eye(4, dtype=torch.float64))
SMALL = ScenarioConfig(
    cameras=CameraConfig(width=96, height=72, pre_views=6, post_views=3, test_views=2, walk_views=2),
    supersample=1,
    shadows=False,
)


def _box_corners(lo, hi) -> torch.Tensor:  # type: ignore[no-untyped-def]
    return torch.tensor([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _box_footprint(cam, box) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Pixels inside the screen rectangle of a 3D box (all corners in front of the camera)."""
    uv, z = cam.project(_box_corners(box["box_min"], box["box_max"]).double())
    assert (z > 0).all()
    lo, hi = uv.min(0).values.numpy(), uv.max(0).values.numpy()
    v, u = np.mgrid[0 : cam.height, 0 : cam.width] + 0.5
    return (u >= lo[0] - 1) & (u <= hi[0] + 1) & (v >= lo[1] - 1) & (v <= hi[1] + 1)


@pytest.fixture(scope="module")
def translated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_scenario(
        tmp_path_factory.mktemp("s") / "t", replace(SMALL, change="translate", objects=1)
    )


def test_masks_lie_inside_the_changed_objects_boxes(translated: Path) -> None:
    scene = load_scene(translated)
    (change,) = scene.changes["changes"]
    assert change["op"] == "translate"
    seen_both = False
    for name in scene.splits["post"] + scene.splits["test"]:
        cam = scene.cameras[name]
        addition, removal = (m.numpy() for m in scene.masks(name))
        # Masks are empty wherever neither the before nor the after box projects.
        assert not (addition & ~_box_footprint(cam, change["after"])).any()
        assert not (removal & ~_box_footprint(cam, change["before"])).any()
        seen_both |= bool(addition.any() and removal.any())
    assert seen_both, "a translation shows up as both an addition and a removal"
    before, after = change["before"], change["after"]
    assert before["box_min"][2] == pytest.approx(after["box_min"][2])  # still on the same surface
    assert before["support"] == after["support"]
    lo0, hi0 = np.array(before["box_min"][:2]), np.array(before["box_max"][:2])
    lo1, hi1 = np.array(after["box_min"][:2]), np.array(after["box_max"][:2])
    moved = np.linalg.norm((lo1 + hi1) / 2 - (lo0 + hi0) / 2)
    size = max(np.linalg.norm(hi0 - lo0), np.linalg.norm(hi1 - lo1)) / 2
    assert moved > 1.5 * size, "the object moved well clear of where it was"


def test_files_cameras_and_colmap_model(translated: Path) -> None:
    scene = load_scene(translated)
    assert [len(scene.splits[s]) for s in ("pre", "post", "test", "walk")] == [6, 3, 2, 2]
    image = scene.image(scene.splits["pre"][0])
    assert image.shape == (72, 96, 3) and image.std() > 0.02
    truth = scene.truth(scene.splits["post"][0])
    assert truth["ids_pre"].shape == (72, 96) and truth["depth_post"].min() > 0
    colmap = {c.name: c for c in read_colmap_cameras_text(translated / "colmap")}
    for name, cam in scene.cameras.items():
        other = colmap[f"{scene.split_of(name)}/images/{name}.png"]
        assert torch.allclose(other.cam_from_world, cam.cam_from_world, atol=1e-9)
        assert other.fx == pytest.approx(cam.fx)


def test_walk_views_lie_between_neighbouring_walk_cameras(translated: Path) -> None:
    scene = load_scene(translated)
    pre = scene.split_cameras("pre")
    centres = torch.stack([c.center for c in pre])
    for cam in scene.split_cameras("walk"):
        dist = (centres - cam.center).norm(dim=1)
        near = dist.argsort()[:2]
        assert dist.min() > 1e-3, "a walk view is none of the walk's cameras"
        # Halfway between its two nearest walk cameras, which are neighbours on the walk.
        assert int((near[0] - near[1]).abs()) in (1, len(pre) - 1)
        mid = centres[near].mean(0)
        assert (cam.center - mid).norm() < 1e-6
        gaze = pre[int(near[0])].rotation[2] + pre[int(near[1])].rotation[2]
        assert torch.allclose(cam.rotation[2], gaze / gaze.norm(), atol=1e-6)
        addition, removal = scene.masks(cam.name)
        assert addition.shape == (72, 96) and scene.image(cam.name).shape == (72, 96, 3)


def test_same_seed_same_bytes(tmp_path: Path, translated: Path) -> None:
    again = generate_scenario(tmp_path / "again", replace(SMALL, change="translate", objects=1))
    for path in sorted(translated.rglob("*.png")):
        assert (again / path.relative_to(translated)).read_bytes() == path.read_bytes(), path


@pytest.mark.parametrize("room", [0, 1, 2, 3])
def test_objects_rest_on_surfaces_without_overlap(room: int) -> None:
    layout = make_layout(room)
    for kind in CHANGE_TYPES:
        state, changes = make_changes(layout, kind, 4, np.random.default_rng(room))
        props = [o for o in state.objects if o.movable]
        for obj in props:
            surface = layout.surface(obj.support)  # type: ignore[arg-type]
            assert obj.box()[0][2] == pytest.approx(surface.z, abs=1e-9), obj.name
            assert obj.height <= surface.clearance
            lo, hi = obj.box()
            assert abs(lo[0]) < layout.half_x and abs(hi[1]) < layout.half_y
        for i, a in enumerate(props):
            for b in props[i + 1 :]:
                if a.support == b.support:
                    gap = np.linalg.norm(a.position[:2] - b.position[:2]) - a.footprint - b.footprint
                    assert gap > 0, (a.name, b.name)
        ops = {c.op for c in changes}
        assert ops == ({"insert", "remove", "translate", "rotate"} if kind == "mixed" else {kind})
        for c in changes:
            if c.op == "rotate":
                assert not c.before.symmetric  # type: ignore[union-attr]
                turn = abs(math.remainder(c.after.yaw - c.before.yaw, 2 * math.pi))  # type: ignore[union-attr]
                assert math.radians(45) - 1e-9 <= turn <= math.radians(135) + 1e-9


def test_standard_suite_covers_types_counts_rooms() -> None:
    suite = get_suite("standard")
    assert len(suite) >= 12
    combos = {(c.change, c.objects) for c in suite.values()}
    assert combos == {(t, n) for t in CHANGE_TYPES for n in (1, 2, 4)}
    assert len({c.layout_seed for c in suite.values()}) >= 3
    for config in suite.values():
        _, _, changes = state_of(config)
        assert len(changes) == config.objects


def test_reader_says_what_is_missing(tmp_path: Path, translated: Path) -> None:
    with pytest.raises(DatasetError, match="missing cameras.json"):
        load_scene(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("cameras.json", "changes.json"):
        (broken / name).write_text((translated / name).read_text())
    with pytest.raises(DatasetError, match="files listed in cameras.json are missing"):
        load_scene(broken)


def test_cli_synth_with_preview(tmp_path: Path) -> None:
    args = ["synth", str(tmp_path / "s"), "--change", "remove", "--objects", "2", "--pre-views", "4",
            "--post-views", "2", "--test-views", "1", "--width", "64", "--height", "48", "--supersample", "1",
            "--no-shadows", "--preview"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "s" / "preview.png").exists()
    changes = json.loads((tmp_path / "s" / "changes.json").read_text())["changes"]
    assert [c["op"] for c in changes] == ["remove", "remove"] and all(c["after"] is None for c in changes)
    bad = CliRunner().invoke(app, ["synth", str(tmp_path / "x"), "--change", "explode"])
    assert bad.exit_code == 2 and "unknown change type" in bad.output


@pytest.mark.slow
def test_pycolmap_registers_the_pre_walk(tmp_path: Path) -> None:
    from scar3d_core.colmap_import import pycolmap

    config = replace(ScenarioConfig(), cameras=CameraConfig(pre_views=30, post_views=1, test_views=0))
    scene = load_scene(generate_scenario(tmp_path / "scene", config))
    images = scene.root / "pre" / "images"
    db = tmp_path / "db.db"
    pycolmap.extract_features(db, images, camera_mode=pycolmap.CameraMode.SINGLE)
    pycolmap.match_exhaustive(db)
    models = pycolmap.incremental_mapping(db, images, tmp_path / "sparse")
    best = max(models.values(), key=lambda r: r.num_reg_images())
    assert best.num_reg_images() >= math.ceil(0.95 * len(scene.splits["pre"]))


def test_coverage_needs_a_baseline_view_from_the_same_side_and_range() -> None:

    cfg = CameraConfig()
    target = np.array([0.0, 0.0, 0.5])

    def cam(eye):  # type: ignore[no-untyped-def]
        pose = look_at(torch.tensor(eye, dtype=torch.float64), torch.from_numpy(target))
        return replace(SMALL_CAMERA, cam_from_world=pose)

    pre = [cam([2.0, 0.0, 1.5])]
    assert covered_by(cam([1.5, 0.2, 1.3]), target, pre, cfg)  # same side, a little closer
    assert not covered_by(cam([-1.5, 0.0, 1.3]), target, pre, cfg)  # the other side
    assert not covered_by(cam([0.5, 0.0, 0.8]), target, pre, cfg)  # more than 2x closer than any view
    looking_away = [replace(SMALL_CAMERA, cam_from_world=look_at(torch.tensor([2.0, 0.0, 1.5]),
                                                                 torch.tensor([4.0, 0.0, 1.5])))]  # fmt: skip
    assert not covered_by(cam([1.5, 0.2, 1.3]), target, looking_away, cfg)  # target not in its image


def test_a_control_scenario_changes_nothing(tmp_path: Path) -> None:
    folder = generate_scenario(tmp_path / "none", replace(SMALL, change="none", objects=0))
    assert json.loads((folder / "changes.json").read_text())["changes"] == []
    masks = sorted((folder / "post" / "masks").glob("*.png"))
    assert len(masks) == 2 * SMALL.cameras.post_views
    from PIL import Image

    assert all(not np.array(Image.open(m)).any() for m in masks)
    assert set(get_suite("nochange")) == {"room0_none", "room1_none", "room2_none"}


def test_the_update_is_scored_on_the_walk_views_too(translated: Path) -> None:
    from types import SimpleNamespace

    from scar3d_core.eval.update_eval import UpdateEvalConfig, evaluate_update
    from scar3d_core.render import rasterize
    from scar3d_core.scene.random_scene import surface_scene

    scene = load_scene(translated)
    model = surface_scene(300, scene.split_cameras("walk")[0])
    bundle, detection = SimpleNamespace(model=model), SimpleNamespace(views=[])
    cfg = UpdateEvalConfig(rows=("baseline",))
    out = evaluate_update(bundle, scene, scene.cameras, detection, [], cfg)  # type: ignore[arg-type]
    expected = []
    for cam in scene.split_cameras("walk"):
        with torch.no_grad():
            image = rasterize(model, cam).color.clamp(0, 1)
        mse = float(((image - scene.image(cam.name)) ** 2).mean())
        expected.append(-10 * math.log10(mse))
    assert out["walk_scores"]["baseline"]["psnr"] == pytest.approx(np.mean(expected), abs=1e-4)
    assert out["scores"]["baseline"]["psnr"] != pytest.approx(out["walk_scores"]["baseline"]["psnr"])
    # A scenario folder from before the walk views: scored on its test views alone.
    older = replace(scene, splits={k: v for k, v in scene.splits.items() if k != "walk"})
    assert "walk_scores" not in evaluate_update(bundle, older, scene.cameras, detection, [], cfg)  # type: ignore[arg-type]
