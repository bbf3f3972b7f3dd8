import math

from scar3d_core.eval.suite import _mean, markdown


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
