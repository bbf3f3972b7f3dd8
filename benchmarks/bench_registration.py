"""Registration of post-change batches against baselines, run through the CLI as a user would.

    .venv/bin/python benchmarks/bench_registration.py [--work /work/cache] [--minutes 8]
        [--scenarios all|room0_insert1,...] [--no-blender] [--write docs/benchmarks.md]

For every scenario of the standard suite (generated into WORK/suite2 when missing) the room's
baseline (WORK/bundles/<room>, built with `scar3d baseline build` when missing) registers the
scenario's post-change views with `scar3d register ... --ground-truth cameras.json`; the CLI maps
the ground truth into the bundle's frame through the baseline views and reports rotation and
image-centre pixel errors (at 320 px wide) of the PnP and of the refined poses. The path-traced dev
scene (../shared/data/blender_dev/scene2) is registered the same way against its own baseline.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from bench_render import machine, write_section

MARK = "bench_registration"
ROOT = Path(__file__).resolve().parents[1]
BLENDER = ROOT / ".." / "shared" / "data" / "blender_dev" / "scene2"
CLI = [sys.executable, "-m", "scar3d_core.cli"]


def run(args: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(CLI + args, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"scar3d {' '.join(args)} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return time.perf_counter() - t0


def bundle_for(name: str, images: Path, work: Path, minutes: float) -> Path:
    bundle = work / "bundles" / name
    if not (bundle / "manifest.json").exists():
        print(f"building baseline {name} ...", flush=True)
        run(
            [
                "baseline",
                "build",
                str(images),
                "--out",
                str(bundle),
                "--max-minutes",
                str(minutes),
                "--site",
                name,
            ]
        )
    return bundle


def register(bundle: Path, images: Path, truth: Path, out: Path, work: Path) -> dict[str, object]:
    seconds = run(["register", str(bundle), str(images), "--out", str(out), "--ground-truth", str(truth),
                   "--cache-dir", str(work / "index")])  # fmt: skip
    data = json.loads(out.read_text())
    data["wall_seconds"] = seconds
    return data


def summarise(results: dict[str, dict]) -> dict[str, float]:
    regs = [r for d in results.values() for r in d["registrations"]]
    views = [v for d in results.values() for v in d["errors"]["views"]]
    refined = [r["refinement"] for r in regs if r["refinement"] is not None]

    def med(key: str) -> float:
        return float(np.median([v[key] for v in views])) if views else float("nan")

    return {
        "photos": len(regs),
        "registered": sum(r["status"] == "registered" for r in regs),
        "pnp_rot": med("pnp_rotation_deg"),
        "ref_rot": med("refined_rotation_deg"),
        "pnp_px": med("pnp_center_px"),
        "ref_px": med("refined_center_px"),
        "p90_ref_px": float(np.percentile([v["refined_center_px"] for v in views], 90))
        if views
        else float("nan"),
        "accepted": sum(bool(f["accepted"]) for f in refined),
        "refined": len(refined),
        "sec_per_image": float(np.median([r["seconds"] for r in regs])),
        "batch_wall": float(np.median([d["wall_seconds"] for d in results.values()])),
        "batch_inner": float(
            np.median([sum(r["seconds"] for r in d["registrations"]) for d in results.values()])
        ),
    }


def row(label: str, s: dict[str, float]) -> str:
    return (
        f"| {label} | {s['registered']}/{s['photos']} ({100 * s['registered'] / s['photos']:.0f}%) | "
        f"{s['pnp_rot']:.3f} | {s['ref_rot']:.3f} | {s['pnp_px']:.2f} | {s['ref_px']:.2f} | "
        f"{s['p90_ref_px']:.2f} | {s['accepted']}/{s['refined']} | {s['sec_per_image']:.2f} | "
        f"{s['batch_inner']:.1f} / {s['batch_wall']:.1f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--work", type=Path, default=Path("/work/cache"))
    parser.add_argument("--minutes", type=float, default=8.0, help="training cap of baselines built here")
    parser.add_argument("--scenarios", default="all")
    parser.add_argument("--no-blender", action="store_true")
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    work: Path = args.work
    suite_dir = work / "suite2"
    if len(list(suite_dir.glob("*/changes.json"))) < 15:
        run(["synth", str(suite_dir), "--suite", "standard"])
    names = sorted(p.name for p in suite_dir.iterdir() if (p / "changes.json").exists())
    if args.scenarios != "all":
        names = [n for n in names if n in args.scenarios.split(",")]
    results: dict[str, dict] = {}
    for name in names:
        room = name.split("_")[0]
        scen = suite_dir / name
        first = sorted(suite_dir.glob(f"{room}_*"))[0]
        bundle = bundle_for(room, first / "pre" / "images", work, args.minutes)
        results[name] = register(bundle, scen / "post" / "images", scen / "cameras.json",
                                 work / "reg" / f"{name}.json", work)  # fmt: skip
        s = summarise({name: results[name]})
        print(row(name, s), flush=True)
    blender: dict[str, dict] = {}
    if not args.no_blender and BLENDER.is_dir():
        bundle = bundle_for("blender", BLENDER / "pre" / "images", work, args.minutes)
        pre = json.loads((BLENDER / "pre" / "cameras.json").read_text())
        for scen in sorted(p for p in BLENDER.iterdir() if p.name != "pre" and (p / "images").is_dir()):
            truth = work / "reg" / f"blender_{scen.name}_truth.json"
            truth.parent.mkdir(parents=True, exist_ok=True)
            truth.write_text(json.dumps({**pre, **json.loads((scen / "cameras.json").read_text())}))
            blender[scen.name] = register(
                bundle, scen / "images", truth, work / "reg" / f"blender_{scen.name}.json", work
            )
            print(row(f"blender {scen.name}", summarise({scen.name: blender[scen.name]})), flush=True)
    header = (
        "| scenarios | registered | rot. error PnP (deg) | refined | centre px PnP | refined | refined p90 | "
        "refinement kept | s / image | 8-image batch s (in process / CLI wall) |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [f"<!-- {MARK}:start -->", "## Registration of post-change batches (`scar3d register`)", "",
             f"Machine: {machine()}.", "",
             "Each scenario's 8 post-change views registered against its room's baseline (60 views, "
             f"{args.minutes:g}-minute training) through the CLI; errors against the ground-truth cameras "
             "mapped into the bundle's frame (similarity fitted on the baseline views' centres). Centre px: "
             "where the scene point at the image centre of the true camera lands in the estimated one, in "
             "pixels at 320x240. Medians over views; refinement kept = refined poses that passed the "
             "acceptance test.", "",
             header, row("standard suite (15)", summarise(results))]  # fmt: skip
    if blender:
        lines.append(row("blender_dev scene2 (all)", summarise(blender)))
    lines += ["", "Per scenario:", "", header]
    lines += [row(n, summarise({n: d})) for n, d in results.items()]
    lines += [row(f"blender {n}", summarise({n: d})) for n, d in blender.items()]
    lines += ["", f"<!-- {MARK}:end -->", ""]
    text = "\n".join(lines)
    print(text)
    if args.write:
        write_section(args.write, text, MARK)


if __name__ == "__main__":
    main()
