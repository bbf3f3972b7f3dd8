"""Contact sheets of a generated scenario for checking it by eye."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from scar3d_core.synthetic.dataset import SyntheticScene


def contact_sheet(scene: SyntheticScene, out: Path, pre_count: int = 8) -> Path:
    """Rows: a sample of pre views; post views; post views with masks (green addition, red removal)."""
    pre_names = scene.splits["pre"][:: max(1, len(scene.splits["pre"]) // pre_count)][:pre_count]
    post_names = scene.splits["post"] + scene.splits["test"]
    w, h = scene.cameras[post_names[0]].width, scene.cameras[post_names[0]].height
    cols = max(len(pre_names), len(post_names))
    sheet = Image.new("RGB", (cols * w, 3 * h), (30, 30, 30))
    for i, name in enumerate(pre_names):
        sheet.paste(Image.open(scene.image_path(name)).convert("RGB"), (i * w, 0))
    for i, name in enumerate(post_names):
        image = np.asarray(Image.open(scene.image_path(name)).convert("RGB")).astype(np.float32)
        sheet.paste(Image.fromarray(image.astype(np.uint8)), (i * w, h))
        add, rem = (m.numpy() for m in scene.masks(name))
        overlay = image * 0.45
        overlay[add] = 0.4 * image[add] + 0.6 * np.array([40, 230, 60])
        overlay[rem] = 0.4 * image[rem] + 0.6 * np.array([240, 40, 40])
        overlay[add & rem] = np.array([250, 220, 40])
        sheet.paste(Image.fromarray(overlay.astype(np.uint8)), (i * w, 2 * h))
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out
