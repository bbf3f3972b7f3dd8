"""What the baseline's photos explain of each change object, against the ground truth.

On the registrations a `sweep_detect.py` run kept (`WORK/registrations`), detects each scenario with
`DetectConfig.consistency` measuring but dropping nothing, and prints per change object its label,
pixels, the share of them the warped baseline photos could judge and the share of those they
explain, and the share of its pixels inside the ground-truth change (0: a false object). This is
the evidence behind `ConsistencyConfig.max_explained` (docs/detection.md).

    python benchmarks/consistency_check.py --work /tmp/W --suite standard --suite nochange \\
        [--scenarios room0_none,...] [--config '{"consistency": {"search_px": 3}}'] [--out F.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sweep_detect import _truth, cached_registrations  # noqa: E402

from scar3d_core.configio import config_from_dict  # noqa: E402
from scar3d_core.detect import DetectConfig, detect_changes  # noqa: E402
from scar3d_core.detect.reference import BaselinePhotos  # noqa: E402
from scar3d_core.eval.suite import ensure_baseline  # noqa: E402
from scar3d_core.scene.bundle import load_bundle  # noqa: E402
from scar3d_core.scene.imageio import load_image  # noqa: E402
from scar3d_core.synthetic import get_suite  # noqa: E402


def check(work: Path, name: str, overrides: dict[str, Any], iterations: int | None) -> list[dict[str, Any]]:
    """Per change object of one scenario: label, pixels, judged / explained shares, truth share."""
    folder = work / "suite" / name
    bundle_dir = ensure_baseline(work, name, 0, None, iterations, print)
    bundle = load_bundle(bundle_dir)
    regs = cached_registrations(bundle_dir, folder / "post" / "images", work / "registrations" /
                                f"{bundle_dir.name}.{name}.pt")  # fmt: skip
    good = [r for r in regs if r.registered and r.camera is not None]
    views = [(r.camera, load_image(folder / "post" / "images" / r.name)) for r in good]
    truth = [_truth(folder, r.name, "addition") | _truth(folder, r.name, "removal") for r in good]
    data = {"consistency": {"enabled": True, "max_explained": 2.0}}
    for key, value in overrides.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    cfg = config_from_dict(DetectConfig, data)
    result = detect_changes(bundle.model, views, cfg, baseline_photos=BaselinePhotos.of_bundle(bundle))
    rows = []
    for obj in result.objects:
        own = [(v.owner.numpy() == obj.id) if v.owner is not None else np.zeros_like(t) for v, t in
               zip(result.views, truth, strict=True)]  # fmt: skip
        pixels = sum(int(o.sum()) for o in own)
        inside = sum(int((o & t).sum()) for o, t in zip(own, truth, strict=True))
        e = result.evidence.get(obj.id)
        rows.append({
            "scenario": name, "object": obj.id, "label": obj.label, "pixels": pixels,
            "views": len(obj.views), "judged": e.judged_share if e else 0.0,
            "explained": e.explained_share if e else 0.0, "truth": inside / pixels if pixels else 0.0,
        })  # fmt: skip
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--suite", action="append", help="standard (default) and/or nochange")
    parser.add_argument("--scenarios", default="", help="comma-separated scenario names (default: all)")
    parser.add_argument("--config", default="{}", help="DetectConfig fields (JSON)")
    parser.add_argument("--iterations", type=int, default=None, help="training steps of baselines built here")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    wanted = {s for s in args.scenarios.split(",") if s}
    rows: list[dict[str, Any]] = []
    for suite in args.suite or ["standard"]:
        for name in get_suite(suite):
            if wanted and name not in wanted:
                continue
            if not (args.work / "suite" / name / "changes.json").exists():
                print(f"{name}: not generated in {args.work} (run sweep_detect.py first)")
                continue
            for row in check(args.work, name, json.loads(args.config), args.iterations):
                rows.append(row)
                print(f"{row['scenario']} #{row['object']} {row['label']}: {row['pixels']} px in "
                      f"{row['views']} views, judged {row['judged']:.2f}, explained {row['explained']:.2f}, "
                      f"in the truth {row['truth']:.2f}", flush=True)  # fmt: skip
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
