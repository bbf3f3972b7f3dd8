"""Change masks at cameras that took no photo, on the path-traced dev scene (`../shared/data/blender_dev`),
through the CLI as a user runs it: `scar3d baseline build` on the pre photos, then per scenario
`scar3d detect --targets cameras.json --align-targets` on 6 of its 8 post photos. The cameras file
is the scene's pre and post ground-truth cameras (its own frame, aligned through the baseline's
images); the 2 post views left out of the batch are the targets scored against their ground truth,
beside the batch's own views.

    python benchmarks/bench_dev_targets.py --work /tmp/devtargets [--scene ../shared/data/blender_dev/scene2]
        [--max-minutes M] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dev_update import DEFAULT_SCENE, HELD_OUT, KINDS, CliFailed, _cli, dev_bundle  # noqa: E402
from bench_render import machine, publish  # noqa: E402

import scar3d_core.colmap_import  # noqa: E402, F401 - cv2 before pycolmap
from scar3d_core.eval.detection import batch_scores  # noqa: E402
from scar3d_core.scene.bundle import load_bundle  # noqa: E402
from scar3d_core.scene.imageio import load_image  # noqa: E402

MARK = "bench_dev_targets"


def _mask(path: Path) -> np.ndarray:
    return load_image(path)[..., 0].numpy() > 0.5


def _score(result: Path, entries: list[dict[str, object]], gt: Path) -> dict[str, float]:
    """Batch scores of the entries' addition/removal masks (result-relative files) against gt/."""
    pa, pr, ga, gr = [], [], [], []
    for entry in entries:
        masks = entry["masks"]
        assert isinstance(masks, dict)
        stem = Path(str(entry["name"])).stem
        pa.append(_mask(result / masks["addition"]))
        pr.append(_mask(result / masks["removal"]))
        ga.append(_mask(gt / f"{stem}_{KINDS[0]}.png"))
        gr.append(_mask(gt / f"{stem}_{KINDS[1]}.png"))
    return batch_scores(pa, pr, ga, gr).to_dict()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--scene", type=Path, default=DEFAULT_SCENE)
    parser.add_argument("--max-minutes", type=float, default=None, help="baseline training cap (CLI default)")
    parser.add_argument("--config", type=Path, default=None, help="DetectConfig JSON for `scar3d detect`")
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    work, scene = args.work, args.scene
    bundle_dir, build_s = dev_bundle(
        work, scene, ["--max-minutes", str(args.max_minutes)] if args.max_minutes else []
    )
    iterations = load_bundle(bundle_dir).manifest.get("build", {}).get("iterations", "?")
    pre_cameras = json.loads((scene / "pre" / "cameras.json").read_text())
    rows: dict[str, dict[str, object]] = {}
    for folder in sorted(p for p in scene.iterdir() if (p / "changes.json").exists()):
        name = folder.name
        photos = sorted((folder / "images").glob("*.png"))
        held = {p.stem for k, p in enumerate(photos) if k in HELD_OUT}
        batch_dir = work / name / "batch"
        shutil.rmtree(batch_dir, ignore_errors=True)
        batch_dir.mkdir(parents=True)
        for p in photos:
            if p.stem not in held:
                shutil.copy(p, batch_dir / p.name)
        cameras = work / name / "cameras.json"  # pre + post cameras in the scene's frame
        cameras.write_text(json.dumps({**pre_cameras, **json.loads((folder / "cameras.json").read_text())}))
        result = work / name / "result"
        shutil.rmtree(result, ignore_errors=True)
        try:
            config = ["--config", args.config] if args.config else []
            seconds = _cli(
                "detect",
                bundle_dir,
                batch_dir,
                "--out",
                result,
                "--targets",
                cameras,
                "--align-targets",
                *config,
            )
        except CliFailed as exc:
            rows[name] = {"failed": str(exc)}
            print(name, exc, flush=True)
            continue
        doc = json.loads((result / "result.json").read_text())
        views = [v for v in doc["views"] if v.get("masks")]
        targets = [t for t in doc["targets"] if Path(t["name"]).stem in held]
        gt = folder / "gt"
        rows[name] = {"batch": _score(result, views, gt), "targets": _score(result, targets, gt),
                      "batch_views": len(views), "target_views": len(targets),
                      "target_seconds": doc["seconds"].get("targets", 0.0),
                      "detect_s": round(seconds, 1)}  # fmt: skip
        print(name, json.dumps(rows[name]), flush=True)
    (work / "dev_targets.json").write_text(json.dumps(rows, indent=1))
    ok = [r for r in rows.values() if "targets" in r]
    mean = {part: {k: float(np.mean([r[part][k] for r in ok])) for k in ("f1", "iou", "precision", "recall")}  # type: ignore[index]
            for part in ("batch", "targets")} if ok else {}  # fmt: skip
    lines = [
        f"<!-- {MARK}:start -->",
        "## Masks at target cameras on the path-traced dev scene (`benchmarks/bench_dev_targets.py`)",
        "",
        f"{time.strftime('%Y-%m-%d')}, {machine()}. `{scene.name}`: baseline by `scar3d baseline build` "
        f"({iterations} iterations{f', {build_s / 60:.0f} min' if build_s else ''}); per scenario `scar3d "
        "detect --targets cameras.json --align-targets` on 6 of the 8 post photos; the cameras file holds "
        f"the scene's ground-truth pre and post cameras; the 2 post views left out (indices {HELD_OUT}) "
        "are the targets scored"
        + (f"; detection settings {args.config.read_text().strip()}" if args.config else "")
        + ". F1 / IoU / precision / recall, means over the scenarios:",
        "",
        "| masks | F1 | IoU | precision | recall |",
        "|---|---|---|---|---|",
    ]
    for part, label in (("batch", "the batch's own 6 views"), ("targets", "the 2 target cameras (no photo)")):
        if part in mean:
            m = mean[part]
            lines.append(
                f"| {label} | {m['f1']:.3f} | {m['iou']:.3f} | {m['precision']:.3f} | {m['recall']:.3f} |"
            )
    lines += ["", "| scenario | batch F1 | target F1 | s detect (targets) |", "|---|---|---|---|"]
    for name, r in rows.items():
        if "targets" not in r:
            lines.append(f"| {name} | failed: {r['failed']} | - | - |")
            continue
        lines.append(f"| {name} | {r['batch']['f1']:.2f} | {r['targets']['f1']:.2f} | "  # type: ignore[index]
                     f"{r['detect_s']} ({r['target_seconds']:.1f}) |")  # fmt: skip
    publish(lines, MARK, args.write)


if __name__ == "__main__":
    main()
