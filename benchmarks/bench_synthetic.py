"""Time to generate synthetic scenarios (60 pre + 8 post + 4 test views at 320x240, both states' truth).

    .venv/bin/python benchmarks/bench_synthetic.py [--write docs/benchmarks.md]

Each scenario is generated from scratch (no pre-change renders shared), in a fresh process so
that the first one pays the kernel compile/load like a user's first run would.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_render import machine, write_section

from scar3d_core.synthetic import generate_scenario, get_suite

MARK = "bench_synthetic"
SCENARIOS = ["room0_insert1", "room0_mixed4", "room1_translate4", "room2_rotate4"]


def one(name: str) -> dict[str, float]:
    config = get_suite("standard")[name]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        out = generate_scenario(Path(tmp) / name, config)
        seconds = time.perf_counter() - start
        views = json.loads((out / "changes.json").read_text())["views"]
    changed = sum(v["addition_fraction"] + v["removal_fraction"] for v in views.values()) / len(views)
    return {"seconds": seconds, "changed_fraction": changed}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--write", type=Path, default=None)
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        print(json.dumps(one(args.case)))
        return
    rows = []
    for name in SCENARIOS:
        done = subprocess.run(
            [sys.executable, __file__, "--case", name], check=True, capture_output=True, text=True
        )
        r = json.loads(done.stdout.strip().splitlines()[-1])
        rows.append((name, r))
        print(
            f"{name}: {r['seconds']:.1f} s, changed pixels {100 * r['changed_fraction']:.1f}% of a post view"
        )
    base = get_suite("standard")[SCENARIOS[0]]
    lines = [
        f"<!-- {MARK}:start -->",
        "## Synthetic scenario generation",
        "",
        f"`benchmarks/bench_synthetic.py`, {time.strftime('%Y-%m-%d')}, on {machine()}.",
        f"One scenario = {base.cameras.pre_views} pre + {base.cameras.post_views} post + "
        f"{base.cameras.test_views} test views at {base.cameras.width}x{base.cameras.height}, "
        f"{base.supersample}x{base.supersample} "
        "supersampling, shadows, masks/ids/depth of both states; each from scratch in a fresh process "
        "(first-run kernel compile or cache load included). Budget: 90 s.",
        "",
        "| scenario | seconds | changed pixels per post/test view |",
        "|---|---:|---:|",
    ]
    lines += [f"| {n} | {r['seconds']:.1f} | {100 * r['changed_fraction']:.1f}% |" for n, r in rows]
    lines.append(f"<!-- {MARK}:end -->")
    if args.write:
        write_section(args.write, "\n".join(lines) + "\n", MARK)
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
