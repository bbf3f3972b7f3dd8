"""Read a pycolmap reconstruction into our types: cameras (OpenCV axes, cam_from_world) and points."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from scar3d_core.colmap_import import pycolmap
from scar3d_core.errors import Scar3dError
from scar3d_core.scene.camera import Camera


@dataclass
class SfmModel:
    cameras: list[Camera]  # registered images, named by image file name, sorted by name
    points: Tensor  # [P, 3] float64 world points
    colors: Tensor  # [P, 3] float32 in [0, 1]
    reconstruction: object  # the pycolmap.Reconstruction


def _pinhole(cam: object) -> tuple[float, float, float, float]:
    model = cam.model.name  # type: ignore[attr-defined]
    p = list(cam.params)  # type: ignore[attr-defined]
    if model == "PINHOLE":
        return p[0], p[1], p[2], p[3]
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        return p[0], p[0], p[1], p[2]  # distortion ignored: the rasterizer is pinhole
    if model == "OPENCV":
        return p[0], p[1], p[2], p[3]
    raise Scar3dError(f"COLMAP camera model {model} is not supported; undistort the images to PINHOLE first")


def camera_of(rec: object, image: object) -> Camera:
    """Our `Camera` of a registered pycolmap image (named by its file name)."""
    c = rec.cameras[image.camera_id]  # type: ignore[attr-defined]
    fx, fy, cx, cy = _pinhole(c)
    pose = np.eye(4)
    pose[:3] = image.cam_from_world().matrix()  # type: ignore[attr-defined]
    return Camera(c.width, c.height, fx, fy, cx, cy, torch.from_numpy(pose), image.name)  # type: ignore[attr-defined]


def read_sfm_model(path: str | os.PathLike[str]) -> SfmModel:
    """Cameras and points of a COLMAP model folder (binary or text)."""
    try:
        rec = pycolmap.Reconstruction(str(path))
    except (ValueError, RuntimeError) as exc:
        raise Scar3dError(f"{path}: not a readable COLMAP model ({exc})") from exc
    images = sorted(rec.images.values(), key=lambda im: im.name)
    cams = [camera_of(rec, image) for image in images if image.has_pose]
    xyz = np.array([p.xyz for p in rec.points3D.values()]).reshape(-1, 3)
    rgb = np.array([p.color for p in rec.points3D.values()]).reshape(-1, 3) / 255.0
    return SfmModel(cams, torch.from_numpy(xyz), torch.from_numpy(rgb).float(), rec)
