"""Baseline building: SfM registration and pose accuracy, 3DGS training time and held-out PSNR/SSIM.

    .venv/bin/python benchmarks/bench_baseline.py [--scenes room0,room1,room2,blender] [--minutes 10]
        [--work /tmp/scar3d_bench_baseline] [--write docs/benchmarks.md]

Synthetic scenes are the standard suite's rooms (generated into --work when missing); `blender`
is ../shared/data/blender_dev/scene2/pre when present. Every 8th registered view is held out of
training and used for PSNR/SSIM (pre-change views: nothing in them changed). Poses are compared
with the ground-truth cameras after a similarity alignment.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from bench_render import machine, write_section

from scar3d_core.pipeline import evaluate
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.imageio import load_image
from scar3d_core.sfm import reconstruct
from scar3d_core.sfm.align import pose_errors
from scar3d_core.sfm.model import read_sfm_model
from scar3d_core.synthetic import generate_scenario, get_suite
from scar3d_core.train import TrainConfig, train_baseline

MARK = "bench_baseline"
BLENDER = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "blender_dev" / "scene2" / "pre"
HOLDOUT_EVERY = 8


def scene_inputs(name: str, work: Path) -> tuple[Path, dict[str, Camera]]:
    """Pre-change images and their ground-truth cameras (by file stem) of a scene."""
    if name == "blender":
        images, cameras = BLENDER / "images", BLENDER / "cameras.json"
    else:
        folder = work / "scenes" / name
        if not (folder / "cameras.json").exists():
            # Any scenario of the room: they share its pre-change walk.
            suite = get_suite("standard")
            generate_scenario(folder, suite[next(n for n in suite if n.startswith(f"{name}_"))])
        images, cameras = folder / "pre" / "images", folder / "cameras.json"
    return images, {n: Camera.from_dict(e, n) for n, e in json.loads(cameras.read_text()).items()}


def run(name: str, work: Path, minutes: float) -> dict[str, object]:
    images_dir, gt = scene_inputs(name, work)
    t0 = time.perf_counter()
    sfm = reconstruct(images_dir, work / "sfm" / name)
    sfm_seconds = time.perf_counter() - t0
    model = read_sfm_model(sfm.model_dir)
    est = np.array([c.cam_from_world.numpy() for c in model.cameras])
    ref = np.array([gt[Path(c.name).stem].cam_from_world.numpy() for c in model.cameras])
    errors = pose_errors(est, ref)
    held = model.cameras[::HOLDOUT_EVERY]
    train_cams = [c for i, c in enumerate(model.cameras) if i % HOLDOUT_EVERY]
    held_images = [load_image(images_dir / c.name) for c in held]
    curve: list[tuple[float, int, float]] = []

    def snapshot(iteration: int, m) -> None:  # type: ignore[no-untyped-def]
        curve.append((0.0, iteration, evaluate(m, held, held_images)["psnr"]))

    config = replace(TrainConfig(), max_seconds=60 * minutes)
    result = train_baseline(train_cams, [load_image(images_dir / c.name) for c in train_cams], model.points,
                            model.colors, config, snapshot=snapshot, snapshot_every=250)  # fmt: skip
    final = evaluate(result.model, held, held_images)
    # Training time at each snapshot, from the trainer's own clock (snapshots excluded).
    train_times = {h["iteration"]: h["seconds"] for h in result.history}
    curve = [(train_times.get(it, t), it, p) for t, it, p in curve]
    return {
        "scene": name,
        "images": len(sfm.registered) + len(sfm.unregistered),
        "registered": len(sfm.registered),
        "attempt": sfm.attempt,
        "sfm_seconds": sfm_seconds,
        "rot_deg": errors.median_rotation_deg,
        "center_frac": errors.median_center_error_fraction,
        "train_seconds": result.seconds,
        "iterations": result.iterations,
        "gaussians": len(result.model),
        "psnr": final["psnr"],
        "ssim": final["ssim"],
        "held_out": final["views"],
        "curve": curve,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scenes", default="room0,blender")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--work", type=Path, default=Path("/tmp/scar3d_bench_baseline"))
    parser.add_argument("--write", type=Path, default=None)
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="take a scene's figures from --work/results/<scene>.json if present",
    )
    args = parser.parse_args()
    torch.set_num_threads(2)
    rows = []
    for name in args.scenes.split(","):
        if name == "blender" and not BLENDER.is_dir():
            print("skipping blender: ../shared/data/blender_dev not found")
            continue
        cached = args.work / "results" / f"{name}.json"
        if args.reuse and cached.exists():
            r = json.loads(cached.read_text())
        else:
            r = run(name, args.work, args.minutes)
            cached.parent.mkdir(parents=True, exist_ok=True)
            cached.write_text(json.dumps(r))
        rows.append(r)
        print(json.dumps({k: v for k, v in r.items() if k != "curve"}), flush=True)
        print(
            "curve (s, iteration, held-out PSNR):",
            [(round(t), i, round(p, 2)) for t, i, p in r["curve"]],
            flush=True,
        )  # type: ignore[union-attr]
    lines = [
        f"<!-- {MARK}:start -->",
        "## Baseline building (SfM + 3DGS training on the CPU)",
        "",
        f"`benchmarks/bench_baseline.py`, {time.strftime('%Y-%m-%d')}, on {machine()}. Default `SfmConfig` "
        f"and `TrainConfig` (one configuration for every scene), training capped at {args.minutes:g} min; "
        f"every {HOLDOUT_EVERY}th registered view held out for PSNR/SSIM; pose errors after similarity "
        "alignment "
        "to the ground-truth cameras (centre error as a fraction of the camera path's extent).",
        "",
        "| scene | registered | SfM s | median rot. err. | median centre err. | train s | iterations "
        "| Gaussians | held-out PSNR | SSIM |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['registered']}/{r['images']} ({r['attempt']}) | {r['sfm_seconds']:.0f} "
            f"| {r['rot_deg']:.3f}° | {100 * r['center_frac']:.2f}% | {r['train_seconds']:.0f} "
            f"| {r['iterations']} | {r['gaussians']:,} | {r['psnr']:.2f} dB | {r['ssim']:.3f} |"
        )
    lines += ["", "Held-out PSNR against training time (seconds: dB):", ""]
    for r in rows:
        pts = ", ".join(f"{t:.0f}: {p:.2f}" for t, _, p in r["curve"])  # type: ignore[union-attr]
        lines.append(f"- {r['scene']}: {pts}")
    lines.append(f"<!-- {MARK}:end -->")
    if args.write:
        write_section(args.write, "\n".join(lines) + "\n", MARK)
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
