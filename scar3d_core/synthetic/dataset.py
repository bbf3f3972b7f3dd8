"""Read a generated scenario folder (layout in docs/datasets.md)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image
from torch import Tensor

from scar3d_core.errors import Scar3dError
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.imageio import load_image

SPLITS = ("pre", "post", "test", "walk")
"""Views of a scenario: the baseline's walk, the batch, the targeted test views, the held-out walk views."""


class DatasetError(Scar3dError):
    """A scenario folder is incomplete or inconsistent."""


@dataclass
class SyntheticScene:
    """A scenario on disk: cameras per split, images, masks and per-pixel ground truth."""

    root: Path
    cameras: dict[str, Camera]
    splits: dict[str, list[str]]  # split -> view names, in order
    changes: dict[str, Any]  # the parsed changes.json

    def split_of(self, name: str) -> str:
        for split, names in self.splits.items():
            if name in names:
                return split
        raise DatasetError(f"{self.root}: no view named {name!r}")

    def image_path(self, name: str) -> Path:
        return self.root / self.split_of(name) / "images" / f"{name}.png"

    def image(self, name: str) -> Tensor:  # [H, W, 3] float32
        return load_image(self.image_path(name))

    def masks(self, name: str) -> tuple[Tensor, Tensor]:
        """(addition, removal) bool [H, W] of a post, test or walk view."""
        split = self.split_of(name)
        if split == "pre":
            raise DatasetError(f"{name} is a pre-change view: it has no change masks")
        folder = self.root / split / "masks"
        return tuple(  # type: ignore[return-value]
            torch.from_numpy(np.asarray(Image.open(folder / f"{name}_{kind}.png")) > 127)
            for kind in ("addition", "removal")
        )

    def truth(self, name: str) -> dict[str, Tensor]:
        """ids_pre, ids_post (int32 [H, W]), depth_pre, depth_post (float32 [H, W]) of a post/test view."""
        with np.load(self.root / self.split_of(name) / "gt" / f"{name}.npz") as data:
            return {k: torch.from_numpy(data[k]) for k in ("ids_pre", "ids_post", "depth_pre", "depth_post")}

    def split_cameras(self, split: str) -> list[Camera]:
        return [self.cameras[n] for n in self.splits[split]]


def load_scene(path: str | os.PathLike[str]) -> SyntheticScene:
    """Load a scenario folder written by `generate_scenario`; checks that every listed file exists."""
    root = Path(path)
    for name in ("cameras.json", "changes.json"):
        if not (root / name).exists():
            raise DatasetError(f"{root}: missing {name}; is this a folder written by `scar3d synth`?")
    raw = json.loads((root / "cameras.json").read_text())
    cameras = {name: Camera.from_dict(entry, name) for name, entry in raw.items()}
    splits = {s: [n for n, e in raw.items() if e.get("split") == s] for s in SPLITS}
    missing = [
        str(p.relative_to(root))
        for s, names in splits.items()
        for n in names
        for p in [root / s / "images" / f"{n}.png"]
        + (
            [root / s / "masks" / f"{n}_addition.png", root / s / "masks" / f"{n}_removal.png"]
            if s != "pre"
            else []
        )
        if not p.exists()
    ]
    if missing:
        raise DatasetError(
            f"{root}: {len(missing)} files listed in cameras.json are missing, e.g. {missing[:3]}"
        )
    return SyntheticScene(root, cameras, splits, json.loads((root / "changes.json").read_text()))
