"""Time to generate synthetic scenarios (60 pre + 8 post + 4 test views at 320x240, both states' truth).

    .venv/bin/python benchmarks/bench_synthetic.py [--write docs/benchmarks.md]

Each scenario is generated from scratch (no pre-change renders shared), in a fresh process so
that the first one pays the kernel compile/load like a user's first run would.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_render import machine, write_section

from scar3d_core.synthetic import generate_scenario, get_suite

MARK = "bench_synthetic"
SCENARIOS = ["room0_insert1", "room0_mixed4", "room1_translate4", "room2_rotate4"]
"""Three rooms; the pre-change walk of each is registered once."""


def registered_fraction(images: Path, work: Path) -> float:
    """Plain pycolmap SfM (SIFT, exhaustive matching, incremental mapping): largest model's share of views."""
    from scar3d_core.colmap_import import pycolmap

    db = work / "db.db"
    pycolmap.extract_features(db, images, camera_mode=pycolmap.CameraMode.SINGLE)
    pycolmap.match_exhaustive(db)
    models = pycolmap.incremental_mapping(db, images, work / "sparse")
    best = max((m.num_reg_images() for m in models.values()), default=0)
    return best / len(list(images.glob("*.png")))


def one(name: str, sfm: bool) -> dict[str, float]:
    config = get_suite("standard")[name]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        out = generate_scenario(Path(tmp) / name, config)
        seconds = time.perf_counter() - start
        views = json.loads((out / "changes.json").read_text())["views"]
        registered = registered_fraction(out / "pre" / "images", Path(tmp)) if sfm else float("nan")
    changed = sum(v["addition_fraction"] + v["removal_fraction"] for v in views.values()) / len(views)
    return {"seconds": seconds, "changed_fraction": changed, "registered": registered}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--write", type=Path, default=None)
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        name, sfm = args.case.split(",")
        print(json.dumps(one(name, sfm == "1")))
        return
    rows = []
    rooms_seen: set[str] = set()
    for name in SCENARIOS:
        room = name.split("_")[0]
        sfm = "1" if room not in rooms_seen else "0"  # the pre-change walk is the same for a room
        rooms_seen.add(room)
        cmd = [sys.executable, __file__, "--case", f"{name},{sfm}"]
        done = subprocess.run(cmd, check=True, capture_output=True, text=True)
        r = json.loads(done.stdout.strip().splitlines()[-1])
        rows.append((name, r))
        print(f"{name}: {r['seconds']:.1f} s, changed {100 * r['changed_fraction']:.1f}% of a view, "
              f"registered {r['registered']:.2f}")  # fmt: skip
    blender = (
        Path(__file__).resolve().parents[1]
        / ".."
        / "shared"
        / "data"
        / "blender_dev"
        / "scene2"
        / "pre"
        / "images"
    )
    blender_registered = None
    if blender.is_dir():
        with tempfile.TemporaryDirectory() as tmp:
            blender_registered = registered_fraction(blender, Path(tmp))
        print(f"blender_dev scene2 pre: plain pycolmap registers {100 * blender_registered:.0f}%")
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
        "Registered: share of the 60 pre-change views in the largest model of plain pycolmap 4.2.1 SfM "
        "(default SIFT, exhaustive matching, incremental mapping, one shared camera), once per room.",
        "",
        "| scenario | seconds | changed pixels per post/test view | pre views registered |",
        "|---|---:|---:|---:|",
    ]
    lines += [
        f"| {n} | {r['seconds']:.1f} | {100 * r['changed_fraction']:.1f}% | "
        + ("" if math.isnan(r["registered"]) else f"{100 * r['registered']:.0f}%")
        + " |"
        for n, r in rows
    ]
    if blender_registered is not None:
        lines += [
            "",
            "The same plain SfM on the path-traced dev scene (`../shared/data/blender_dev/scene2/pre`, "
            f"60 views, ~25° turns between neighbours) registers {100 * blender_registered:.0f}% of its "
            "views in the largest model: our generated walks are much easier to register than those "
            "photos (issue 4 must close the gap).",
        ]
    lines.append(f"<!-- {MARK}:end -->")
    if args.write:
        write_section(args.write, "\n".join(lines) + "\n", MARK)
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
