"""Scene version bundles on disk: the contract between the core and the service (DESIGN.md).

```
manifest.json     format, format_version, site, version, parent, created_at, counts, files {path: sha256}
scene.ply         the 3DGS (reference PLY layout)
cameras.json      every baseline image: name, width, height, fx, fy, cx, cy, cam_from_world
sfm/              COLMAP model used to localize new images (cameras, images, points3D; .bin or .txt)
                  and, optionally, features.npz: SIFT descriptors tied to its 3D points
images/           the baseline images at working resolution
```
Bundles are written into a temporary sibling folder and renamed into place, so a reader never
sees a half-written bundle.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scar3d_core.errors import Scar3dError
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.scene.ply import read_ply, write_ply

BUNDLE_FORMAT = "scar3d-scene-bundle"
BUNDLE_FORMAT_VERSION = 1
SFM_FILES = ("cameras", "images", "points3D")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
FEATURE_INDEX = "features.npz"  # optional: descriptors of the model's 3D-point keypoints (sfm/index.py)
FOLDS_DIR = "folds"  # optional sfm/folds/<version>.npz: views updates folded in (sfm/fold.py)


class BundleError(Scar3dError):
    """A bundle folder is missing files or is inconsistent."""


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            digest.update(block)
    return digest.hexdigest()


@dataclass
class Bundle:
    """A validated bundle folder; the model is read on first use."""

    root: Path
    manifest: dict[str, Any]
    cameras: list[Camera]
    _model: GaussianModel | None = field(default=None, repr=False)

    @property
    def version(self) -> int:
        return int(self.manifest["version"])

    @property
    def model(self) -> GaussianModel:
        if self._model is None:
            self._model = read_ply(self.root / "scene.ply")
        return self._model

    @property
    def sfm_dir(self) -> Path:
        return self.root / "sfm"

    def image_path(self, name: str) -> Path:
        return self.root / "images" / name

    def camera(self, name: str) -> Camera:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise BundleError(f"{self.root}: no camera named {name!r} in cameras.json")


@contextmanager
def atomic_folder(out: Path) -> Iterator[Path]:
    """Write a folder atomically: yields a temporary sibling, renamed to `out` when the block ends
    without error and removed otherwise, so readers never see a half-written folder.

    Raises BundleError if `out` already exists.
    """
    if out.exists():
        raise BundleError(f"{out} already exists; choose a new folder or remove it first")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_bundle(
    out: str | os.PathLike[str],
    model: GaussianModel,
    cameras: list[Camera],
    sfm_dir: str | os.PathLike[str],
    images_dir: str | os.PathLike[str],
    site: str = "site",
    version: int = 1,
    parent: int | None = None,
    extra: dict[str, Any] | None = None,
    added_files: dict[str, Path] | None = None,
) -> Bundle:
    """Write a complete bundle atomically and return it loaded.

    `cameras` are named by image file names inside `images_dir`; only those images are copied,
    except those `added_files` gives ({path inside the bundle: source file}, e.g. a new view's
    photo as `images/<name>` or a fold as `sfm/folds/<file>`).
    Raises BundleError if an image or the SfM model is missing, or `out` already exists.
    """
    out = Path(out)
    if out.exists():
        raise BundleError(f"{out} already exists; choose a new folder or remove it first")
    images_dir, sfm_dir = Path(images_dir), Path(sfm_dir)
    added = dict(added_files or {})
    missing = [
        c.name for c in cameras if f"images/{c.name}" not in added and not (images_dir / c.name).is_file()
    ]
    if missing:
        raise BundleError(
            f"{len(missing)} images named in the cameras are not in {images_dir}, e.g. {missing[:3]}"
        )
    sfm_files = _sfm_files(sfm_dir)
    with atomic_folder(out) as tmp:
        write_ply(model, tmp / "scene.ply")
        (tmp / "cameras.json").write_text(json.dumps([c.to_dict() for c in cameras], indent=1))
        (tmp / "sfm").mkdir()
        for f in sfm_files:
            (tmp / "sfm" / f.relative_to(sfm_dir)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, tmp / "sfm" / f.relative_to(sfm_dir))
        (tmp / "images").mkdir()
        for cam in cameras:
            if f"images/{cam.name}" not in added:
                shutil.copy2(images_dir / cam.name, tmp / "images" / cam.name)
        for rel, source in added.items():
            if Path(rel).is_absolute() or ".." in Path(rel).parts:
                raise BundleError(f"{rel}: not a path inside the bundle")
            target = tmp / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
        files = {str(p.relative_to(tmp)): sha256_file(p) for p in sorted(tmp.rglob("*")) if p.is_file()}
        manifest = {
            "format": BUNDLE_FORMAT,
            "format_version": BUNDLE_FORMAT_VERSION,
            "site": site,
            "version": version,
            "parent": parent,
            "created_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "counts": {"gaussians": len(model), "images": len(cameras), "sh_degree": model.sh_degree},
            "files": files,
            **(extra or {}),
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return load_bundle(out)


def _sfm_files(sfm_dir: Path) -> list[Path]:
    """The model's files: cameras, images, points3D (and COLMAP 3.12+'s rigs, frames) of one format,
    the feature index when there is one and the folds of earlier updates (`folds/*.npz`)."""
    for suffix in (".bin", ".txt"):
        files = [sfm_dir / f"{name}{suffix}" for name in SFM_FILES]
        if all(f.is_file() for f in files):
            extra = [sfm_dir / f"{name}{suffix}" for name in ("rigs", "frames")] + [sfm_dir / FEATURE_INDEX]
            folds = sorted((sfm_dir / FOLDS_DIR).glob("*.npz"))
            return files + [f for f in extra if f.is_file()] + folds
    raise BundleError(
        f"{sfm_dir} is not a COLMAP model: expected cameras, images and points3D as .bin or .txt files"
    )


def load_bundle(path: str | os.PathLike[str], verify_hashes: bool = False) -> Bundle:
    """Open and validate a bundle; the error says what is missing or inconsistent."""
    root = Path(path)
    if not root.is_dir():
        raise BundleError(f"{root}: no such bundle folder")
    manifest_path = root / "manifest.json"
    if not manifest_path.is_file():
        raise BundleError(f"{root}: missing manifest.json; this is not a scene bundle")
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as exc:
        raise BundleError(f"{manifest_path}: not valid JSON ({exc})") from exc
    if manifest.get("format") != BUNDLE_FORMAT:
        raise BundleError(
            f"{manifest_path}: format is {manifest.get('format')!r}, expected {BUNDLE_FORMAT!r}"
        )
    if int(manifest.get("format_version", 0)) > BUNDLE_FORMAT_VERSION:
        raise BundleError(
            f"{root}: bundle format version {manifest['format_version']} is newer than this scar3d "
            f"understands ({BUNDLE_FORMAT_VERSION}); upgrade scar3d"
        )
    problems = [f"missing {name}" for name in ("scene.ply", "cameras.json") if not (root / name).is_file()]
    try:
        _sfm_files(root / "sfm")
    except BundleError:
        problems.append("sfm/ is not a complete COLMAP model (cameras, images, points3D)")
    files = manifest.get("files", {})
    problems += [f"missing {rel} (listed in the manifest)" for rel in files if not (root / rel).is_file()]
    if problems:
        raise BundleError(f"{root}: " + "; ".join(problems[:5]) + (" ..." if len(problems) > 5 else ""))
    cameras = [Camera.from_dict(entry) for entry in json.loads((root / "cameras.json").read_text())]
    absent = [c.name for c in cameras if not (root / "images" / c.name).is_file()]
    if absent:
        raise BundleError(
            f"{root}: {len(absent)} images in cameras.json are not in images/, e.g. {absent[:3]}"
        )
    if verify_hashes:
        bad = [rel for rel, digest in files.items() if sha256_file(root / rel) != digest]
        if bad:
            raise BundleError(f"{root}: {len(bad)} files do not match their manifest hashes, e.g. {bad[:3]}")
    return Bundle(root, manifest, cameras)
