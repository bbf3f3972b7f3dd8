"""`scar3d eval --suite standard`: the whole chain on a synthetic suite, scored like the paper.

Per room one baseline is built (or reused from `work/bundles/<room>`); per scenario its post views
are registered once and detection runs for every requested row on the same registrations:
Pixel-Diff ('pixel'), SSIM-Diff ('ssim'), Feature-Diff ('2d': our signed-distance masks alone),
3D-Diff ('3d': voting without pruning) and the full method ('full'). Scores per scenario, per
change type x object count, and means; label accuracy over changed pixels found; seconds per stage.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from scar3d_core.detect import DetectConfig, detect_changes
from scar3d_core.detect.detect import DetectionResult
from scar3d_core.detect.reference import BaselinePhotos
from scar3d_core.detect.targets import target_masks
from scar3d_core.eval.detection import batch_scores, object_label_accuracy
from scar3d_core.eval.update_eval import LPIPS_NOTE, UpdateEvalConfig, evaluate_update
from scar3d_core.scene.bundle import Bundle, load_bundle
from scar3d_core.scene.imageio import load_image
from scar3d_core.synthetic import generate_scenario, get_suite, load_scene

ROWS = {
    "pixel": "Pixel-Diff",
    "ssim": "SSIM-Diff",
    "2d": "Feature-Diff",
    "3d": "3D-Diff",
    "full": "SCaR-3D (ours)",
}
UPDATE_ROWS = {"baseline": "G_pre (no update)", "ours": "ours (local update)", "post_on_pre": "Post-on-Pre",
               "mixed": "Mixed (from G_pre)"}  # fmt: skip
UPDATE_PAPER = {
    "ours": "30.30 / 0.939",
    "post_on_pre": "27.68 / 0.900",
    "mixed": "27.98 / 0.944",
}  # PSNR / SSIM
PAPER = {  # synthetic CCS3D averages (F1, IoU), ALGORITHM.md "Evaluation"
    "pixel": (0.318, 0.198), "2d": (0.450, 0.343), "full": (0.724, 0.650),
}  # fmt: skip


def _mask(path: Path) -> np.ndarray:
    return np.array(Image.open(path)) > 0


def evaluate_suite(
    suite: str,
    work: Path,
    rows: tuple[str, ...] = ("pixel", "ssim", "2d", "3d", "full"),
    minutes: float | None = 10.0,
    scenarios: list[str] | None = None,
    config: DetectConfig | None = None,
    progress: Callable[[str], None] | None = None,
    update: UpdateEvalConfig | None = None,
    iterations: int | None = None,
    build: int = 0,
) -> dict[str, Any]:
    """Run and score; returns {'scenarios': {name: {row: scores}}, 'means': {row: scores},
    'baselines': {room: how its baseline was built}, ...}.

    `build` picks which baseline of each room is used: build 0 is `work/bundles/<room>`, build k
    `work/bundles/<room>.build<k>`, trained with seed k (`evaluate_builds` runs several).

    Baselines built here train for `iterations` steps (None: `TrainConfig`'s) or `minutes`, whichever
    ends first (None: no time cap). A time cap gives a slower machine a less trained baseline, and
    every figure moves with the baseline: give `iterations` and no `minutes` to compare machines.

    With `update`, each scenario's full detection is also turned into a scene update and scored
    against Post-on-Pre and Mixed on the held-out test views (`eval/update_eval.py`)."""
    from scar3d_core.pipeline import cameras_into_bundle_frame, register_batch

    say = progress or (lambda text: None)
    cfg = config or DetectConfig()
    configs = get_suite(suite)
    names = [n for n in configs if scenarios is None or n in scenarios]
    out: dict[str, Any] = {
        "suite": suite,
        "rows": list(rows),
        "scenarios": {},
        "baselines": {},
        "build": build,
    }
    for name in names:
        folder = work / "suite" / name
        if not (folder / "changes.json").exists():
            say(f"{name}: generating")
            generate_scenario(folder, configs[name])
        room = name.split("_")[0]
        bundle_dir = ensure_baseline(work, name, build, minutes, iterations, say)
        bundle = load_bundle(bundle_dir)
        if room not in out["baselines"]:
            out["baselines"][room] = _baseline_build(bundle_dir)
        photos = BaselinePhotos.of_bundle(bundle)
        t0 = time.perf_counter()
        regs = register_batch(bundle, folder / "post" / "images")
        reg_seconds = time.perf_counter() - t0
        good = [r for r in regs if r.registered and r.camera is not None]
        views = [(r.camera, load_image(folder / "post" / "images" / r.name)) for r in good]
        gt_add = [_mask(folder / "post" / "masks" / f"{Path(r.name).stem}_addition.png") for r in good]
        gt_rem = [_mask(folder / "post" / "masks" / f"{Path(r.name).stem}_removal.png") for r in good]
        entry: dict[str, Any] = {
            "registered": len(good),
            "photos": len(regs),
            "register_seconds": reg_seconds,
        }
        full: DetectionResult | None = None
        for row in rows:
            t0 = time.perf_counter()
            result = (
                detect_changes(bundle.model, views, replace(cfg, stage=row), baseline_photos=photos)  # type: ignore[arg-type]
                if views
                else None
            )
            seconds = time.perf_counter() - t0
            if row == "full":
                full = result
            if result is None:
                entry[row] = {"f1": 0.0, "iou": 0.0, "precision": 0.0, "recall": 0.0, "seconds": 0.0}
                continue
            s = score_detection(result, gt_add, gt_rem, seconds)
            if row == "full":
                s["targets"] = _target_scores(bundle, folder, result, replace(cfg, stage=row))
            entry[row] = s
            say(
                f"{name} {row}: F1 {s['f1']:.3f} IoU {s['iou']:.3f} "
                f"labels {s['label_accuracy']:.2f} ({seconds:.0f} s)"
            )
        if update is not None and full is not None and views:
            scene = load_scene(folder)
            mapped = cameras_into_bundle_frame(bundle, scene.cameras)
            entry["update"] = evaluate_update(bundle, scene, mapped, full, [p for _, p in views], update, say)
            s = entry["update"]["scores"]
            say(f"{name} update: " + ", ".join(f"{r} {_update_figures(v)}" for r, v in s.items()))
        out["scenarios"][name] = entry
    scored = {n: e for n, e in out["scenarios"].items() if not _is_control(e, list(rows))}
    out["means"] = {row: _mean([e[row] for e in scored.values()]) for row in rows}
    out["single"] = {
        row: _mean([e[row] for n, e in out["scenarios"].items() if n.endswith("1")]) for row in rows
    }
    cells: dict[str, dict[str, Any]] = {}
    for n, e in out["scenarios"].items():
        kind = n.split("_", 1)[1]
        cells[kind] = {row: e[row] for row in rows}
    out["cells"] = cells
    out["stage_means"] = _stage_means(list(out["scenarios"].values()), list(rows))
    targets = [e["full"]["targets"] for e in scored.values() if e.get("full", {}).get("targets")]
    if targets:
        out["target_means"] = _mean(targets)
    with_update = [e["update"] for e in scored.values() if "update" in e]
    if with_update:
        out["update_means"] = _update_means(with_update)
        walk = _update_means(with_update, "walk_scores")
        if walk:
            out["update_walk_means"] = walk
    return out


def ensure_baseline(
    work: Path,
    scenario: str,
    build: int = 0,
    minutes: float | None = 10.0,
    iterations: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """The baseline bundle of a suite scenario's room (`work/bundles/<room>`, or `<room>.build<k>`
    for build k), built from `work/suite/<scenario>/pre/images` when it is not there yet (trained
    with seed `build`, for `iterations` steps or `minutes`, as `evaluate_suite` says)."""
    from scar3d_core.pipeline import BaselineConfig, build_baseline
    from scar3d_core.train import TrainConfig

    room = scenario.split("_")[0]
    bundle_dir = work / "bundles" / (room if build == 0 else f"{room}.build{build}")
    if not (bundle_dir / "manifest.json").exists():
        if progress:
            progress(f"{room}: building the baseline" + (f" (build {build})" if build else ""))
        train = replace(TrainConfig(), max_seconds=None if minutes is None else 60 * minutes, seed=build)
        if iterations is not None:
            train = replace(train, iterations=iterations)
        images = work / "suite" / scenario / "pre" / "images"
        build_baseline(images, bundle_dir, BaselineConfig(train=train), site=room)
    return bundle_dir


def score_detection(
    result: DetectionResult, gt_add: list[np.ndarray], gt_rem: list[np.ndarray], seconds: float
) -> dict[str, Any]:
    """One detection's scores against the ground truth of its views (each `[H, W]` bool, in the
    order of `result.views`): `batch_scores`, the seconds and seconds per stage, the change
    objects, and how many of them are labelled right (`objects_correct` of `objects_judged`)."""
    pa = [v.addition.numpy() for v in result.views]
    pr = [v.removal.numpy() for v in result.views]
    s: dict[str, Any] = dict(batch_scores(pa, pr, gt_add, gt_rem).to_dict())
    s["seconds"] = seconds
    s["stages"] = {k: round(v, 2) for k, v in result.seconds.items()}
    s["objects"] = [o.to_dict() for o in result.objects]
    owners = [v.owner.numpy() for v in result.views if v.owner is not None]
    if len(owners) == len(result.views):
        labels = {o.id: o.label for o in result.objects}
        s["objects_correct"], s["objects_judged"] = object_label_accuracy(owners, labels, gt_add, gt_rem)
    return s


def evaluate_builds(builds: int, suite: str, work: Path, **kwargs: Any) -> dict[str, Any]:
    """`evaluate_suite` on `builds` baselines of each room (build k trained with seed k), and the
    spread of every figure between them: one build moves single scenarios by up to 0.4 F1 and the
    mean by a few hundredths, so a change is judged on the mean over builds. `kwargs` go to
    `evaluate_suite`. Returns `combine_builds` of the runs.

    With more than one build, each build's run is also written to `work/results.build<k>.json` as
    soon as it ends, so an interrupted run keeps the builds it finished."""
    if builds < 1:
        raise ValueError(f"builds must be at least 1, got {builds}")
    say = kwargs.get("progress") or (lambda text: None)
    runs = []
    for k in range(builds):
        say(f"build {k + 1} of {builds}")
        runs.append(evaluate_suite(suite, work, build=k, **kwargs))
        if builds > 1:
            path = work / f"results.build{k}.json"
            write_results(runs[-1], path, None)
            say(f"build {k + 1} of {builds}: results in {path}")
    return runs[0] if builds == 1 else combine_builds(runs)


BUILD_KEYS = ("f1", "iou", "precision", "recall", "label_accuracy", "object_labels")
"""The mean scores `combine_builds` gathers per row, beside the single-object F1."""


def _spread(values: list[float]) -> dict[str, Any]:
    """Mean, standard deviation (between builds, ddof 0) and the values of one figure."""
    finite = [v for v in values if not np.isnan(v)]
    mean = float(np.mean(finite)) if finite else float("nan")
    sd = float(np.std(finite)) if finite else float("nan")
    return {"mean": mean, "sd": sd, "values": [float(v) for v in values]}


def combine_builds(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One result of several `evaluate_suite` runs over the same scenarios, one per build:
    {'builds': runs, 'spread': {row: {figure: {'mean', 'sd', 'values'}}}, 'per_scenario':
    {name: {row: [F1 per build]}}, ...}."""
    rows = runs[0]["rows"]
    out: dict[str, Any] = {"suite": runs[0]["suite"], "rows": rows, "builds": runs, "spread": {}}
    scored = any(run.get("means") and not np.isnan(run["means"][rows[0]]["f1"]) for run in runs)
    for row in rows if scored else []:
        figures = {k: _spread([run["means"][row][k] for run in runs]) for k in BUILD_KEYS}
        figures["single_f1"] = _spread([run["single"][row]["f1"] for run in runs])
        out["spread"][row] = figures
    names = list(runs[0]["scenarios"])
    out["per_scenario"] = {
        n: {r: [run["scenarios"][n][r]["f1"] for run in runs] for r in rows} for n in names
    }
    return out


def _stage_means(entries: list[dict[str, Any]], rows: list[str]) -> dict[str, dict[str, float]]:
    """Per row, the mean seconds of each detection stage over all batches (controls included), and
    of registration (shared by the rows)."""
    out: dict[str, dict[str, float]] = {}
    for row in rows:
        stages = [e[row].get("stages", {}) for e in entries if row in e]
        names = list(dict.fromkeys(k for st in stages for k in st))
        out[row] = {k: float(np.mean([st.get(k, 0.0) for st in stages])) for k in names}
    out["registration"] = {
        "register": float(np.mean([e["register_seconds"] for e in entries])) if entries else 0.0
    }
    return out


def _stage_table(result: dict[str, Any]) -> list[str]:
    """The markdown table of `_stage_means`."""
    means = result.get("stage_means")
    if not means:
        return []
    rows = [r for r in result["rows"] if r in means]
    names = list(dict.fromkeys(k for r in rows for k in means[r]))
    lines = ["", "Seconds per batch by stage, mean over the batches (registration, shared by the rows: "
             f"{means['registration']['register']:.1f} s):", "",
             "| method | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]  # fmt: skip
    for r in rows:
        lines.append(f"| {ROWS[r]} | " + " | ".join(f"{means[r].get(k, 0.0):.2f}" for k in names) + " |")
    return lines


def _target_scores(
    bundle: Bundle, folder: Path, result: DetectionResult, cfg: DetectConfig
) -> dict[str, Any]:
    """Scores of the masks drawn at the scenario's held-out test cameras (`detect/targets.py`):
    cameras that took no part in detection, against their ground-truth masks."""
    from scar3d_core.pipeline import cameras_into_bundle_frame

    scene = load_scene(folder)
    names = scene.splits["test"]
    if not names:
        return {}
    mapped = cameras_into_bundle_frame(bundle, scene.cameras)
    t0 = time.perf_counter()
    drawn = target_masks(bundle.model, result, [replace(mapped[n], name=n) for n in names], cfg)
    seconds = time.perf_counter() - t0
    truth = [scene.masks(n) for n in names]
    pred_add, pred_rem = [t.addition.numpy() for t in drawn], [t.removal.numpy() for t in drawn]
    gt_add, gt_rem = [a.numpy() for a, _ in truth], [r.numpy() for _, r in truth]
    scores: dict[str, Any] = dict(batch_scores(pred_add, pred_rem, gt_add, gt_rem).to_dict())
    scores["seconds"] = seconds
    scores["cameras"] = len(names)
    return scores


def _update_means(entries: list[dict[str, Any]], views: str = "scores") -> dict[str, dict[str, float]]:
    """Per update row the mean of each score over scenarios, and the second-batch object counts.

    `views`: which held-out views' scores, "scores" (the test views) or "walk_scores"."""
    entries = [e for e in entries if views in e]
    if not entries:
        return {}
    rows = list(entries[0][views])
    means: dict[str, dict[str, float]] = {}
    for row in rows:
        keys = sorted({k for e in entries for k in e[views].get(row, {})})
        means[row] = {k: float(np.nanmean([e[views][row].get(k, np.nan) for e in entries])) for k in keys}
        means[row]["seconds"] = float(np.mean([e["seconds"].get(row, 0.0) for e in entries]))
    means["second_batch"] = {
        "objects": float(np.mean([e.get("second_batch_objects", np.nan) for e in entries])),
        "objects_on_baseline": float(
            np.mean([e.get("second_batch_objects_on_baseline", np.nan) for e in entries])
        ),
    }
    return means


def _mean(items: list[dict[str, Any]]) -> dict[str, float]:
    """Means over scenarios; `object_labels` pools the change objects of all of them."""
    keys = ("precision", "recall", "f1", "iou", "label_accuracy", "seconds")
    out = {
        k: float(np.nanmean([i.get(k, float("nan")) for i in items])) if items else float("nan") for k in keys
    }
    judged = sum(int(i.get("objects_judged", 0)) for i in items)
    correct = sum(int(i.get("objects_correct", 0)) for i in items)
    out["object_labels"] = correct / judged if judged else float("nan")
    out["objects_judged"] = float(judged)
    return out


BUILD_FIELDS = ("iterations", "train_seconds", "registered", "images")
"""What the results keep of a baseline's build record (its manifest's `build`)."""


def _baseline_build(bundle_dir: Path) -> dict[str, Any]:
    """The baseline's build record (iterations, training seconds, photos registered), {} if none."""
    manifest = json.loads((bundle_dir / "manifest.json").read_text())
    build = manifest.get("build") or {}
    return {k: build[k] for k in BUILD_FIELDS if k in build}


def baselines_line(result: dict[str, Any]) -> str:
    """One line naming how each room's baseline was trained, '' when the result has none."""
    parts = []
    for room, build in (result.get("baselines") or {}).items():
        if "iterations" in build:
            part = f"{room} {build['iterations']} iterations"
            if "train_seconds" in build:
                part += f" in {float(build['train_seconds']):.0f} s"
            if "registered" in build and "images" in build:
                part += f" ({build['registered']}/{build['images']} photos)"
            parts.append(part)
    return "Baselines: " + "; ".join(parts) + "." if parts else ""


def markdown(result: dict[str, Any]) -> str:
    """The results table (means beside the paper's, then per type x count); for a result of
    several builds (`combine_builds`), `builds_markdown`."""
    if "builds" in result:
        return builds_markdown(result)
    rows = result["rows"]
    control = {n: e for n, e in result["scenarios"].items() if _is_control(e, rows)}
    scored = len(result["scenarios"]) > len(control)
    lines = [
        "| method | F1 | IoU | precision | recall | single-object F1 | labels (pixels) | labels (objects) "
        "| s / batch | paper F1 / IoU |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows if scored else []:
        m, s = result["means"][row], result["single"][row]
        paper = PAPER.get(row)
        lines.append(
            f"| {ROWS[row]} | {m['f1']:.3f} | {m['iou']:.3f} | {m['precision']:.3f} | {m['recall']:.3f} | "
            f"{s['f1']:.3f} | {m['label_accuracy']:.2f} | {_objects(m)} | {m['seconds']:.0f} | "
            + (f"{paper[0]:.3f} / {paper[1]:.3f} |" if paper else "- |")
        )
    if scored and "target_means" in result:
        t = result["target_means"]
        lines += ["", "Full method at the held-out test cameras (no photo there; masks drawn from the batch's"
                  f" change objects, `scar3d detect --targets`): F1 {t['f1']:.3f}, IoU {t['iou']:.3f}, "
                  f"precision {t['precision']:.3f}, recall {t['recall']:.3f}, labels (pixels) "
                  f"{t['label_accuracy']:.2f}, {t['seconds']:.1f} s per scenario."]  # fmt: skip
    lines += ["", "Per scenario (change type x object count), F1 / IoU:", "",
              "| scenario | registered | " + " | ".join(ROWS[r] for r in rows) + " |",
              "|---|---|" + "---|" * len(rows)]  # fmt: skip
    if not scored:
        lines = []
    for name, e in result["scenarios"].items():
        if name not in control:
            cells = " | ".join(f"{e[r]['f1']:.2f} / {e[r]['iou']:.2f}" for r in rows)
            lines.append(f"| {name} | {e['registered']}/{e['photos']} | {cells} |")
    if control:
        lines += [""] if lines else []
        lines += ["Control batches (nothing changed): pixels masked, change objects found:", "",
                  "| scenario | registered | " + " | ".join(ROWS[r] for r in rows) + " |",
                  "|---|---|" + "---|" * len(rows)]  # fmt: skip
        for name, e in control.items():
            cells = " | ".join(_control_cell(e[r]) for r in rows)
            lines.append(f"| {name} | {e['registered']}/{e['photos']} | {cells} |")
    lines += _stage_table(result)
    trained = baselines_line(result)
    if trained:
        lines += ["", trained]
    if "update_means" in result:
        lines += ["", *update_markdown(result)]
    return "\n".join(lines) + "\n"


def builds_markdown(result: dict[str, Any]) -> str:
    """The tables of a result of several builds: means over builds with their spread, each
    scenario's F1 per build, the control batches per build, and how each baseline was trained."""
    rows, runs = result["rows"], result["builds"]
    n = len(runs)
    lines = []
    if result["spread"]:
        lines += [f"Mean over {n} builds of each room's baseline (build k trained with seed k); "
                  "+- is the standard deviation between builds, then each build's figure:", "",
                  "| method | F1 | IoU | precision | recall | single-object F1 | labels (objects) "
                  "| F1 per build |",
                  "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for row in rows:
            f = result["spread"][row]
            cells = [_pm(f[k]) for k in ("f1", "iou", "precision", "recall", "single_f1")]
            per_build = " / ".join(f"{v:.3f}" for v in f["f1"]["values"])
            lines.append(
                f"| {ROWS[row]} | " + " | ".join(cells) + f" | {_pm(f['object_labels'], 2)} | {per_build} |"
            )
        lines += ["", "Per scenario, F1 per build (mean):", "",
                  "| scenario | registered | " + " | ".join(ROWS[r] for r in rows) + " |",
                  "|---|---|" + "---|" * len(rows)]  # fmt: skip
    control_lines = []
    for name, per_row in result["per_scenario"].items():
        entries = [run["scenarios"][name] for run in runs]
        registered = " / ".join(f"{e['registered']}/{e['photos']}" for e in entries)
        if all(_is_control(e, rows) for e in entries):
            per_build = " | ".join(" ; ".join(_control_cell(e[r]) for e in entries) for r in rows)
            control_lines.append(f"| {name} | {registered} | {per_build} |")
            continue
        per_build = " | ".join(
            " / ".join(f"{v:.2f}" for v in per_row[r]) + f" ({np.mean(per_row[r]):.2f})" for r in rows
        )
        lines.append(f"| {name} | {registered} | {per_build} |")
    if control_lines:
        lines += [""] if lines else []
        lines += ["Control batches (nothing changed), per build: pixels masked / change objects found:", "",
                  "| scenario | registered | " + " | ".join(ROWS[r] for r in rows) + " |",
                  "|---|---|" + "---|" * len(rows), *control_lines]  # fmt: skip
    for k, run in enumerate(runs):
        trained = baselines_line(run)
        if trained:
            lines += ["", f"Build {k}: {trained}"]
        if "update_means" in run:
            lines += ["", f"Build {k}:", *update_markdown(run)]
    return "\n".join(lines) + "\n"


def _pm(figure: dict[str, Any], digits: int = 3) -> str:
    """'mean +- sd' of one `_spread` figure."""
    return f"{figure['mean']:.{digits}f} +- {figure['sd']:.{digits}f}"


def _update_figures(scores: dict[str, float]) -> str:
    """'PSNR dB' of one update row's scores, and its LPIPS where it was computed."""
    text = f"{scores['psnr']:.2f} dB"
    if "lpips" in scores:
        text += f" LPIPS {scores['lpips']:.3f}"
    return text


def _update_table(means: dict[str, dict[str, float]]) -> list[str]:
    """One scene-update table: a row per update row that ran; an LPIPS column where it was computed."""
    with_lpips = any("lpips" in means[row] for row in UPDATE_ROWS if row in means)
    heads = ["PSNR", "SSIM", *(["LPIPS"] if with_lpips else []), "crop PSNR", "unchanged-pixel PSNR",
             "s / batch", "paper PSNR / SSIM"]  # fmt: skip
    lines = ["| row | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    nan = float("nan")
    for row, label in UPDATE_ROWS.items():
        if row in means:
            m = means[row]
            crop, unchanged = m.get("crop_psnr", nan), m.get("unchanged_psnr", nan)
            lpips = f" {m.get('lpips', nan):.3f} |" if with_lpips else ""
            lines.append(
                f"| {label} | {m['psnr']:.2f} | {m['ssim']:.3f} |{lpips} {crop:.2f} | {unchanged:.2f} | "
                f"{m['seconds']:.0f} | {UPDATE_PAPER.get(row, '-')} |"
            )
    return lines


def _lpips_notes(result: dict[str, Any]) -> str:
    """What the scenarios' updates say about LPIPS: the ONNX file used, or why it was not computed."""
    updates = [e["update"] for e in result["scenarios"].values() if "update" in e]
    notes = list(dict.fromkeys(u.get("lpips", LPIPS_NOTE) for u in updates)) or [LPIPS_NOTE]
    return "; ".join(notes)


def update_markdown(result: dict[str, Any]) -> list[str]:
    """The scene-update tables: means over the scenarios run with an update, on the test views and
    (where the scenarios have them) on the walk views."""
    means = result["update_means"]
    n = sum(1 for e in result["scenarios"].values() if "update" in e)
    lines = [
        f"Scene update, held-out post-change test views (aimed at the changes), mean over {n} scenarios "
        f"(LPIPS {_lpips_notes(result)}):",
        "",
        *_update_table(means),
    ]
    if "update_walk_means" in result:
        lines += ["", "The same rows on the held-out walk views (halfway between cameras of the pre-change "
                  "walk, post-change state: full-scene novel views):", "",
                  *_update_table(result["update_walk_means"])]  # fmt: skip
    second = means["second_batch"]
    lines += [
        "",
        f"Second batch (the test views) against the updated scene: {second['objects']:.1f} change objects "
        f"per scenario (against G_pre: {second['objects_on_baseline']:.1f}).",
    ]
    return lines


def _control_cell(scores: dict[str, Any]) -> str:
    return f"{100 * scores.get('false_positive_rate', 0.0):.2f}% / {len(scores.get('objects', []))}"


def _is_control(entry: dict[str, Any], rows: list[str]) -> bool:
    """A scenario whose post views hold no change at all (the 'nochange' suite)."""
    return all(entry[r].get("views", 1) == 0 for r in rows)


def _objects(m: dict[str, float]) -> str:
    judged = int(m.get("objects_judged", 0))
    return f"{m['object_labels']:.2f} of {judged}" if judged else "-"


def write_results(result: dict[str, Any], json_path: Path, md_path: Path | None) -> None:
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(result, indent=1, default=float))
    if md_path is not None:
        md_path.write_text(
            f"# Change detection results (`scar3d eval --suite {result.get('suite', 'standard')}`)\n\n"
            "Generated by the command; the paper's figures are its synthetic CCS3D averages "
            "(ALGORITHM.md, Evaluation) -- other scenes, for orientation only.\n\n" + markdown(result)
        )
