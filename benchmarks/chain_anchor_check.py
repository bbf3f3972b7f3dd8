"""Does a chain step's update repair the baseline or add to it? Measured on v1's own photos.

For each given step k of a `bench_chain.py --keep` run, versions k and k + 1 are rendered at the
cameras of version 1's photos (the pre-change state); on the pixels where the two renders differ
by more than `--changed` (any channel), the mean L1 error of each against the photo. A repair of
the baseline would lower it; an added object (absent from the old photos) raises it.

    python benchmarks/chain_anchor_check.py --chain /tmp/chain 8 17
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

import scar3d_core.colmap_import  # noqa: F401 - cv2 before pycolmap
from scar3d_core.render import rasterize
from scar3d_core.scene.bundle import load_bundle
from scar3d_core.scene.imageio import load_image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--chain", type=Path, required=True, help="a bench_chain --keep --work")
    parser.add_argument("steps", type=int, nargs="+")
    parser.add_argument("--changed", type=float, default=0.05, help="render difference that counts")
    parser.add_argument("--min-pixels", type=int, default=20, help="skip views with fewer changed pixels")
    args = parser.parse_args()
    first = load_bundle(args.chain / "v1")
    photos = {c.name: load_image(first.image_path(c.name)) for c in first.cameras}
    for k in args.steps:
        before, after = load_bundle(args.chain / f"v{k}"), load_bundle(args.chain / f"v{k + 1}")
        pixels, err_before, err_after, views = 0, 0.0, 0.0, 0
        for cam in first.cameras:
            with torch.no_grad():
                a = rasterize(before.model, cam).color.clamp(0, 1)
                b = rasterize(after.model, cam).color.clamp(0, 1)
            changed = (a - b).abs().amax(-1) > args.changed
            n = int(changed.sum())
            if n < args.min_pixels:
                continue
            photo = photos[cam.name]
            err_before += float((a - photo).abs().mean(-1)[changed].sum())
            err_after += float((b - photo).abs().mean(-1)[changed].sum())
            pixels, views = pixels + n, views + 1
        update = after.manifest.get("update", {})
        print(json.dumps({"step": k, "removed": update.get("removed"), "added": update.get("added"),
                          "views": views, "pixels": pixels, "l1_before": err_before / max(pixels, 1),
                          "l1_after": err_after / max(pixels, 1)}), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
