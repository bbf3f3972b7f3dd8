"""A re-fit of a long-lived site (`scar3d refit`) against the chain of local updates it replaces.

Runs on what `bench_chain.py` left in its work folder: the chain's room, its version 1 and its
last version (with every batch's photos folded in). Re-fits the last version from all its photos
(the baseline's and the batches', stale change regions left out) and scores both on the fixed
test views of the last state: full-image PSNR, PSNR on the pixels no change touched, and PSNR
inside the boxes of the objects the chain changed.

    python benchmarks/bench_refit.py --work /tmp/chain [--iterations 400] [--write docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_render import machine, write_section  # noqa: E402

import scar3d_core.colmap_import  # noqa: E402, F401 - cv2 before pycolmap
from scar3d_core.eval.metrics import psnr  # noqa: E402
from scar3d_core.pipeline import refit_bundle  # noqa: E402
from scar3d_core.render import rasterize  # noqa: E402
from scar3d_core.scene.bundle import load_bundle  # noqa: E402
from scar3d_core.scene.imageio import load_image  # noqa: E402
from scar3d_core.train import TrainConfig  # noqa: E402
from scar3d_core.train.refit import RefitConfig  # noqa: E402

MARK = "bench_refit"


def _scores(bundle_dir: Path, tests: Path, names: list[str]) -> dict[str, float]:
    """Mean PSNR over the test views: full image, untouched pixels, touched pixels."""
    bundle = load_bundle(bundle_dir)
    cams = {Path(c.name).stem: c for c in bundle.cameras}
    full, kept, touched = [], [], []
    for name in names:
        truth = load_image(tests / f"{name}.png").float()
        keep = torch.from_numpy(np.asarray(Image.open(tests / f"{name}_unchanged.png")) > 127)
        with torch.no_grad():
            image = rasterize(bundle.model, cams[name]).color.clamp(0, 1).float()
        full.append(psnr(image, truth))
        kept.append(psnr(image, truth, keep))
        if bool((~keep).any()):
            touched.append(psnr(image, truth, ~keep))
    return {
        "full": float(np.mean(full)),
        "unchanged": float(np.mean(kept)),
        "changed": float(np.mean(touched)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--iterations", type=int, default=400)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    chain = args.work / "chain"
    doc = json.loads((chain / "chain.json").read_text())
    last = max((p for p in args.work.glob("v*") if (p / "manifest.json").is_file()),
               key=lambda p: int(p.name[1:]))  # fmt: skip
    step = len(doc["steps"])
    tests = chain / "tests" / str(step)
    names = doc["tests"]
    out = args.work / "refit"
    shutil.rmtree(out, ignore_errors=True)
    base = RefitConfig()
    cfg = RefitConfig(train=TrainConfig(iterations=args.iterations), box_margin=base.box_margin)
    t0 = time.perf_counter()
    _, rep = refit_bundle(last, out, cfg)
    seconds = time.perf_counter() - t0
    rows = {
        "version 1": _scores(args.work / "v1", tests, names),
        f"chain ({last.name})": _scores(last, tests, names),
        "re-fit": _scores(out, tests, names),
    }
    lines = [
        f"<!-- {MARK}:start -->",
        "## Re-fitting a long-lived site (`benchmarks/bench_refit.py`)",
        "",
        f"{time.strftime('%Y-%m-%d')}, {machine()}. The chain of `bench_chain.py` after {step} batches: "
        f"its last version re-fitted (`scar3d refit`, {args.iterations} iterations as the baseline had) "
        f"from {rep['photos']} photos ({rep['folded_photos']} from the batches; {rep['stale_fraction']:.1%} "
        f"of their pixels stale, left out; {rep['photos_left_out']} photos left out) in {seconds:.0f} s. "
        f"PSNR on the {len(names)} fixed test views of the state after step {step} (the baseline's own "
        "views, photographed again): full image, the pixels no change touched, and the pixels some change "
        "touched.",
        "",
        "| scene | full image | unchanged pixels | changed pixels |",
        "|---|---|---|---|",
    ]
    for label, r in rows.items():
        lines.append(f"| {label} | {r['full']:.2f} dB | {r['unchanged']:.2f} dB | {r['changed']:.2f} dB |")
    lines.append(f"<!-- {MARK}:end -->")
    text = "\n".join(lines) + "\n"
    print(json.dumps({"report": rep, "rows": rows}, default=str))
    print(text)
    if args.write:
        write_section(args.write, text, MARK)


if __name__ == "__main__":
    main()
