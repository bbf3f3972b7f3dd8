"""Rasterizer speed on scenes shaped like trained ones: forward, forward+backward, trace, peak memory.

    .venv/bin/python benchmarks/bench_render.py [--repeats 10] [--write docs/benchmarks.md]

Scenes come from `scar3d_core.scene.random_scene.surface_scene`: Gaussians on the walls of a
room filling the view, median screen radius ~3 px, opacities uniform in (0.05, 0.99), SH degree 3.
Times are medians over `--repeats` runs after one warm-up run (which also compiles or loads the
kernels). Each case runs in a fresh process; peak memory is that process's peak resident set
minus its resident set once the scene is built (torch, numba and the scene itself excluded).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numba
import torch

from scar3d_core.render import RasterConfig, _cpu, rasterize, trace
from scar3d_core.render.projection import project_gaussians
from scar3d_core.render.sh import sh_to_rgb
from scar3d_core.scene.random_scene import default_camera, surface_scene

SIZES = [(320, 240), (640, 480)]
COUNTS = [10_000, 100_000, 300_000]
MARK = "bench_render"


def _rss_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field):
                return int(line.split()[1])
    return 0


def _median_ms(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


def bench_case(n: int, width: int, height: int, repeats: int) -> dict[str, float]:
    camera = default_camera(width, height)
    model = surface_scene(n, camera, seed=0)
    params = model.requires_grad_()
    mask = torch.zeros(height, width, dtype=torch.bool)
    mask[height // 4 : 3 * height // 4, width // 4 : 3 * width // 4] = True

    def forward() -> None:
        with torch.no_grad():
            rasterize(params, camera)

    def forward_backward() -> None:
        out = rasterize(params, camera)
        (out.color.sum() + out.depth.mean() + out.alpha.sum()).backward()

    def traced() -> None:
        trace(params, camera, mask)

    base = _rss_kib("VmRSS")
    row = {
        "forward": _median_ms(forward, repeats),
        "forward_backward": _median_ms(forward_backward, repeats),
        "trace": _median_ms(traced, repeats),
    }
    row["peak_mib"] = max(_rss_kib("VmHWM") - base, 0) / 1024.0
    with torch.no_grad():
        out = rasterize(params, camera)
    radii = out.radii[out.radii > 0].float()
    row["median_radius"] = radii.median().item()
    row["coverage"] = out.alpha.mean().item()
    row["visible"] = out.visible.float().mean().item()
    return row


def breakdown(n: int, width: int, height: int, repeats: int) -> dict[str, float]:
    """Where the forward time goes, stage by stage."""
    camera = default_camera(width, height)
    model = surface_scene(n, camera, seed=0)
    cfg = RasterConfig()
    with torch.no_grad():
        opac = model.opacities
        proj = project_gaussians(model.means, model.quats, model.log_scales, opac, camera, cfg)
        rgb = sh_to_rgb(model.sh, model.means, camera.center.float())
        feats = torch.cat([rgb, proj.depths[:, None]], 1)
        out = {
            "projection (torch)": _median_ms(
                lambda: project_gaussians(model.means, model.quats, model.log_scales, opac, camera, cfg),
                repeats,
            ),
            "SH colour (torch)": _median_ms(
                lambda: sh_to_rgb(model.sh, model.means, camera.center.float()), repeats
            ),
            "depth sort + tile binning": _median_ms(
                lambda: _cpu.bin_projection(proj, width, height), repeats
            ),
            "compositing (kernel + autograd wrapper)": _median_ms(
                lambda: _cpu.composite(proj, opac, feats, width, height, cfg), repeats
            ),
        }
        out["compositing (kernel + autograd wrapper)"] -= out[
            "depth sort + tile binning"
        ]  # composite() bins too
        bins = _cpu.bin_projection(proj, width, height)
        out["tile entries"] = float(bins.entries.shape[0])
    return out


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, numba {numba.__version__} ({numba.get_num_threads()} threads), "
        f"torch {torch.__version__} ({torch.get_num_threads()} threads), Python {platform.python_version()}"
    )


def render_markdown(
    rows: list[tuple[int, int, int, dict[str, float]]], parts: dict[str, float], repeats: int
) -> str:
    lines = [
        f"<!-- {MARK}:start -->",
        "## Rendering (CPU kernels)",
        "",
        f"`benchmarks/bench_render.py`, {time.strftime('%Y-%m-%d')}, on {machine()}.",
        f"Median of {repeats} runs after a warm-up; float32; scenes from `surface_scene` "
        "(Gaussians on room surfaces filling the view, opacities uniform in (0.05, 0.99), SH degree 3).",
        "",
        "| Gaussians | image | forward ms | forward+backward ms | trace ms | peak MiB | median radius px "
        "| coverage | visible |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n, w, h, r in rows:
        lines.append(
            f"| {n:,} | {w}x{h} | {r['forward']:.1f} | {r['forward_backward']:.1f} | {r['trace']:.1f} "
            f"| {r['peak_mib']:.0f} | {r['median_radius']:.1f} | {r['coverage']:.2f} | {r['visible']:.2f} |"
        )
    lines += [
        "",
        "Coverage is the mean rendered alpha; visible the fraction of Gaussians that touch a pixel.",
        "",
        "Forward time by stage, 100k Gaussians at 640x480:",
        "",
        "| stage | ms |",
        "|---|---:|",
    ]
    for name, value in parts.items():
        lines.append(f"| {name} | {value:,.0f} |" if name == "tile entries" else f"| {name} | {value:.1f} |")
    lines.append(f"<!-- {MARK}:end -->")
    return "\n".join(lines) + "\n"


def write_section(path: Path, section: str, mark: str = MARK) -> None:
    """Replace one benchmark's section (between its start/end marks) of a shared markdown file."""
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    start, end = f"<!-- {mark}:start -->", f"<!-- {mark}:end -->"
    if start in text and end in text:
        before, rest = text.split(start, 1)
        after = rest.split(end, 1)[1].lstrip("\n")
        text = before + section + ("\n" + after if after else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def publish(lines: list[str], mark: str, path: Path | None) -> None:
    """Close a benchmark's markdown section (`lines` from its start mark on), print it and, with a
    `path`, write it there (`write_section`)."""
    text = "\n".join([*lines, f"<!-- {mark}:end -->"]) + "\n"
    print(text)
    if path:
        write_section(path, text, mark)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument(
        "--write", type=Path, default=None, help="markdown file to update (docs/benchmarks.md)"
    )
    parser.add_argument(
        "--case", default=None, help=argparse.SUPPRESS
    )  # "n,width,height": one case, JSON out
    args = parser.parse_args()
    if args.case:
        n, width, height = (int(v) for v in args.case.split(","))
        print(json.dumps(bench_case(n, width, height, args.repeats)))
        return
    rows = []
    for width, height in SIZES:
        for n in COUNTS:
            cmd = [
                sys.executable,
                __file__,
                "--case",
                f"{n},{width},{height}",
                "--repeats",
                str(args.repeats),
            ]
            done = subprocess.run(cmd, check=True, capture_output=True, text=True)
            r = json.loads(done.stdout.strip().splitlines()[-1])
            rows.append((n, width, height, r))
            print(
                f"{n:>8,} {width}x{height}: forward {r['forward']:7.1f} ms"
                f"  fwd+bwd {r['forward_backward']:7.1f} ms  trace {r['trace']:7.1f} ms"
                f"  peak {r['peak_mib']:6.0f} MiB  radius {r['median_radius']:.1f}"
                f"  coverage {r['coverage']:.2f}",
                flush=True,
            )
    parts = breakdown(100_000, 640, 480, args.repeats)
    for name, value in parts.items():
        print(f"  {name}: {value:.1f}")
    section = render_markdown(rows, parts, args.repeats)
    if args.write:
        write_section(args.write, section)
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
