"""Compare detection configurations on the same registrations of the synthetic suites.

Each scenario's post photos are registered once against its room's baseline (the layout and the
baselines of `scar3d eval`: `WORK/suite/<scenario>`, `WORK/bundles/<room>`, built here when
missing) and the registrations are kept in `WORK/registrations/<scenario>.pt`, so a later sweep on
the same baselines detects again without registering again. Every configuration then runs the full
method on the same registered views. Registration and training are not bit-reproducible, so this is
the fair way to compare two configurations on one build: a second `scar3d eval` run would move
every figure with the registrations.

    python benchmarks/sweep_detect.py --work /tmp/W --iterations 1500 \\
        --config novelty='{"difference": {"render_novelty": true}}' [--config name=file.json ...] \\
        [--suite standard --suite nochange] [--scenarios room0_insert1,...] [--out sweep.json]

The default configuration runs first (named `default`; `--no-default` leaves it out: detection on
the same registrations gives the same masks, so an earlier sweep's figures still hold). With
`--truth-masks` one more configuration, `truth-masks`, runs the default's 3D stages on the
ground-truth masks as M (`detect_changes(change_masks=...)`): what the 2D difference costs. Prints per
scenario the F1 of each configuration, the means over the scenarios with a change, the
single-object mean, and for the control batches (no change) the share of their pixels masked and
the change objects found.

With `--update NAME=JSON` (UpdateConfig fields; repeatable), the first configuration's detection
of each scenario is also turned into a scene update with each update configuration and scored on
the scenario's held-out test and walk views (`eval/update_eval.py`, the baseline and our update;
with `--compare` also Post-on-Pre and Mixed, once, beside the first update configuration);
`--update-from NAME` takes that detection from another configuration, e.g. `truth-masks`: how
far the update gets when detection is exact.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image

import scar3d_core.colmap_import  # noqa: F401 - cv2 before pycolmap
from scar3d_core.configio import config_from_dict
from scar3d_core.detect import DetectConfig, detect_changes
from scar3d_core.detect.detect import DetectionResult
from scar3d_core.detect.reference import BaselinePhotos
from scar3d_core.eval.suite import UPDATE_ROWS, ensure_baseline, score_detection
from scar3d_core.eval.update_eval import UpdateEvalConfig, evaluate_update
from scar3d_core.scene.bundle import Bundle, load_bundle
from scar3d_core.scene.imageio import load_image
from scar3d_core.sfm.localize import Registration
from scar3d_core.synthetic import generate_scenario, get_suite
from scar3d_core.update import UpdateConfig

MEAN_KEYS = ("f1", "iou", "precision", "recall", "label_accuracy")
TRUTH = "truth-masks"
"""The configuration that feeds the default's 3D stages the ground-truth masks as M."""


def parse_config(text: str, cls: type = DetectConfig) -> tuple[str, dict[str, Any]]:
    """`name=JSON` or `name=file.json` -> (name, the `cls` fields that differ)."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise SystemExit(f"--config {text!r}: expected NAME=JSON or NAME=FILE")
    path = Path(value)
    data = json.loads(path.read_text() if path.suffix == ".json" and path.exists() else value)
    config_from_dict(cls, data, f"--config {name}")  # fail now on a wrong field
    return name, data


def _manifest_hash(bundle_dir: Path) -> str:
    return hashlib.sha256((bundle_dir / "manifest.json").read_bytes()).hexdigest()


def cached_registrations(bundle_dir: Path, images: Path, cache: Path) -> list[Registration]:
    """The batch's registrations against the bundle, from `cache` when it was made against this
    very bundle (its manifest's hash), else registered now and kept there."""
    from scar3d_core.pipeline import register_batch

    key = _manifest_hash(bundle_dir)
    if cache.exists():
        saved = torch.load(cache, weights_only=False)
        if saved.get("bundle") == key:
            return saved["registrations"]
    regs = register_batch(bundle_dir, images)
    cache.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"bundle": key, "registrations": regs}, cache)
    return regs


def _truth(folder: Path, name: str, kind: str) -> np.ndarray:
    """The ground-truth mask `[H, W]` bool of one post photo (`kind`: addition or removal)."""
    return np.array(Image.open(folder / "post" / "masks" / f"{Path(name).stem}_{kind}.png")) > 0


def run_updates(
    bundle: Bundle,
    folder: Path,
    detection: DetectionResult,
    photos: list[torch.Tensor],
    updates: dict[str, dict[str, Any]],
    compare: bool = False,
) -> dict[str, Any]:
    """`evaluate_update` (the baseline and our update; with `compare` Post-on-Pre and Mixed too,
    with the first) of one scenario's detection with each update configuration: {name: result}.
    `photos`: the post photos [H, W, 3] of its views."""
    from scar3d_core.pipeline import cameras_into_bundle_frame
    from scar3d_core.synthetic import load_scene

    scene = load_scene(folder)
    mapped = cameras_into_bundle_frame(bundle, scene.cameras)
    out = {}
    for k, (name, data) in enumerate(updates.items()):  # G_pre (and its second batch) once, with the first
        rows: tuple[str, ...] = ("ours",)
        if k == 0:
            rows = ("baseline", "ours", *COMPARE_ROWS) if compare else ("baseline", "ours")
        cfg = UpdateEvalConfig(update=config_from_dict(UpdateConfig, data), rows=rows)
        u = evaluate_update(bundle, scene, mapped, detection, photos, cfg)
        u.pop("lpips", None)
        out[name] = u
        test, walk = u["scores"]["ours"], u.get("walk_scores", {}).get("ours", {})
        print(f"{folder.name} update {name}: test {test['psnr']:.2f} dB crop {test.get('crop_psnr', 0):.2f} "
              f"walk {walk.get('psnr', 0):.2f} crop {walk.get('crop_psnr', 0):.2f} second batch "
              f"{u.get('second_batch_objects')} ({u['seconds']['ours']:.0f} s)", flush=True)  # fmt: skip
    return out


def sweep(
    work: Path,
    suites: list[str],
    configs: dict[str, dict[str, Any]],
    scenarios: list[str] | None,
    iterations: int | None,
    minutes: float | None,
    build: int,
    updates: dict[str, dict[str, Any]] | None = None,
    compare: bool = False,
    update_from: str | None = None,
) -> dict[str, Any]:
    """{'scenarios': {name: {config: scores}}, 'means', 'single', 'controls'} (`score_detection`'s
    scores; a control is a batch whose views hold no change), and with `updates` 'updates':
    {name: {update config: evaluate_update's result}}, from the detection of `update_from`
    (default: the first configuration). A configuration named `TRUTH` gets the ground-truth
    masks as M."""
    update_from = update_from or next(iter(configs))
    if update_from not in configs:
        raise SystemExit(f"--update-from {update_from!r}: not one of the configurations {', '.join(configs)}")

    out: dict[str, Any] = {"configs": configs, "scenarios": {}}
    for suite in suites:
        for name, scenario in get_suite(suite).items():
            if scenarios and name not in scenarios:
                continue
            folder = work / "suite" / name
            if not (folder / "changes.json").exists():
                print(f"{name}: generating", flush=True)
                generate_scenario(folder, scenario)
            bundle_dir = ensure_baseline(work, name, build, minutes, iterations, print)
            bundle = load_bundle(bundle_dir)
            photos = BaselinePhotos.of_bundle(bundle)
            cache = work / "registrations" / f"{bundle_dir.name}.{name}.pt"
            regs = cached_registrations(bundle_dir, folder / "post" / "images", cache)
            good = [r for r in regs if r.registered and r.camera is not None]
            views = [(r.camera, load_image(folder / "post" / "images" / r.name)) for r in good]
            gt_add = [_truth(folder, r.name, "addition") for r in good]
            gt_rem = [_truth(folder, r.name, "removal") for r in good]
            entry: dict[str, Any] = {"registered": len(good), "photos": len(regs)}
            truth = [torch.from_numpy(a | r) for a, r in zip(gt_add, gt_rem, strict=True)]
            for cname, data in configs.items():
                cfg = config_from_dict(DetectConfig, data)
                t0 = time.perf_counter()
                masks = truth if cname == TRUTH else None
                result = detect_changes(bundle.model, views, cfg, baseline_photos=photos, change_masks=masks)
                s = score_detection(result, gt_add, gt_rem, time.perf_counter() - t0)
                entry[cname] = s
                masked = 100 * s["false_positive_rate"]
                print(f"{name} {cname}: F1 {s['f1']:.3f} IoU {s['iou']:.3f} P {s['precision']:.3f} "
                      f"R {s['recall']:.3f} objects {len(s['objects'])} masked {masked:.2f}% "
                      f"({s['seconds']:.0f} s)", flush=True)  # fmt: skip
                if cname == update_from and updates and s["views"] > 0:
                    photos_post = [p for _, p in views]
                    out.setdefault("updates", {})[name] = run_updates(
                        bundle, folder, result, photos_post, updates, compare
                    )
            out["scenarios"][name] = entry
    scored = {n: e for n, e in out["scenarios"].items() if e[next(iter(configs))]["views"] > 0}
    controls = {n: e for n, e in out["scenarios"].items() if n not in scored}
    out["means"] = {c: {k: float(np.nanmean([e[c][k] for e in scored.values()])) for k in MEAN_KEYS}
                    for c in configs} if scored else {}  # fmt: skip
    single = [e for n, e in scored.items() if n.endswith("1")]
    out["single"] = {c: float(np.mean([e[c]["f1"] for e in single])) for c in configs} if single else {}
    out["controls"] = {
        n: {c: {"masked": e[c]["false_positive_rate"], "objects": len(e[c]["objects"])} for c in configs}
        for n, e in controls.items()
    }
    return out


def markdown(result: dict[str, Any]) -> str:
    configs = list(result["configs"])
    lines = ["| scenario | " + " | ".join(configs) + " |", "|---|" + "---|" * len(configs)]
    for name, entry in result["scenarios"].items():
        if name in result["controls"]:
            control = result["controls"][name]
            cells = [f"{100 * control[c]['masked']:.2f}% / {control[c]['objects']}" for c in configs]
        else:
            cells = [f"{entry[c]['f1']:.3f}" for c in configs]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    means, single = result["means"], result["single"]
    for key in MEAN_KEYS if means else ():
        lines.append(f"| mean {key} | " + " | ".join(f"{means[c][key]:.3f}" for c in configs) + " |")
    if single:
        lines.append("| single-object F1 | " + " | ".join(f"{single[c]:.3f}" for c in configs) + " |")
    lines += update_markdown(result.get("updates", {}))
    return "\n".join(lines)


UPDATE_KEYS = ("psnr", "crop_psnr", "unchanged_psnr")
"""The update scores the sweep reports, on the test and on the walk views."""
COMPARE_ROWS = ("post_on_pre", "mixed")
"""The comparison rows `--compare` adds (`eval/update_eval.py`)."""


def update_markdown(updates: dict[str, dict[str, Any]]) -> list[str]:
    """Mean PSNR (full, change crop, unchanged pixels) of the baseline and of each update
    configuration over the scenarios, on the test and the walk views; second-batch objects."""
    if not updates:
        return []
    names = list(next(iter(updates.values())))
    lines = ["", "| update | " + " | ".join(f"test {k}" for k in UPDATE_KEYS) + " | "
             + " | ".join(f"walk {k}" for k in UPDATE_KEYS) + " | second batch |",
             "|---|" + "---|" * (2 * len(UPDATE_KEYS) + 1)]  # fmt: skip

    def mean(views: str, row: str, key: str, name: str) -> float:
        values = [u[name].get(views, {}).get(row, {}).get(key, np.nan) for u in updates.values()]
        return float(np.nanmean(values))

    compared = [(UPDATE_ROWS[r], r, names[0]) for r in COMPARE_ROWS
                if any(r in u[names[0]].get("scores", {}) for u in updates.values())]  # fmt: skip
    for label, row, name in [("G_pre", "baseline", names[0])] + [(n, "ours", n) for n in names] + compared:
        cells = [f"{mean(v, row, k, name):.2f}" for v in ("scores", "walk_scores") for k in UPDATE_KEYS]
        key = {"ours": "second_batch_objects", "baseline": "second_batch_objects_on_baseline"}.get(row)
        second = f"{np.mean([u[name].get(key, np.nan) for u in updates.values()]):.2f}" if key else "-"
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {second} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--suite", action="append", help="standard (default) and/or nochange")
    parser.add_argument("--scenarios", default="", help="comma-separated scenario names (default: all)")
    parser.add_argument("--config", action="append", default=[], help="NAME=JSON or NAME=FILE.json")
    parser.add_argument("--update", action="append", default=[], help="NAME=JSON of UpdateConfig fields")
    parser.add_argument(
        "--compare", action="store_true", help="with --update: also Post-on-Pre and Mixed (the first one's)"
    )
    parser.add_argument(
        "--no-default",
        action="store_true",
        help="skip the defaults (detection is repeatable on the same registrations)",
    )
    parser.add_argument(
        "--truth-masks",
        action="store_true",
        help=f"also the configuration {TRUTH!r}: ground-truth masks as M",
    )
    parser.add_argument("--update-from", default=None, help="which configuration's detection --update uses")
    parser.add_argument("--iterations", type=int, default=None, help="training steps of baselines built here")
    parser.add_argument("--minutes", type=float, default=0, help="time cap of baselines built here (0: none)")
    parser.add_argument("--build", type=int, default=0, help="which build of each room's baseline")
    parser.add_argument("--out", type=Path, default=None, help="results JSON (default WORK/sweep.json)")
    args = parser.parse_args()
    configs: dict[str, dict[str, Any]] = {} if args.no_default else {"default": {}}
    if args.no_default and not args.config and not args.truth_masks:
        raise SystemExit("--no-default needs at least one --config (or --truth-masks)")
    for text in args.config:
        name, data = parse_config(text)
        configs[name] = data
    if args.truth_masks:
        configs[TRUTH] = {}
    result = sweep(
        args.work,
        args.suite or ["standard"],
        configs,
        [s for s in args.scenarios.split(",") if s] or None,
        args.iterations,
        args.minutes or None,
        args.build,
        dict(parse_config(text, UpdateConfig) for text in args.update) or None,
        args.compare,
        args.update_from,
    )
    path = args.out or args.work / "sweep.json"
    path.write_text(json.dumps(result, indent=1, default=float))
    print(markdown(result))
    print(f"results in {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
