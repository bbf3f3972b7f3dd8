"""The scene update on the path-traced dev scene (`../shared/data/blender_dev`), through the CLI as
a user runs it: `scar3d baseline build` on the pre photos, then per scenario `scar3d detect` and
`scar3d update` on 6 of its 8 post photos. The other 2 are held out: registered against the
baseline (they have no ground-truth pose in the bundle's frame) and rendered from G_pre, from our
updated version and from Post-on-Pre (G_pre fine-tuned on the 6 batch photos,
`scar3d_core.update.compare.finetune`), and scored like `scar3d eval --update`: PSNR / SSIM of the
full image, PSNR of the change-centric crop and of the unchanged pixels.

    python benchmarks/bench_dev_update.py --work /tmp/devupd [--scene ../shared/data/blender_dev/scene2]
        [--iterations N] [--write docs/benchmarks.md] [--update-config F] [--reuse-results]

`--update-config F` passes F (an UpdateConfig JSON) to `scar3d update --config`; with
`--reuse-results` each scenario's detection from an earlier run under --work is kept, so that two
update settings are compared on the same masks.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_render import machine, publish  # noqa: E402

import scar3d_core.colmap_import  # noqa: E402, F401 - cv2 before pycolmap
from scar3d_core.detect.result import read_result  # noqa: E402
from scar3d_core.eval.update_eval import UpdateEvalConfig, score_model  # noqa: E402
from scar3d_core.pipeline import register_batch  # noqa: E402
from scar3d_core.scene.bundle import Bundle, load_bundle  # noqa: E402
from scar3d_core.scene.camera import Camera  # noqa: E402
from scar3d_core.scene.imageio import load_image  # noqa: E402
from scar3d_core.update.compare import FinetuneConfig, finetune  # noqa: E402

MARK = "bench_dev_update"
ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENE = ROOT.parent / "shared" / "data" / "blender_dev" / "scene2"
HELD_OUT = (3, 7)
"""Indices (in name order) of the post photos held out as test views."""
SHORT = {"baseline": "G_pre", "ours": "ours", "post_on_pre": "Post-on-Pre"}
"""The rows' names in the per-scenario table."""
KINDS = ("addition", "removal")
"""The ground truth's masks per view (`gt/<stem>_<kind>.png`)."""


class CliFailed(Exception):
    """A `scar3d` command exited non-zero (its last error line is the message)."""


def _cli(*args: str | Path) -> float:
    """Run `scar3d ARGS`; its seconds."""
    exe = Path(sys.executable).parent / "scar3d"
    t = time.perf_counter()
    done = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise CliFailed(f"scar3d {args[0]} exited {done.returncode}: {last}")
    return time.perf_counter() - t


def dev_bundle(work: Path, scene: Path, build_args: list[str]) -> tuple[Path, float]:
    """The scene's baseline at work/bundle, built by `scar3d baseline build BUILD_ARGS` unless a
    previous run left it; (folder, seconds the build took, 0 when reused)."""
    bundle_dir = work / "bundle"
    if (bundle_dir / "manifest.json").exists():
        return bundle_dir, 0.0
    shutil.rmtree(bundle_dir, ignore_errors=True)
    return bundle_dir, _cli("baseline", "build", scene / "pre" / "images", "--out", bundle_dir, *build_args)


def _registered(bundle: Bundle, images: Path) -> list[tuple[str, Camera]]:
    """(photo name, camera in the bundle's frame) of the photos that register."""
    regs = register_batch(bundle, images)
    return [(r.name, r.camera) for r in regs if r.registered and r.camera is not None]


def _change(gt: Path, stem: str) -> np.ndarray:
    add, rem = (load_image(gt / f"{stem}_{kind}.png")[..., 0].numpy() > 0.5 for kind in KINDS)
    return np.logical_or(add, rem)


def _settings(update_config: Path | None, reused: bool) -> str:
    """How the run's commands were configured, for the table's heading."""
    said = "defaults" if update_config is None else f"update with `{update_config.read_text().strip()}`"
    return said + (", detections of an earlier run where it left them" if reused else "")


def main() -> None:
    import torch

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--scene", type=Path, default=DEFAULT_SCENE)
    parser.add_argument("--iterations", type=int, default=None, help="baseline training (CLI default)")
    parser.add_argument("--finetune-iterations", type=int, default=300)
    parser.add_argument("--write", type=Path, default=None)
    parser.add_argument("--update-config", type=Path, default=None, help="UpdateConfig JSON (scar3d update)")
    parser.add_argument("--reuse-results", action="store_true", help="keep an earlier run's detections")
    parser.add_argument("--no-post-on-pre", action="store_true", help="G_pre and ours only")
    args = parser.parse_args()
    update_args = ["--config", str(args.update_config)] if args.update_config else []
    work, scene = args.work, args.scene
    bundle_dir, build_s = dev_bundle(
        work, scene, ["--iterations", str(args.iterations)] if args.iterations else []
    )
    bundle = load_bundle(bundle_dir)
    iterations = bundle.manifest.get("build", {}).get("iterations", "?")
    cfg = UpdateEvalConfig(finetune=FinetuneConfig(iterations=args.finetune_iterations))
    rows: dict[str, dict[str, object]] = {}
    for folder in sorted(p for p in scene.iterdir() if (p / "changes.json").exists()):
        name = folder.name
        photos = sorted((folder / "images").glob("*.png"))
        test = [p for k, p in enumerate(photos) if k in HELD_OUT]
        batch_dir, test_dir = work / name / "batch", work / name / "test"
        for d, items in ((batch_dir, [p for p in photos if p not in test]), (test_dir, test)):
            shutil.rmtree(d, ignore_errors=True)
            d.mkdir(parents=True)
            for p in items:
                shutil.copy(p, d / p.name)
        result, updated = work / name / "result", work / name / "v2"
        reuse = args.reuse_results and (result / "result.json").exists()
        if not reuse:
            shutil.rmtree(result, ignore_errors=True)
        shutil.rmtree(updated, ignore_errors=True)
        try:
            detect_s = 0.0 if reuse else _cli("detect", bundle_dir, batch_dir, "--out", result)
            update_s = _cli("update", bundle_dir, result, "--out", updated, *update_args)
        except CliFailed as exc:  # a user sees the same error; the scenario is reported as failed
            rows[name] = {"failed": str(exc)}
            print(name, exc, flush=True)
            continue
        regs = _registered(bundle, test_dir)
        cams = [cam for _, cam in regs]
        truth = [load_image(test_dir / photo) for photo, _ in regs]
        changes = [torch.from_numpy(_change(folder / "gt", Path(photo).stem)) for photo, _ in regs]
        stored = read_result(result)  # the batch as `scar3d detect` registered it
        batch = stored.views()
        scores = {
            "baseline": score_model(bundle.model, cams, truth, changes, cfg),
            "ours": score_model(load_bundle(updated).model, cams, truth, changes, cfg),
        }
        t = time.perf_counter()
        if not args.no_post_on_pre:
            pop = finetune(bundle.model, [v[0] for v in batch], [v[1] for v in batch], cfg.finetune)
            scores["post_on_pre"] = score_model(pop, cams, truth, changes, cfg)
        pop_s = time.perf_counter() - t
        rows[name] = {"scores": scores, "test_views": len(regs), "batch_views": len(batch),
                      "objects": len(stored.doc.get("objects", [])), "detect_s": round(detect_s, 1),
                      "update_s": round(update_s, 1), "post_on_pre_s": round(pop_s, 1)}  # fmt: skip
        print(name, json.dumps(rows[name]), flush=True)
    (work / "dev_update.json").write_text(json.dumps(rows, indent=1))
    labels = {"baseline": "G_pre (no update)", "ours": "ours (`scar3d update`)", "post_on_pre": "Post-on-Pre"}
    if args.no_post_on_pre:
        del labels["post_on_pre"]
    lines = [
        f"<!-- {MARK}:start -->",
        "## Scene update on the path-traced dev scene (`benchmarks/bench_dev_update.py`)",
        "",
        f"{time.strftime('%Y-%m-%d')}, {machine()}. `{scene.name}`: baseline by `scar3d baseline build` "
        f"({iterations} iterations{f', {build_s / 60:.0f} min' if build_s else ''}); per scenario "
        f"`scar3d detect` and `scar3d update` ({_settings(args.update_config, args.reuse_results)}) on 6 "
        "of the 8 post photos, the other 2 "
        f"(indices {HELD_OUT}) held out, registered against the baseline and scored"
        + (
            ""
            if args.no_post_on_pre
            else f"; Post-on-Pre: G_pre fine-tuned {args.finetune_iterations} steps on the 6 batch photos"
        )
        + ". Means over the scenarios (full image PSNR / SSIM, change-centric crop PSNR, "
        "unchanged-pixel PSNR):",
        "",
        "| row | PSNR | SSIM | crop PSNR | unchanged-pixel PSNR |",
        "|---|---|---|---|---|",
    ]
    for row, label in labels.items():
        got = [r["scores"][row] for r in rows.values() if "scores" in r]  # type: ignore[index]
        cell = {
            k: np.mean([g[k] for g in got if k in g]) for k in ("psnr", "ssim", "crop_psnr", "unchanged_psnr")
        }
        lines.append(f"| {label} | {cell['psnr']:.2f} | {cell['ssim']:.3f} | {cell['crop_psnr']:.2f} | "
                     f"{cell['unchanged_psnr']:.2f} |")  # fmt: skip
    lines += [
        "",
        f"| scenario | test views | objects | {' / '.join(SHORT[k] for k in labels)} PSNR | crop PSNR "
        "| s detect / update / PoP |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        if "scores" not in r:
            lines.append(f"| {name} | - | - | failed: {r['failed']} | - | - |")
            continue
        s = r["scores"]
        full = " / ".join(f"{s[k]['psnr']:.2f}" for k in labels)  # type: ignore[index]
        crop = " / ".join(f"{s[k].get('crop_psnr', float('nan')):.2f}" for k in labels)  # type: ignore[index]
        lines.append(f"| {name} | {r['test_views']} | {r['objects']} | {full} | {crop} | "
                     f"{r['detect_s']} / {r['update_s']} / {r['post_on_pre_s']} |")  # fmt: skip
    publish(lines, MARK, args.write)


if __name__ == "__main__":
    main()
