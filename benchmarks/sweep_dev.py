"""Compare detection configurations on the path-traced dev scene, on one registration per scenario.

`score_cli_suite.py` (../shared/tools) runs `scar3d detect` as a user would, so every run registers
the batch again and two runs differ by their registrations as well as by their settings. This
script registers each scenario's photos once against a bundle (kept in `WORK/registrations/`, reused
while the bundle's manifest is unchanged), detects with every configuration on those views, and
scores the masks as the tool does: per photo precision, recall, F1 and IoU of addition | removal
against the ground truth (a photo that did not register scores 0), averaged per scenario; the
label agreement on the changed pixels found; the single-object scenarios' mean F1.

    python benchmarks/sweep_dev.py --suite ../shared/data/blender_dev/scene2 --bundle W/scene2/bundle \\
        --work /tmp/dev --config stride4='{"local_stats": {"stride": 4}}' [--config NAME=JSON ...]

The bundle is the one `score_cli_suite.py --work W` builds (`W/scene2/bundle`). The default
configuration runs first unless `--no-default`. Prints each scenario's scores per configuration and
the means; writes `WORK/sweep_dev.json`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

import scar3d_core.colmap_import  # noqa: F401 - cv2 before pycolmap
from scar3d_core.configio import config_from_dict
from scar3d_core.detect import DetectConfig
from scar3d_core.eval.detection import batch_scores
from scar3d_core.pipeline import detect_registered
from scar3d_core.scene.bundle import load_bundle

SCORE_KEYS = ("precision", "recall", "f1", "iou")


def _truth(folder: Path, stem: str, kind: str) -> np.ndarray:
    """The ground-truth mask [H, W] bool of one photo (`kind`: addition or removal)."""
    return np.array(Image.open(folder / "gt" / f"{stem}_{kind}.png").convert("L")) > 0


def score_views(
    names: list[str], predicted: dict[str, tuple[np.ndarray, np.ndarray]], folder: Path
) -> dict[str, float]:
    """`eval.detection.batch_scores` over the photos `names` of a scenario folder (the tool's
    scores); `predicted`: photo name -> (addition, removal) [H, W] bool (missing: nothing masked)."""
    stems = [Path(name).stem for name in names]
    gt_add = [_truth(folder, stem, "addition") for stem in stems]
    gt_rem = [_truth(folder, stem, "removal") for stem in stems]
    empty = [np.zeros_like(g) for g in gt_add]
    pred = [predicted.get(name, (e, e)) for name, e in zip(names, empty, strict=True)]
    s = batch_scores([a for a, _ in pred], [r for _, r in pred], gt_add, gt_rem)
    return {
        "precision": s.precision,
        "recall": s.recall,
        "f1": s.f1,
        "iou": s.iou,
        "labels": s.label_accuracy,
    }


def main() -> None:
    from sweep_detect import cached_registrations, parse_config

    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=formatter)
    parser.add_argument("--suite", type=Path, required=True, help="the dev scene folder (pre/ and scenarios)")
    parser.add_argument("--bundle", type=Path, required=True, help="a baseline bundle of the scene")
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--config", action="append", default=[], help="NAME=JSON or NAME=FILE.json")
    parser.add_argument("--no-default", action="store_true", help="leave the default configuration out")
    parser.add_argument("--scenarios", default="", help="comma-separated scenario names (default: all)")
    args = parser.parse_args()
    configs: dict[str, dict[str, Any]] = {} if args.no_default else {"default": {}}
    configs.update(parse_config(text) for text in args.config)
    if not configs:
        raise SystemExit("no configuration to run: give --config or leave out --no-default")
    bundle = load_bundle(args.bundle)
    wanted = set(filter(None, args.scenarios.split(",")))
    scenarios = sorted(d.name for d in args.suite.iterdir() if d.is_dir() and d.name != "pre"
                       and (not wanted or d.name in wanted))  # fmt: skip
    results: dict[str, dict[str, dict[str, float]]] = {c: {} for c in configs}
    for scenario in scenarios:
        folder = args.suite / scenario
        images = folder / "images"
        names = sorted(p.name for p in images.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
        regs = cached_registrations(args.bundle, images, args.work / "registrations" / f"{scenario}.pt")
        registered = sum(1 for r in regs if r.registered and r.camera is not None)
        for name, data in configs.items():
            t0 = time.perf_counter()
            detection, _ = detect_registered(bundle, regs, images, config_from_dict(DetectConfig, data))
            predicted = {v.name: (v.addition.numpy(), v.removal.numpy()) for v in detection.views}
            s = score_views(names, predicted, folder)
            s |= {"objects": len(detection.objects), "registered": registered, "photos": len(regs),
                  "seconds": time.perf_counter() - t0}  # fmt: skip
            results[name][scenario] = s
            print(f"{scenario} {name}: F1 {s['f1']:.3f} IoU {s['iou']:.3f} P {s['precision']:.3f} "
                  f"R {s['recall']:.3f} labels {s['labels']:.3f} objects {s['objects']} "
                  f"({registered}/{len(regs)} registered, {s['seconds']:.0f} s)", flush=True)  # fmt: skip
    means = {}
    for name, per in results.items():
        single = [s["f1"] for n, s in per.items() if n.endswith("1")]
        means[name] = {k: float(np.mean([s[k] for s in per.values()])) for k in SCORE_KEYS}
        means[name]["labels"] = float(np.nanmean([s["labels"] for s in per.values()]))
        means[name]["single_f1"] = float(np.mean(single)) if single else float("nan")
        m = means[name]
        print(
            f"{name}: F1 {m['f1']:.3f} IoU {m['iou']:.3f} single {m['single_f1']:.3f} "
            f"labels {m['labels']:.3f}"
        )
    args.work.mkdir(parents=True, exist_ok=True)
    out = args.work / "sweep_dev.json"
    out.write_text(json.dumps({"configs": configs, "scenarios": results, "means": means}, indent=1))
    print(f"results in {out}")


if __name__ == "__main__":
    main()
