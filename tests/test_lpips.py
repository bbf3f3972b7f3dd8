"""LPIPS from an ONNX file, against tiny ONNX models built here with the LPIPS exports' signature.

The models are written with the `onnx` helper API (no torch export, no downloads): their
"distance" is the mean squared difference of the two inputs (or, to tell the inputs apart, the mean
difference), so every expected value can be worked out by hand from the [-1, 1] mapping.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import onnx
import pytest
import torch
import torch.nn.functional as F
from onnx import TensorProto, helper
from typer.testing import CliRunner

from scar3d_core.errors import BackendUnavailableError, Scar3dError
from scar3d_core.eval.lpips import LpipsModelError, LpipsOnnx

OPSET = 17
IR_VERSION = 8  # the oldest IR of opset 17: loads in any onnxruntime that runs opset 17
DYNAMIC: list[int | str] = [1, 3, "height", "width"]


def _save(path: Path, nodes: list, inputs: list, outputs: list) -> Path:
    graph = helper.make_graph(nodes, "test", inputs, outputs)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], ir_version=IR_VERSION)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def distance_model(
    path: Path,
    shape: list[int | str] | None = None,
    names: tuple[str, str] = ("in0", "in1"),
    squared: bool = True,
    reduce: bool = True,
) -> Path:
    """Model of two inputs `shape` whose output is mean((x0 - x1)^2) (or mean(x0 - x1)), [1, 1, 1, 1].

    `reduce=False`: the output is the difference itself, one value per pixel (not a distance)."""
    shape = shape or DYNAMIC
    first, second = names
    nodes = [helper.make_node("Sub", [first, second], ["diff"])]
    if squared:
        nodes.append(helper.make_node("Mul", ["diff", "diff"], ["sq"]))
    last = "sq" if squared else "diff"
    if reduce:
        nodes.append(helper.make_node("ReduceMean", [last], ["dist"], keepdims=1))  # all axes
        out = helper.make_tensor_value_info("dist", TensorProto.FLOAT, [1, 1, 1, 1])
    else:
        nodes.append(helper.make_node("Identity", [last], ["dist"]))
        out = helper.make_tensor_value_info("dist", TensorProto.FLOAT, shape)
    inputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, shape) for n in names]
    return _save(path, nodes, inputs, [out])


def one_input_model(path: Path) -> Path:
    nodes = [helper.make_node("ReduceMean", ["x"], ["dist"], keepdims=1)]
    inputs = [helper.make_tensor_value_info("x", TensorProto.FLOAT, DYNAMIC)]
    outputs = [helper.make_tensor_value_info("dist", TensorProto.FLOAT, [1, 1, 1, 1])]
    return _save(path, nodes, inputs, outputs)


def constant(value: float, h: int = 6, w: int = 9) -> torch.Tensor:
    return torch.full((h, w, 3), value)


# The distance


def test_identical_images_are_at_distance_zero(tmp_path: Path) -> None:
    lpips = LpipsOnnx(distance_model(tmp_path / "lpips.onnx"))
    image = torch.rand(11, 13, 3, generator=torch.Generator().manual_seed(0))
    assert lpips.distance(image, image.clone()) == 0.0
    assert lpips.size == (None, None)  # dynamic H, W


def test_a_known_pair_gives_the_distance_worked_out_by_hand(tmp_path: Path) -> None:
    """0.25 and 0.75 enter as -0.5 and 0.5: mean squared difference 1.0."""
    lpips = LpipsOnnx(distance_model(tmp_path / "lpips.onnx"))
    assert lpips.distance(constant(0.25), constant(0.75)) == pytest.approx(1.0, abs=1e-6)
    # 0 and 1 enter as -1 and 1 (the [-1, 1] range): 4.0; half the pixels so: 2.0.
    assert lpips.distance(constant(0.0), constant(1.0)) == pytest.approx(4.0, abs=1e-6)
    half = constant(0.0)
    half[:3] = 1.0
    assert lpips.distance(half, constant(0.0)) == pytest.approx(2.0, abs=1e-6)


def test_a_random_pair_matches_the_formula_at_full_size(tmp_path: Path) -> None:
    """Dynamic H, W: the images go in as they are (a resize would change the mean)."""
    gen = torch.Generator().manual_seed(1)
    a, b = torch.rand(7, 10, 3, generator=gen), torch.rand(7, 10, 3, generator=gen)
    lpips = LpipsOnnx(distance_model(tmp_path / "lpips.onnx"))
    expected = float((((2 * a - 1) - (2 * b - 1)) ** 2).mean())
    assert lpips.distance(a, b) == pytest.approx(expected, rel=1e-5)
    assert lpips.preprocess(a).shape == (1, 3, 7, 10)


def test_the_first_image_goes_to_the_first_input_whatever_its_name(tmp_path: Path) -> None:
    """Output mean(first - second); the first input's name sorts after the second's."""
    path = distance_model(tmp_path / "lpips.onnx", names=("z_first", "a_second"), squared=False)
    lpips = LpipsOnnx(path)
    assert lpips.distance(constant(0.75), constant(0.25)) == pytest.approx(1.0, abs=1e-6)
    assert lpips.distance(constant(0.25), constant(0.75)) == pytest.approx(-1.0, abs=1e-6)


def test_a_fixed_size_model_gets_both_images_resized_bilinearly(tmp_path: Path) -> None:
    lpips = LpipsOnnx(distance_model(tmp_path / "lpips.onnx", shape=[1, 3, 8, 8]))
    assert lpips.size == (8, 8)
    # Constant images stay constant whatever the resize: 1.0 as at full size.
    assert lpips.distance(constant(0.25, 5, 7), constant(0.75, 5, 7)) == pytest.approx(1.0, abs=1e-6)
    gen = torch.Generator().manual_seed(2)
    a, b = torch.rand(5, 7, 3, generator=gen), torch.rand(5, 7, 3, generator=gen)

    def resized(x: torch.Tensor) -> torch.Tensor:
        chw = x.permute(2, 0, 1)[None]
        return F.interpolate(chw, size=(8, 8), mode="bilinear", align_corners=False)

    expected = float(((2 * resized(a) - 2 * resized(b)) ** 2).mean())
    assert expected != pytest.approx(float(((2 * a - 2 * b) ** 2).mean()), rel=1e-3)  # the resize shows
    assert lpips.distance(a, b) == pytest.approx(expected, rel=1e-5)


def test_only_the_fixed_dim_is_resized(tmp_path: Path) -> None:
    lpips = LpipsOnnx(distance_model(tmp_path / "lpips.onnx", shape=[1, 3, 8, "width"]))
    assert lpips.size == (8, None)
    x = lpips.preprocess(constant(0.25, 5, 7))
    assert x.shape == (1, 3, 8, 7) and x.dtype.name == "float32"
    assert float(abs(x + 0.5).max()) < 1e-6  # 0.25 * 2 - 1


def test_images_of_different_sizes_are_refused(tmp_path: Path) -> None:
    lpips = LpipsOnnx(distance_model(tmp_path / "lpips.onnx"))
    with pytest.raises(ValueError, match="one size"):
        lpips.distance(constant(0.5, 6, 9), constant(0.5, 6, 8))
    with pytest.raises(ValueError, match=r"RGB image \[H, W, 3\]"):
        lpips.distance(torch.zeros(6, 9), torch.zeros(6, 9))


# Errors


def test_error_types() -> None:
    assert issubclass(LpipsModelError, Scar3dError) and issubclass(LpipsModelError, ValueError)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LpipsModelError, match="LPIPS ONNX file not found") as err:
        LpipsOnnx(tmp_path / "nope.onnx")
    assert "two float32 inputs [1, 3, H, W] in [-1, 1]" in str(err.value)  # says what is expected


def test_a_text_file_is_not_a_model(tmp_path: Path) -> None:
    path = tmp_path / "lpips.onnx"
    path.write_text("alex.pth: these are torch weights, not an ONNX graph\n")
    with pytest.raises(LpipsModelError, match="could not be loaded as an ONNX model") as err:
        LpipsOnnx(path)
    assert "torch.onnx.export" in str(err.value)  # says what to do


def test_a_model_with_one_input_is_refused(tmp_path: Path) -> None:
    with pytest.raises(LpipsModelError, match=r"not an LPIPS model: 1 inputs instead of 2") as err:
        LpipsOnnx(one_input_model(tmp_path / "one.onnx"))
    assert r"x [1, 3, height, width] tensor(float)" in str(err.value)
    assert "expected two float32 inputs" in str(err.value)


def test_a_grey_input_is_refused(tmp_path: Path) -> None:
    with pytest.raises(LpipsModelError, match=r"input in0 \[1, 1, h, w\] tensor\(float\) is not float32"):
        LpipsOnnx(distance_model(tmp_path / "grey.onnx", shape=[1, 1, "h", "w"]))


def test_an_output_of_more_than_one_value_is_refused(tmp_path: Path) -> None:
    with pytest.raises(LpipsModelError, match=r"output dist \[1, 3, 4, 4\] tensor\(float\) is not one"):
        LpipsOnnx(distance_model(tmp_path / "fixed.onnx", shape=[1, 3, 4, 4], reduce=False))
    lpips = LpipsOnnx(distance_model(tmp_path / "dynamic.onnx", reduce=False))  # shape known at run time
    with pytest.raises(LpipsModelError, match=r"returned an output of shape \[1, 3, 6, 9\]"):
        lpips.distance(constant(0.25), constant(0.75))


def test_missing_onnxruntime(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = distance_model(tmp_path / "lpips.onnx")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import onnxruntime raises ImportError
    with pytest.raises(BackendUnavailableError, match="pip install onnxruntime"):
        LpipsOnnx(path)


# The update evaluation


def _views() -> tuple[Any, list[Any], list[torch.Tensor], list[torch.Tensor]]:
    """A small scene, two cameras, grey photos and empty change masks."""
    from scar3d_core.scene.random_scene import default_camera, surface_scene

    cams = [default_camera(24, 16), default_camera(24, 16, fov_x_deg=50.0)]
    model = surface_scene(200, cams[0])
    photos = [torch.full((16, 24, 3), 0.5) for _ in cams]
    changes = [torch.zeros(16, 24, dtype=torch.bool) for _ in cams]
    return model, cams, photos, changes


def _by_hand(model: Any, cams: list[Any], photos: list[torch.Tensor]) -> list[float]:
    """The test model's distance per view: mean((2 r - 1 - (2 p - 1))^2) = 4 mean((r - p)^2)."""
    from scar3d_core.eval.update_eval import UpdateEvalConfig
    from scar3d_core.render import rasterize

    raster = UpdateEvalConfig().update.raster
    out = []
    for cam, photo in zip(cams, photos, strict=True):
        with torch.no_grad():
            render = rasterize(model, cam, config=raster).color.clamp(0, 1)
        out.append(4 * float(((render - photo) ** 2).mean()))
    return out


def test_score_model_adds_lpips_only_when_the_config_names_a_file(tmp_path: Path) -> None:
    from scar3d_core.eval.update_eval import UpdateEvalConfig, score_model

    model, cams, photos, changes = _views()
    path = distance_model(tmp_path / "lpips.onnx")
    without = score_model(model, cams, photos, changes, UpdateEvalConfig())
    with_lpips = score_model(model, cams, photos, changes, UpdateEvalConfig(lpips_model=str(path)))
    assert "lpips" not in without
    per_view = _by_hand(model, cams, photos)
    assert per_view[0] != pytest.approx(per_view[1], rel=1e-3)  # so that the mean is a real check
    assert with_lpips["lpips"] == pytest.approx(sum(per_view) / 2, rel=1e-5)
    assert {k: v for k, v in with_lpips.items() if k != "lpips"} == without


def test_evaluate_update_opens_the_file_once_and_says_which(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import scar3d_core.eval.update_eval as update_eval

    model, cams, photos, changes = _views()
    scene = SimpleNamespace(
        splits={"test": ["a"], "walk": ["b"]},
        image=dict(zip("ab", photos, strict=True)).__getitem__,
        masks=lambda name: (changes[0], changes[0]),
    )
    bundle, detection = SimpleNamespace(model=model), SimpleNamespace(views=[])
    cameras = dict(zip("ab", cams, strict=True))
    opened: list[Path] = []

    class CountingLpips(LpipsOnnx):
        def __init__(self, path: str | Path) -> None:
            opened.append(Path(path))
            super().__init__(path)

    monkeypatch.setattr(update_eval, "LpipsOnnx", CountingLpips)
    path = distance_model(tmp_path / "lpips.onnx")
    cfg = update_eval.UpdateEvalConfig(rows=("baseline",), lpips_model=str(path))
    out = update_eval.evaluate_update(bundle, scene, cameras, detection, [], cfg)  # type: ignore[arg-type]
    assert opened == [path]  # once for the test and the walk views
    assert str(path) in out["lpips"] and "not computed" not in out["lpips"]
    test_view, walk_view = _by_hand(model, cams, photos)
    assert out["scores"]["baseline"]["lpips"] == pytest.approx(test_view, rel=1e-5)
    assert out["walk_scores"]["baseline"]["lpips"] == pytest.approx(walk_view, rel=1e-5)

    plain = update_eval.UpdateEvalConfig(rows=("baseline",))
    out = update_eval.evaluate_update(bundle, scene, cameras, detection, [], plain)  # type: ignore[arg-type]
    assert out["lpips"].startswith("not computed") and len(opened) == 1
    assert "lpips" not in out["scores"]["baseline"] and "lpips" not in out["walk_scores"]["baseline"]
    wrong = update_eval.UpdateEvalConfig(rows=("baseline",), lpips_model=str(tmp_path / "nope.onnx"))
    with pytest.raises(LpipsModelError, match="not found"):
        update_eval.evaluate_update(bundle, scene, cameras, detection, [], wrong)  # type: ignore[arg-type]


def _update(psnr: float, lpips: float | None, note: str) -> dict[str, Any]:
    row = {"psnr": psnr, "ssim": 0.9, "crop_psnr": 21.0, "unchanged_psnr": 25.0}
    if lpips is not None:
        row["lpips"] = lpips
    return {"scores": {"ours": row}, "seconds": {"ours": 30.0}, "lpips": note, "second_batch_objects": 0,
            "second_batch_objects_on_baseline": 1}  # fmt: skip


def _suite_result(updates: list[dict[str, Any]]) -> dict[str, Any]:
    from scar3d_core.eval.suite import _mean, _update_means

    scored = {
        "views": 8,
        "label_accuracy": 1.0,
        "precision": 0.5,
        "recall": 0.5,
        "f1": 0.5,
        "iou": 0.25,
        "seconds": 1.0,
    }
    scenarios = {f"room0_insert{i + 1}": {"registered": 8, "photos": 8, "full": scored, "update": u}
                 for i, u in enumerate(updates)}  # fmt: skip
    return {"rows": ["full"], "scenarios": scenarios, "means": {"full": _mean([scored])},
            "single": {"full": _mean([scored])}, "update_means": _update_means(updates)}  # fmt: skip


def test_the_results_table_gives_lpips_where_computed_and_the_note_otherwise() -> None:
    from scar3d_core.eval.suite import markdown
    from scar3d_core.eval.update_eval import LPIPS_FROM, LPIPS_NOTE

    note = LPIPS_FROM.format(path="/models/lpips_alex.onnx")
    text = markdown(_suite_result([_update(24.0, 0.1, note), _update(26.0, 0.3, note)]))
    assert "(LPIPS computed with the ONNX network /models/lpips_alex.onnx):" in text
    assert "| row | PSNR | SSIM | LPIPS | crop PSNR |" in text
    assert "| ours (local update) | 25.00 | 0.900 | 0.200 | 21.00 | 25.00 | 30 |" in text  # the means

    text = markdown(_suite_result([_update(24.0, None, LPIPS_NOTE)]))
    assert "(LPIPS not computed: LPIPS needs pretrained network weights" in text
    assert "| row | PSNR | SSIM | crop PSNR |" in text and "LPIPS |" not in text
    assert "| ours (local update) | 24.00 | 0.900 | 21.00 | 25.00 | 30 |" in text


# The command line

runner = CliRunner()


def test_eval_lpips_model_errors_come_before_any_work(tmp_path: Path) -> None:
    from scar3d_core.cli import app

    text = tmp_path / "lpips.onnx"
    text.write_text("not a model\n")
    work = tmp_path / "work"
    args = ["eval", "--suite", "smoke", "--work", str(work), "--lpips-model", str(text)]
    result = runner.invoke(app, args + ["--update"])
    assert result.exit_code == 2 and "could not be loaded as an ONNX model" in result.output, result.output
    result = runner.invoke(app, args)  # no --update to score with it
    assert result.exit_code == 2 and "--lpips-model needs --update" in result.output, result.output
    assert not work.exists()
