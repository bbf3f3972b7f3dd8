"""Detection and scene update of post-change batches, run through the CLI as a user would.

    .venv/bin/python benchmarks/bench_update.py [--work /work/cache] [--scenarios room0_remove4,...]
        [--iterations 300] [--write docs/benchmarks.md]

For each scenario (WORK/suite2/<name>, from `scar3d synth --suite standard`) and its room's baseline
(WORK/bundles/<room>, from `scar3d baseline build`): `scar3d detect` on the 8 post views, then
`scar3d update` of the baseline with that result. Reports the wall time of each command and the
stages of the update from the new version's manifest. Run it alone: the CPU kernels slow down by
several times when another process shares the two cores.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from bench_registration import run
from bench_render import machine, publish

MARK = "bench_update"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--work", type=Path, default=Path("/work/cache"))
    parser.add_argument("--scenarios", default="room0_remove4,room0_insert1,room0_translate2")
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    out_root = args.work / "bench_update"
    shutil.rmtree(out_root, ignore_errors=True)
    rows = []
    for name in args.scenarios.split(","):
        scen = args.work / "suite2" / name
        bundle = args.work / "bundles" / name.split("_")[0]
        if not (scen / "post" / "images").is_dir() or not (bundle / "manifest.json").is_file():
            sys.exit(f"{name}: need {scen}/post/images and {bundle}; see the module docstring")
        result, new = out_root / name / "result", out_root / name / "v2"
        t_detect = run(["detect", str(bundle), str(scen / "post" / "images"), "--out", str(result)])
        t_update = run(
            ["update", str(bundle), str(result), "--out", str(new), "--iterations", str(args.iterations)]
        )
        info = json.loads((new / "manifest.json").read_text())["update"]
        doc = json.loads((result / "result.json").read_text())
        rows.append((name, t_detect, doc["seconds"], t_update, info))
        print(name, f"detect {t_detect:.1f} s, update {t_update:.1f} s", info["seconds"], flush=True)
    lines = [
        f"<!-- {MARK}:start -->",
        "## Detection and scene update of an 8-view batch (`scar3d detect`, `scar3d update`)",
        "",
        f"`benchmarks/bench_update.py`, {time.strftime('%Y-%m-%d')}, {machine()}; 320x240 photos, "
        f"{args.iterations} update steps. Wall times of the CLI commands (process start and model loading "
        "included); detection's time includes registering the batch.",
        "",
        "| scenario | detect (s) | of which registration / detection (s) | update (s) "
        "| seed / fit / select (s) | Gaussians removed / seeded / added |",
        "|---|---|---|---|---|---|",
    ]
    for name, t_detect, det, t_update, info in rows:
        s = info["seconds"]
        lines.append(
            f"| {name} | {t_detect:.1f} | "
            f"{det.get('registration', 0):.1f} / {det.get('total_detection', 0):.1f} | "
            f"{t_update:.1f} | {s.get('seed', 0):.1f} / {s.get('fit', 0):.1f} / {s.get('select', 0):.1f} | "
            f"{info['removed']} / {info['seeded']} / {info['added']} |"
        )
    publish(lines, MARK, args.write)


if __name__ == "__main__":
    main()
