"""Baseline training schedules compared on the version chain's photos (`bench_chain.py --keep`).

Trains the chain's v1 photos (its SfM points and poses) once per schedule and scores the model on
the chain's held-out walk views of the first state and on the unchanged pixels of its first
batches' photos (the close, low views detection compares; ground-truth poses mapped into the
bundle's frame). Results go to stdout, one JSON line per schedule, and to `--out` (JSON lines).

    python benchmarks/bench_train_schedule.py --chain /tmp/chain --scale 0.5 \\
        --schedule 'default={}' --schedule 'no_reset={"opacity_reset_every": 0}' [--out F]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

import scar3d_core.colmap_import  # noqa: F401 - cv2 before pycolmap
from scar3d_core.eval.metrics import psnr
from scar3d_core.pipeline import cameras_into_bundle_frame
from scar3d_core.render import rasterize
from scar3d_core.scene.bundle import load_bundle
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.scene.imageio import load_image
from scar3d_core.sfm.model import read_sfm_model
from scar3d_core.sfm.refine import resize
from scar3d_core.train.baseline import TrainConfig, train_baseline

KINDS = ("addition", "removal")
"""The chain's ground-truth masks per batch photo (`masks/<stem>_<kind>.png`)."""


def _score(model: GaussianModel, cam: Camera, photo: Tensor, scale: float, keep: Tensor | None) -> float:
    """PSNR of the model's render at `cam` (resized by `scale`) against `photo` [H, W, 3], on the
    pixels of `keep` [H, W] bool (all when None) that stay whole after resizing."""
    w, h = max(1, round(cam.width * scale)), max(1, round(cam.height * scale))
    with torch.no_grad():
        image = rasterize(model, cam.scaled(w, h)).color.clamp(0, 1)
    truth = resize(photo, w, h)
    if keep is None:
        return psnr(image, truth)
    return psnr(image, truth, resize(keep[..., None].float(), w, h)[..., 0] > 0.99)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--chain", type=Path, required=True, help="the --work folder of a bench_chain --keep run"
    )
    parser.add_argument("--schedule", action="append", required=True, help="NAME=JSON of TrainConfig fields")
    parser.add_argument("--iterations", type=int, default=1500)
    parser.add_argument("--scale", type=float, default=0.5, help="TrainConfig.resolution_scale")
    parser.add_argument("--batches", type=int, default=3, help="score the first this many batches")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    bundle = load_bundle(args.chain / "v1")
    sfm = read_sfm_model(bundle.sfm_dir)
    cams = list(bundle.cameras)
    photos = [load_image(bundle.image_path(c.name)) for c in cams]
    given = json.loads((args.chain / "chain" / "cameras.json").read_text())
    mapped = cameras_into_bundle_frame(bundle, {k: Camera.from_dict(v) for k, v in given.items()})
    walk = sorted(
        p for p in (args.chain / "chain" / "tests" / "0").glob("*.png") if "_unchanged" not in p.stem
    )
    batch = []
    for step in range(1, args.batches + 1):
        folder = args.chain / "chain" / "steps" / str(step)
        for p in sorted((folder / "images").glob("*.png")):
            change = [load_image(folder / "masks" / f"{p.stem}_{k}.png")[..., 0] > 0.5 for k in KINDS]
            batch.append((p, ~(change[0] | change[1])))
    for spec in args.schedule:
        name, _, text = spec.partition("=")
        fields = json.loads(text or "{}")
        cfg = replace(TrainConfig(iterations=args.iterations, resolution_scale=args.scale), **fields)
        t0 = time.perf_counter()
        model = train_baseline(cams, photos, sfm.points.float(), sfm.colors.float(), cfg).model
        seconds = time.perf_counter() - t0
        walk_psnr = [_score(model, mapped[p.stem], load_image(p), args.scale, None) for p in walk]
        batch_psnr = [_score(model, mapped[p.stem], load_image(p), args.scale, keep) for p, keep in batch]
        row = {"schedule": name, "fields": fields, "iterations": args.iterations, "scale": args.scale,
               "seconds": round(seconds), "gaussians": len(model), "walk_psnr": float(np.mean(walk_psnr)),
               "batch_unchanged_psnr": float(np.mean(batch_psnr))}  # fmt: skip
        print(json.dumps(row), flush=True)
        if args.out:
            with args.out.open("a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
