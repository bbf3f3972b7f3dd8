import json
from pathlib import Path

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from scar3d_core.cli import app

runner = CliRunner()


def test_render_random_then_ply(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    result = runner.invoke(
        app,
        [
            "render",
            "random",
            "--out",
            str(out),
            "--gaussians",
            "3000",
            "--width",
            "64",
            "--height",
            "48",
        ],
    )
    assert result.exit_code == 0, result.output
    assert str(out / "render.png") in result.output
    image = np.asarray(Image.open(out / "render.png"))
    assert image.shape == (48, 64, 3) and image.std() > 5  # a picture, not a blank
    cameras = json.loads((out / "cameras.json").read_text())
    again = tmp_path / "again"
    result = runner.invoke(
        app,
        [
            "render",
            "ply",
            str(out / "scene.ply"),
            "--cameras",
            str(out / "cameras.json"),
            "--out",
            str(again),
        ],
    )
    assert result.exit_code == 0, result.output
    assert cameras[0]["width"] == 64
    assert np.array_equal(np.asarray(Image.open(again / "render.png")), image)


def test_render_ply_errors_say_what_to_do(tmp_path: Path) -> None:
    bad = tmp_path / "bad.ply"
    bad.write_text("not a ply at all")
    cams = tmp_path / "cams.json"
    cams.write_text("[]")
    result = runner.invoke(app, ["render", "ply", str(bad), "--cameras", str(cams)])
    assert result.exit_code == 2
    assert "not a PLY file" in result.output
    result = runner.invoke(app, ["render", "random", "--out", str(tmp_path / "x"), "--background", "red"])
    assert result.exit_code != 0 and "three numbers" in result.output


def test_detect_config_file_errors_name_the_file_and_field(tmp_path: Path) -> None:
    args = ["detect", str(tmp_path / "bundle"), str(tmp_path), "--out", str(tmp_path / "out"), "--config"]
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    result = runner.invoke(app, args + [str(broken)])
    assert result.exit_code == 2 and "not a readable JSON config" in result.output, result.output
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"residual": {"enabeld": True}}))
    result = runner.invoke(app, args + [str(unknown)])
    assert result.exit_code == 2 and "enabeld" in result.output, result.output
    assert not (tmp_path / "out").exists()


def test_eval_config_errors_come_before_any_work(tmp_path: Path) -> None:
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"residual": {"k_sigmaa": 3}}))
    work = tmp_path / "work"
    result = runner.invoke(app, ["eval", "--suite", "smoke", "--work", str(work), "--config", str(unknown)])
    assert result.exit_code == 2 and "k_sigmaa" in result.output, result.output
    assert not work.exists()


def test_eval_update_config_errors_come_before_any_work(tmp_path: Path) -> None:
    bad = tmp_path / "update.json"
    bad.write_text(json.dumps({"verify": {"hiden": "region"}}))
    work = tmp_path / "work"
    args = ["eval", "--suite", "smoke", "--work", str(work), "--update-config", str(bad)]
    result = runner.invoke(app, args + ["--update"])
    assert result.exit_code == 2 and "hiden" in result.output, result.output
    bad.write_text(json.dumps({"verify": {"hidden": "region"}}))
    result = runner.invoke(app, args)  # a valid file, but no --update to apply it to
    assert result.exit_code == 2 and "--update" in result.output, result.output
    assert not work.exists()
