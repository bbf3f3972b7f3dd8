"""COLMAP text models (cameras.txt, images.txt, points3D.txt) of pinhole cameras."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import torch

from scar3d_core.errors import Scar3dError
from scar3d_core.scene.camera import Camera


class ColmapFormatError(Scar3dError):
    """A COLMAP model folder is missing files or holds lines we cannot parse."""


def rotmat_to_quat(rot: np.ndarray) -> np.ndarray:
    """wxyz unit quaternion [4] (w >= 0) of a rotation matrix [3, 3]."""
    m = rot
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0 else out


def quat_to_rotmat_np(q: np.ndarray) -> np.ndarray:
    """Rotation matrix [3, 3] of a wxyz quaternion [4]."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def write_colmap_text(
    folder: str | os.PathLike[str], cameras: list[Camera], names: list[str] | None = None
) -> None:
    """Write a COLMAP text model: a PINHOLE camera per distinct intrinsics, an image per camera, no points."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    names = names or [c.name for c in cameras]
    intrinsics: dict[tuple[int, int, float, float, float, float], int] = {}
    cam_lines, img_lines = [], []
    for image_id, (cam, name) in enumerate(zip(cameras, names, strict=True), start=1):
        key = (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
        if key not in intrinsics:
            intrinsics[key] = len(intrinsics) + 1
            cam_lines.append(
                f"{intrinsics[key]} PINHOLE {cam.width} {cam.height} "
                f"{cam.fx!r} {cam.fy!r} {cam.cx!r} {cam.cy!r}"
            )
        pose = cam.cam_from_world.detach().cpu().double().numpy()
        q = rotmat_to_quat(pose[:3, :3])
        t = pose[:3, 3]
        img_lines.append(
            f"{image_id} {' '.join(repr(float(v)) for v in q)} {' '.join(repr(float(v)) for v in t)} "
            f"{intrinsics[key]} {name}"
        )
        img_lines.append("")  # no 2D points
    (out / "cameras.txt").write_text(
        "# Camera list: CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n" + "\n".join(cam_lines) + "\n"
    )
    (out / "images.txt").write_text(
        "# Image list: IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
        "# POINTS2D[] as (X, Y, POINT3D_ID)\n" + "\n".join(img_lines) + "\n"
    )
    (out / "points3D.txt").write_text("# 3D point list: POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[]\n")


def read_colmap_cameras_text(folder: str | os.PathLike[str]) -> list[Camera]:
    """Cameras (named by image name) of a COLMAP text model with PINHOLE or SIMPLE_PINHOLE cameras."""
    root = Path(folder)
    for name in ("cameras.txt", "images.txt"):
        if not (root / name).exists():
            raise ColmapFormatError(f"{root}: missing {name}; expected a COLMAP text model")
    intrinsics: dict[int, tuple[int, int, float, float, float, float]] = {}
    for line in (root / "cameras.txt").read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        f = line.split()
        model, w, h, params = f[1], int(f[2]), int(f[3]), [float(v) for v in f[4:]]
        if model == "PINHOLE":
            intrinsics[int(f[0])] = (w, h, params[0], params[1], params[2], params[3])
        elif model == "SIMPLE_PINHOLE":
            intrinsics[int(f[0])] = (w, h, params[0], params[0], params[1], params[2])
        else:
            raise ColmapFormatError(
                f"{root}/cameras.txt: camera model {model} is not supported (undistort first)"
            )
    cams = []
    lines = [ln for ln in (root / "images.txt").read_text().splitlines() if not ln.startswith("#")]
    for header in lines[0::2]:
        if not header.strip():
            continue
        f = header.split()
        q, t, cam_id, name = (
            np.array([float(v) for v in f[1:5]]),
            np.array([float(v) for v in f[5:8]]),
            int(f[8]),
            f[9],
        )
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = quat_to_rotmat_np(q), t
        w, h, fx, fy, cx, cy = intrinsics[cam_id]
        cams.append(Camera(w, h, fx, fy, cx, cy, torch.from_numpy(pose), name))
    return cams
