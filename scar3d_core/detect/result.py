"""The change result bundle of one batch (DESIGN.md): result.json and views/<name>/*.png."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from scar3d_core.detect.detect import DetectionResult
from scar3d_core.scene.bundle import atomic_folder
from scar3d_core.scene.imageio import save_image
from scar3d_core.sfm.localize import Registration

RESULT_FORMAT = "scar3d-change-result"
RESULT_FORMAT_VERSION = 1


def write_result(out: str | os.PathLike[str], registrations: list[Registration], detection: DetectionResult,
                 extra: dict[str, Any] | None = None) -> Path:  # fmt: skip
    """Write the result folder atomically (a temporary sibling renamed into place)."""
    out = Path(out)
    with atomic_folder(out) as tmp:
        by_name = {v.name: v for v in detection.views}
        views = []
        for reg in registrations:
            entry: dict[str, Any] = reg.to_dict()
            view = by_name.get(reg.name)
            if view is not None:
                folder = tmp / "views" / Path(reg.name).stem
                folder.mkdir(parents=True)
                files = {}
                for kind, mask in (
                    ("change", view.change),
                    ("addition", view.addition),
                    ("removal", view.removal),
                ):
                    save_image(folder / f"{kind}.png", mask.float())
                    files[kind] = f"views/{folder.name}/{kind}.png"
                entry["masks"] = files
                entry["regions"] = view.regions
                entry["changed_fraction"] = float(view.change.float().mean())
            views.append(entry)
        doc = {
            "format": RESULT_FORMAT,
            "format_version": RESULT_FORMAT_VERSION,
            "views": views,
            "objects": [o.to_dict() for o in detection.objects],
            "seconds": {k: round(v, 3) for k, v in detection.seconds.items()},
            **(extra or {}),
        }
        (tmp / "result.json").write_text(json.dumps(doc, indent=1))
    return out
