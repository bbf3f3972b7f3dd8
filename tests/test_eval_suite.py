import math
from pathlib import Path

from scar3d_core.eval.suite import _baseline_build, _mean, baselines_line, markdown


def _scores(f1: float) -> dict[str, float]:
    return {
        "precision": f1,
        "recall": f1,
        "f1": f1,
        "iou": f1 / 2,
        "label_accuracy": float("nan"),
        "seconds": 1.0,
    }


def test_markdown_lists_every_row_and_scenario_with_means() -> None:
    result = {
        "rows": ["2d", "full"],
        "scenarios": {
            "room0_insert1": {"registered": 8, "photos": 8, "2d": _scores(0.2), "full": _scores(0.6)},
            "room1_remove2": {"registered": 7, "photos": 8, "2d": _scores(0.4), "full": _scores(0.8)},
        },
    }
    result["means"] = {r: _mean([e[r] for e in result["scenarios"].values()]) for r in result["rows"]}
    result["single"] = {r: _mean([result["scenarios"]["room0_insert1"][r]]) for r in result["rows"]}
    assert math.isclose(result["means"]["full"]["f1"], 0.7) and math.isnan(
        result["means"]["full"]["label_accuracy"]
    )
    text = markdown(result)
    assert "| SCaR-3D (ours) | 0.700 | 0.350 |" in text and "0.724 / 0.650" in text
    assert "| room1_remove2 | 7/8 | 0.40 / 0.20 | 0.80 / 0.40 |" in text


def test_control_batches_and_update_rows_get_their_own_tables() -> None:
    from scar3d_core.eval.suite import _update_means

    control = {"false_positive_rate": 0.001, "views": 0, "objects": [], **_scores(0.0)}
    scored = {"views": 8, **_scores(0.5)}
    update = {
        "scores": {
            "baseline": {"psnr": 20.0, "ssim": 0.8, "crop_psnr": 15.0, "unchanged_psnr": 25.0},
            "ours": {"psnr": 24.0, "ssim": 0.9, "crop_psnr": 21.0, "unchanged_psnr": 25.1},
        },  # fmt: skip
        "walk_scores": {
            "baseline": {"psnr": 27.0, "ssim": 0.85, "unchanged_psnr": 27.5},
            "ours": {"psnr": 27.5, "ssim": 0.86, "crop_psnr": 22.0, "unchanged_psnr": 27.5},
        },  # fmt: skip
        "seconds": {"baseline": 0.0, "ours": 30.0},
        "second_batch_objects": 0,
        "second_batch_objects_on_baseline": 2,
    }
    result = {
        "rows": ["full"],
        "scenarios": {
            "room0_none": {"registered": 8, "photos": 8, "full": control},
            "room0_insert1": {"registered": 8, "photos": 8, "full": scored, "update": update},
        },
    }
    result["means"] = {"full": _mean([scored])}
    result["single"] = {"full": _mean([scored])}
    result["update_means"] = _update_means([update])
    result["update_walk_means"] = _update_means([update], "walk_scores")
    text = markdown(result)
    assert "| room0_none | 8/8 | 0.10% / 0 |" in text
    assert "| room0_insert1 | 8/8 | 0.50 / 0.25 |" in text
    assert "| ours (local update) | 24.00 | 0.900 | 21.00 | 25.10 | 30 | 30.30 / 0.939 |" in text
    walk = text.split("held-out walk views", 1)[1]
    assert "| ours (local update) | 27.50 | 0.860 | 22.00 | 27.50 | 30 | 30.30 / 0.939 |" in walk
    assert "| G_pre (no update) | 27.00 | 0.850 | nan | 27.50 | 0 |" in walk
    assert "0.0 change objects per scenario (against G_pre: 2.0)" in text


def test_object_labels_follow_the_majority_of_their_pixels() -> None:
    import numpy as np

    from scar3d_core.eval.detection import object_label_accuracy

    owner = np.full((4, 4), -1)
    owner[0, :3] = 1  # object 1: 3 pixels, 2 of them in the ground-truth addition
    owner[3, :2] = 2  # object 2: outside any ground truth, not judged
    ga = np.zeros((4, 4), bool)
    ga[0, :2] = True
    gr = np.zeros((4, 4), bool)
    gr[0, 2] = True
    assert object_label_accuracy([owner], {1: "addition", 2: "removal"}, [ga], [gr]) == (1, 1)
    assert object_label_accuracy([owner], {1: "removal", 2: "removal"}, [ga], [gr]) == (0, 1)


def test_a_control_suite_prints_only_the_control_table() -> None:
    control = {"false_positive_rate": 0.0, "views": 0, "objects": [], **_scores(0.0)}
    result = {"rows": ["full"], "scenarios": {"room1_none": {"registered": 8, "photos": 8, "full": control}}}
    text = markdown(result)
    assert text.startswith("Control batches") and "| room1_none | 8/8 | 0.00% / 0 |" in text
    assert "| method |" not in text


def test_stage_seconds_are_averaged_per_row_and_tabled() -> None:
    from scar3d_core.eval.suite import _stage_means

    entries = [
        {"register_seconds": 10.0, "full": {"stages": {"render_encode": 1.0, "voting": 2.0}}},
        {"register_seconds": 20.0, "full": {"stages": {"render_encode": 3.0, "residual": 4.0}}},
    ]
    means = _stage_means(entries, ["full"])
    assert means["full"] == {"render_encode": 2.0, "voting": 1.0, "residual": 2.0}  # a missing stage took 0 s
    assert means["registration"] == {"register": 15.0}
    control = {"false_positive_rate": 0.0, "views": 0, "objects": [], **_scores(0.0)}
    result = {"rows": ["full"], "scenarios": {"room1_none": {"registered": 8, "photos": 8, "full": control}},
              "stage_means": means}  # fmt: skip
    text = markdown(result)
    assert "registration, shared by the rows: 15.0 s" in text
    assert (
        "| method | render_encode | voting | residual |" in text
        and "| SCaR-3D (ours) | 2.00 | 1.00 | 2.00 |" in text
    )


def test_the_results_say_how_each_baseline_was_trained(tmp_path: Path) -> None:
    import json

    bundle = tmp_path / "room0"
    bundle.mkdir()
    build = {"registered": 57, "images": 60, "sfm_seconds": 70.0, "train_seconds": 330.2, "iterations": 1209}
    (bundle / "manifest.json").write_text(json.dumps({"format": "x", "build": build}))
    record = _baseline_build(bundle)
    assert record == {"iterations": 1209, "train_seconds": 330.2, "registered": 57, "images": 60}
    (tmp_path / "imported").mkdir()
    (tmp_path / "imported" / "manifest.json").write_text(json.dumps({"format": "x"}))
    result = {"baselines": {"room0": record, "room1": _baseline_build(tmp_path / "imported")}}
    assert baselines_line(result) == "Baselines: room0 1209 iterations in 330 s (57/60 photos)."
    assert baselines_line({"baselines": {}}) == "" and baselines_line({}) == ""
    table = {
        "rows": ["full"],
        "scenarios": {"room0_insert1": {"registered": 8, "photos": 8, "full": _scores(0.5)}},
    }
    table["means"] = table["single"] = {"full": _mean([_scores(0.5)])}
    assert "Baselines: room0 1209 iterations" in markdown({**table, **result})
    assert "Baselines:" not in markdown(table)


def _run(f1s: dict[str, float], build: int) -> dict[str, object]:
    """A one-build result of the full row over scenarios with these F1s (room0 iterations = 1000 + build)."""
    scenarios = {n: {"registered": 8, "photos": 8, "full": _scores(f1)} for n, f1 in f1s.items()}
    return {
        "suite": "standard",
        "rows": ["full"],
        "scenarios": scenarios,
        "means": {"full": _mean([e["full"] for e in scenarios.values()])},
        "single": {"full": _mean([e["full"] for n, e in scenarios.items() if n.endswith("1")])},
        "baselines": {"room0": {"iterations": 1000 + build}},
        "build": build,
    }


def test_several_builds_give_each_figure_its_mean_and_spread() -> None:
    from scar3d_core.eval.suite import combine_builds

    runs = [
        _run({"room0_insert1": 0.2, "room0_remove2": 0.6}, 0),
        _run({"room0_insert1": 0.6, "room0_remove2": 0.6}, 1),
    ]
    result = combine_builds(runs)
    f1 = result["spread"]["full"]["f1"]
    assert math.isclose(f1["mean"], 0.5) and math.isclose(f1["sd"], 0.1) and f1["values"] == [0.4, 0.6]
    single = result["spread"]["full"]["single_f1"]
    assert math.isclose(single["mean"], 0.4) and math.isclose(single["sd"], 0.2)
    assert result["per_scenario"]["room0_insert1"]["full"] == [0.2, 0.6]
    text = markdown(result)
    assert "Mean over 2 builds" in text
    assert "| SCaR-3D (ours) | 0.500 +- 0.100 | 0.250 +- 0.050 |" in text and "| 0.400 / 0.600 |" in text
    assert "| room0_insert1 | 8/8 / 8/8 | 0.20 / 0.60 (0.40) |" in text
    assert "Build 0: Baselines: room0 1000 iterations." in text and "Build 1: Baselines: room0 1001" in text


def test_control_batches_of_several_builds_are_listed_per_build() -> None:
    from scar3d_core.eval.suite import combine_builds

    runs = []
    for fpr, objects in [(0.0, []), (0.004, [{"id": 1}])]:
        control = {"false_positive_rate": fpr, "views": 0, "objects": objects, **_scores(0.0)}
        runs.append({"suite": "nochange", "rows": ["full"], "scenarios": {"room1_none": {
            "registered": 8, "photos": 8, "full": control}}, "means": {"full": _mean([])},
            "single": {"full": _mean([])}, "baselines": {}})  # fmt: skip
    text = markdown(combine_builds(runs))
    assert text.startswith("Control batches") and "| room1_none | 8/8 / 8/8 | 0.00% / 0 ; 0.40% / 1 |" in text
    assert "Mean over" not in text


def test_build_k_trains_its_own_baseline_with_seed_k(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import pytest

    import scar3d_core.eval.suite as suite_module
    import scar3d_core.pipeline as pipeline

    built = []

    class Built(Exception):
        pass

    def fake_build(images: Path, out: Path, config, site: str = "") -> None:  # type: ignore[no-untyped-def]
        built.append((out.name, config.train.seed, config.train.iterations))
        raise Built

    def fake_generate(folder: Path, config) -> None:  # type: ignore[no-untyped-def]
        folder.mkdir(parents=True)
        (folder / "changes.json").write_text("[]")

    monkeypatch.setattr(pipeline, "build_baseline", fake_build)
    monkeypatch.setattr(suite_module, "generate_scenario", fake_generate)
    for build in (0, 2):
        with pytest.raises(Built):
            suite_module.evaluate_suite("smoke", tmp_path, ("full",), None, iterations=77, build=build)
    assert built == [("room0", 0, 77), ("room0.build2", 2, 77)]
    with pytest.raises(ValueError, match="at least 1"):
        suite_module.evaluate_builds(0, "smoke", tmp_path)


def test_each_finished_build_is_written_before_the_next_starts(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """`evaluate_builds` keeps every finished build's run on disk: an interrupted run keeps them."""
    import json

    import pytest

    import scar3d_core.eval.suite as suite_module

    class Stopped(Exception):
        pass

    def fake_suite(suite: str, work: Path, build: int = 0, **kwargs):  # type: ignore[no-untyped-def]
        if build == 2:
            assert json.loads((work / "results.build1.json").read_text())["build"] == 1
            raise Stopped
        return _run({"room0_insert1": 0.2 + 0.4 * build}, build)

    monkeypatch.setattr(suite_module, "evaluate_suite", fake_suite)
    with pytest.raises(Stopped):
        suite_module.evaluate_builds(3, "standard", tmp_path)
    kept = [json.loads((tmp_path / f"results.build{k}.json").read_text()) for k in (0, 1)]
    assert [r["scenarios"]["room0_insert1"]["full"]["f1"] for r in kept] == [0.2, pytest.approx(0.6)]
    assert not (tmp_path / "results.build2.json").exists()
    one = suite_module.evaluate_builds(1, "standard", tmp_path / "one")
    assert one["build"] == 0 and not (tmp_path / "one").exists()
