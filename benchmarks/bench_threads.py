"""Rasterizer speed at one and two threads, alone and beside busy processes: why `make test`
runs pytest with one thread per process (Makefile, `PYTEST_THREADS`).

    .venv/bin/python benchmarks/bench_threads.py [--busy 2] [--repeats 20]

Each case runs in a fresh process with OMP_NUM_THREADS and NUMBA_NUM_THREADS set; it renders a
`surface_scene` (60k Gaussians) at 320x240 `--repeats` times after one warm-up render and reports
the total seconds. "Beside busy processes": `--busy` pure-Python loops run meanwhile, as the two
test workers, their servers and job processes keep two cores busy. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

CHILD = """
import sys, time, torch
from scar3d_core.render import rasterize
from scar3d_core.scene.random_scene import default_camera, surface_scene
cam = default_camera(320, 240)
model = surface_scene(60_000, cam, seed=0)
with torch.no_grad():
    rasterize(model, cam)
    t = time.perf_counter()
    for _ in range(int(sys.argv[1])):
        rasterize(model, cam)
print(time.perf_counter() - t)
"""


def run_case(threads: int, busy: int, repeats: int) -> float:
    """Seconds of `repeats` renders in a fresh process at `threads` threads beside `busy` loops."""
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "NUMBA_NUM_THREADS": str(threads)}
        out = subprocess.run([sys.executable, "-c", CHILD, str(repeats)], env=env, check=True,
                             capture_output=True, text=True)  # fmt: skip
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--busy", type=int, default=2, help="busy processes beside the renders")
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    print(f"{time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, {args.repeats} renders at 320x240\n")
    print("| threads | alone (s) | beside busy processes (s) |\n|---|---|---|")
    for threads in (1, 2):
        alone = run_case(threads, 0, args.repeats)
        busy = run_case(threads, args.busy, args.repeats)
        print(f"| {threads} | {alone:.2f} | {busy:.2f} |", flush=True)


if __name__ == "__main__":
    main()
