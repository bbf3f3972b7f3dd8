"""The update's photometric verification (`scar3d_core/update/verify.py`) and removal footprint
(`scar3d_core/update/footprint.py`) replayed on steps of a version chain: each step's update run
again from the kept version and change result, without verification, with it at several
contrasts, and without the footprint, scored on the chain's held-out test views: PSNR of the
pixels no change touched (what an update should leave alone) and of the pixels some change
touched (what it should improve), as the change against the version before the update.

    python benchmarks/bench_chain.py --work W --iterations 1500 --keep     # the chain, kept
    python benchmarks/bench_verify.py --work W --steps 2,5,8,14,15 [--contrasts 1.5,2.5,3.5]
        [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_chain import test_cameras  # noqa: E402
from bench_render import machine, publish  # noqa: E402

import scar3d_core.colmap_import  # noqa: E402, F401 - cv2 before pycolmap
from scar3d_core.detect.result import read_result  # noqa: E402
from scar3d_core.eval.metrics import psnr  # noqa: E402
from scar3d_core.pipeline import PipelineConfig  # noqa: E402
from scar3d_core.render import rasterize  # noqa: E402
from scar3d_core.scene.bundle import load_bundle  # noqa: E402
from scar3d_core.scene.camera import Camera  # noqa: E402
from scar3d_core.scene.gaussians import GaussianModel  # noqa: E402
from scar3d_core.scene.imageio import load_image  # noqa: E402
from scar3d_core.update import UpdateConfig, UpdateView, update_scene  # noqa: E402
from scar3d_core.update.footprint import FootprintConfig  # noqa: E402
from scar3d_core.update.verify import VerifyConfig  # noqa: E402

MARK = "bench_verify"


def _scores(
    model: GaussianModel, cams: dict[str, Camera], tests: Path, names: list[str]
) -> tuple[float, float]:
    """Mean PSNR over the test views of (the untouched pixels, the touched pixels)."""
    untouched, touched = [], []
    for name in names:
        keep = torch.from_numpy(np.asarray(Image.open(tests / f"{name}_unchanged.png")) > 127)
        truth = load_image(tests / f"{name}.png").float()
        with torch.no_grad():
            image = rasterize(model, cams[name]).color.clamp(0, 1).float()
        untouched.append(psnr(image, truth, keep))
        touched.append(psnr(image, truth, ~keep))
    return float(np.mean(untouched)), float(np.mean(touched))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True, help="a bench_chain.py --keep work folder")
    parser.add_argument("--steps", default="2,5,8,14,15")
    parser.add_argument("--contrasts", default="1.5,2.5,3.5")
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    doc = json.loads((args.work / "chain" / "chain.json").read_text())
    contrasts = [float(c) for c in args.contrasts.split(",")]
    configs = [("off", replace(UpdateConfig(), verify=VerifyConfig(enabled=False)))]
    configs += [(f"{c:g}", replace(UpdateConfig(), verify=VerifyConfig(contrast=c))) for c in contrasts]
    configs += [("no footprint", replace(UpdateConfig(), footprint=FootprintConfig(enabled=False)))]
    gt = {
        n: Camera.from_dict(e, n)
        for n, e in json.loads((args.work / "chain" / "cameras.json").read_text()).items()
    }
    cams = test_cameras(
        load_bundle(args.work / "v1"), args.work / "chain", doc["tests"], gt, PipelineConfig()
    )
    rows = []
    for k in (int(s) for s in args.steps.split(",")):
        bundle_dir, result_dir = args.work / f"v{k}", args.work / f"result{k}"
        if not (bundle_dir.is_dir() and result_dir.is_dir()):
            sys.exit(f"{bundle_dir} or {result_dir} is missing: run bench_chain.py --keep first")
        bundle = load_bundle(bundle_dir)
        result = read_result(result_dir)
        views = [UpdateView(cam, photo, add, rem) for cam, photo, add, rem in result.views()]
        tests = args.work / "chain" / "tests" / str(k)
        before = _scores(bundle.model, cams, tests, doc["tests"])
        row: dict[str, object] = {"step": k, "objects": len(result.doc.get("objects", []))}
        for name, cfg in configs:
            t = time.perf_counter()
            out = update_scene(bundle.model, views, result.removed, cfg, anchors=list(bundle.cameras))
            after = _scores(out.model, cams, tests, doc["tests"])
            row[name] = {"untouched_db": after[0] - before[0], "touched_db": after[1] - before[1],
                         "kept_pixels": out.verified.get("kept_pixels", 0),
                         "masked_pixels": out.verified.get("masked_pixels", 0),
                         "removed": out.removed, "added": out.added,
                         "seconds": round(time.perf_counter() - t, 1)}  # fmt: skip
        rows.append(row)
        print(json.dumps(row), flush=True)
    head = " | ".join(f"{name}: untouched / touched" for name, _ in configs)
    lines = [
        f"<!-- {MARK}:start -->",
        "## The update's verification, replayed on chain steps (`benchmarks/bench_verify.py`)",
        "",
        f"{time.strftime('%Y-%m-%d')}, {machine()}. Each step's update (`update_scene`, 300 steps) run "
        "again from the chain's kept version and change result: without verification ('off'), with "
        "it at contrasts " + ", ".join(f"{c:g}" for c in contrasts) + " (default 1.5), and with it but "
        "without the removal footprint (`update/footprint.py`). Change in PSNR "
        "against the version before the update on the chain's held-out test views (dB): the pixels no change "
        "touched / the pixels some change touched; then the change pixels the update worked on.",
        "",
        f"| step | objects | {head} |",
        "|---|---|" + "---|" * len(configs),
    ]
    for row in rows:
        cells = []
        for name, _ in configs:
            r = row[name]
            assert isinstance(r, dict)
            touched = "-" if math.isnan(r["touched_db"]) else f"{r['touched_db']:+.2f}"  # none touched yet
            kept = f"{r['kept_pixels']} of {r['masked_pixels']} px"
            cells.append(f"{r['untouched_db']:+.2f} / {touched} ({kept})")
        lines.append(f"| {row['step']} | {row['objects']} | " + " | ".join(cells) + " |")
    publish(lines, MARK, args.write)


if __name__ == "__main__":
    main()
