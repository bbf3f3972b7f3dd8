"""The change result bundle of one batch (DESIGN.md): result.json and views/<name>/*.png.

Beyond DESIGN.md's list, each registered view also holds `photo.png` (the photo as detection saw
it) and `render.png` (the base version rendered from the view's registered camera, what the photo
was compared with), and `gaussians.npz` holds, per removal object, the indices into the base version's
`scene.ply` of the Gaussians to delete (`object_<id>`): what `scar3d update` needs, so a result
folder is enough to update the scene. Masks at extra target cameras (`detect/targets.py`, `scar3d
detect --targets`) go to targets/<name>/{change,addition,removal,render}.png and result.json's
`targets` list (name, camera, mask files, regions, changed fraction). `features.npz` holds the SIFT
features registration extracted from each registered photo at its own size, with the settings
used: the scene update's fold reuses them instead of extracting them again (1.6 s a photo here).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from scar3d_core.detect.detect import ChangeObject, DetectionResult
from scar3d_core.detect.regions import REMOVAL
from scar3d_core.detect.targets import TargetMasks
from scar3d_core.errors import Scar3dError
from scar3d_core.scene.bundle import atomic_folder
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.imageio import load_image, save_image
from scar3d_core.sfm.features import FeatureConfig, dequantise, quantise
from scar3d_core.sfm.localize import Registration

RESULT_FORMAT = "scar3d-change-result"
RESULT_FORMAT_VERSION = 1
GAUSSIANS_FILE = "gaussians.npz"
FEATURES_FILE = "features.npz"


def write_result(
    out: str | os.PathLike[str],
    registrations: list[Registration],
    detection: DetectionResult,
    extra: dict[str, Any] | None = None,
    photos: dict[str, Tensor] | None = None,
    targets: list[TargetMasks] | None = None,
    features: FeatureConfig | None = None,
) -> Path:
    """Write the result folder atomically (a temporary sibling renamed into place).

    Per detected view: views/<name>/{change,addition,removal}.png (0/255) and render.png (the
    baseline render [H, W, 3]); `photos`: name -> [H, W, 3] of the registered views, saved as
    views/<name>/photo.png; `targets`: masks at extra cameras, saved as targets/<name>/*.png;
    `features`: the SIFT settings registration used, to store the registered photos' features.
    Returns the folder."""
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
                save_image(folder / "render.png", view.render)
                files["render"] = f"views/{folder.name}/render.png"
                if photos is not None and reg.name in photos:
                    save_image(folder / "photo.png", photos[reg.name])
                    files["photo"] = f"views/{folder.name}/photo.png"
                entry["masks"] = files
                entry["regions"] = view.regions
                entry["changed_fraction"] = _fraction(view.change)
            views.append(entry)
        written = []
        for target in targets or []:
            folder = tmp / "targets" / Path(target.name).stem
            folder.mkdir(parents=True)
            files = {}
            for kind, image in (("change", target.change.float()), ("addition", target.addition.float()),
                                ("removal", target.removal.float()), ("render", target.render)):  # fmt: skip
                save_image(folder / f"{kind}.png", image)
                files[kind] = f"targets/{folder.name}/{kind}.png"
            written.append({"name": target.name, "camera": target.camera.to_dict(), "masks": files,
                            "regions": target.regions,
                            "changed_fraction": _fraction(target.change)})  # fmt: skip
        doc = {
            "format": RESULT_FORMAT,
            "format_version": RESULT_FORMAT_VERSION,
            "views": views,
            "objects": [o.to_dict() for o in detection.objects],
            "targets": written,
            "seconds": {k: round(v, 3) for k, v in detection.seconds.items()},
            **(extra or {}),
        }
        (tmp / "result.json").write_text(json.dumps(doc, indent=1))
        arrays: dict[str, Any] = {f"object_{o.id}": ids.numpy() for o, ids in removal_gaussians(detection)}
        np.savez_compressed(tmp / GAUSSIANS_FILE, **arrays)
        if features is not None:
            _write_features(tmp / FEATURES_FILE, registrations, features)
    return out


def _fraction(mask: Tensor) -> float:
    """The share of True pixels of a (H, W) bool mask, counted exactly (a float32 mean drifts by 1e-9)."""
    return int(mask.sum()) / mask.numel()


def _feature_settings(config: FeatureConfig) -> dict[str, Any]:
    """The settings that change what SIFT finds (not the thread count)."""
    return {k: v for k, v in asdict(config).items() if k != "num_threads"}


def _write_features(path: Path, registrations: list[Registration], config: FeatureConfig) -> None:
    """The registered photos' features: arrays f<k>_xy, f<k>_scale, f<k>_desc (uint8, COLMAP's
    quantisation) and a `meta` JSON of the settings and the view names. A view whose descriptors
    would not come back bit for bit from uint8 is left out (the fold then extracts it again)."""
    arrays: dict[str, Any] = {}
    names: list[str] = []
    for reg in registrations:
        if not reg.registered or reg.features is None:
            continue
        xy, scale, desc = reg.features
        packed = quantise(desc)
        if not np.array_equal(dequantise(packed), desc):
            continue
        k = len(names)
        arrays |= {f"f{k}_xy": xy, f"f{k}_scale": scale, f"f{k}_desc": packed}
        names.append(reg.name)
    meta = {"settings": _feature_settings(config), "views": names}
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)


def removal_gaussians(detection: DetectionResult) -> list[tuple[ChangeObject, Tensor]]:
    """(object, [K] int64 indices of the base Gaussians to delete) for every removal object."""
    regions = {r.id: r for r in detection.regions}
    return [(o, regions[o.id].kept) for o in detection.objects if o.label == REMOVAL and o.id in regions]


@dataclass
class ChangeResult:
    """A change result folder read back: what the scene update needs."""

    root: Path
    doc: dict[str, Any]
    removed: Tensor  # [R] int64 base Gaussians to delete (all removal objects)

    @property
    def base_version(self) -> int | None:
        value = self.doc.get("base_version")
        return None if value is None else int(value)

    def features(self, config: FeatureConfig) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """name -> (xy [M, 2], scale [M], descriptors [M, 128] float32) of the registered photos, when
        registration extracted them with `config`'s settings; {} otherwise or when none are stored."""
        path = self.root / FEATURES_FILE
        if not path.is_file():
            return {}
        with np.load(path) as arrays:
            meta = json.loads(str(arrays["meta"]))
            if meta.get("settings") != _feature_settings(config):
                return {}
            return {name: (arrays[f"f{k}_xy"], arrays[f"f{k}_scale"], dequantise(arrays[f"f{k}_desc"]))
                    for k, name in enumerate(meta["views"])}  # fmt: skip

    def views(self) -> list[tuple[Camera, Tensor, Tensor, Tensor]]:
        """(camera, photo [H, W, 3], addition [H, W] bool, removal [H, W] bool) per registered view."""
        out = []
        for entry in self.doc["views"]:
            files = entry.get("masks") or {}
            if entry.get("camera") is None or "photo" not in files:
                continue
            cam = Camera.from_dict(entry["camera"], name=entry["name"])
            photo = load_image(self.root / files["photo"])
            add = load_image(self.root / files["addition"])[..., 0] > 0.5
            rem = load_image(self.root / files["removal"])[..., 0] > 0.5
            out.append((cam, photo, add, rem))
        return out


def read_result(path: str | os.PathLike[str]) -> ChangeResult:
    """Read a change result folder written by `write_result`.

    Raises:
        Scar3dError: not a result folder, another format version, or written without photos.
    """
    root = Path(path)
    doc_path = root / "result.json"
    if not doc_path.is_file():
        raise Scar3dError(f"{root} is not a change result folder (no result.json); run `scar3d detect` first")
    doc = json.loads(doc_path.read_text())
    if doc.get("format") != RESULT_FORMAT or doc.get("format_version") != RESULT_FORMAT_VERSION:
        raise Scar3dError(
            f"{doc_path}: format {doc.get('format')!r} v{doc.get('format_version')}, expected "
            f"{RESULT_FORMAT!r} v{RESULT_FORMAT_VERSION}; rerun `scar3d detect` with this version"
        )
    gauss = root / GAUSSIANS_FILE
    if not gauss.is_file():
        raise Scar3dError(f"{root} has no {GAUSSIANS_FILE}; rerun `scar3d detect` with this version")
    with np.load(gauss) as arrays:
        parts = [torch.from_numpy(arrays[k].astype(np.int64)) for k in arrays.files]
    removed = torch.unique(torch.cat(parts)) if parts else torch.zeros(0, dtype=torch.int64)
    return ChangeResult(root, doc, removed)
