"""Pinhole cameras in OpenCV axes with COLMAP's pixel convention."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import torch
from torch import Tensor

from scar3d_core.errors import CameraError


@dataclass(frozen=True, eq=False)  # compared by identity: poses are tensors
class Camera:
    """A pinhole camera.

    Axes are OpenCV's (x right, y down, z forward). The centre of pixel (u, v) lies at
    (u + 0.5, v + 0.5), as in COLMAP, so a point on the optical axis projects to (cx, cy).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    cam_from_world: Tensor  # [4, 4] rigid transform, world points -> camera points
    name: str = ""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise CameraError(f"camera {self.name!r}: size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise CameraError(
                f"camera {self.name!r}: focal lengths must be positive, got {self.fx}, {self.fy}"
            )
        if tuple(self.cam_from_world.shape) != (4, 4):
            raise CameraError(
                f"camera {self.name!r}: cam_from_world must be 4x4, got {tuple(self.cam_from_world.shape)}"
            )

    @property
    def rotation(self) -> Tensor:  # [3, 3]
        return self.cam_from_world[:3, :3]

    @property
    def translation(self) -> Tensor:  # [3]
        return self.cam_from_world[:3, 3]

    @property
    def world_from_cam(self) -> Tensor:  # [4, 4]
        rot_t = self.rotation.transpose(0, 1)
        out = torch.eye(4, dtype=self.cam_from_world.dtype, device=self.cam_from_world.device)
        out[:3, :3] = rot_t
        out[:3, 3] = -rot_t @ self.translation
        return out

    @property
    def center(self) -> Tensor:  # [3] camera centre in world coordinates
        return -self.rotation.transpose(0, 1) @ self.translation

    def intrinsics(self) -> Tensor:  # [3, 3]
        """The calibration matrix K in the dtype and device of the pose."""
        k = torch.zeros(3, 3, dtype=self.cam_from_world.dtype, device=self.cam_from_world.device)
        k[0, 0], k[1, 1], k[0, 2], k[1, 2], k[2, 2] = self.fx, self.fy, self.cx, self.cy, 1.0
        return k

    def project(self, points_world: Tensor) -> tuple[Tensor, Tensor]:
        """Project world points to pixel coordinates.

        Args:
            points_world: [N, 3]
        Returns:
            uv: [N, 2] pixel coordinates (COLMAP convention), depth: [N] camera-space z.
        """
        pose = self.cam_from_world.to(points_world.dtype)
        p_cam = points_world @ pose[:3, :3].T + pose[:3, 3]
        z = p_cam[:, 2]
        uv = torch.stack([self.fx * p_cam[:, 0] / z + self.cx, self.fy * p_cam[:, 1] / z + self.cy], dim=-1)
        return uv, z

    def scaled(self, width: int, height: int) -> Camera:
        """The same camera resampled to another image size (intrinsics scaled per axis)."""
        sx, sy = width / self.width, height / self.height
        return replace(
            self,
            width=width,
            height=height,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=self.cx * sx,
            cy=self.cy * sy,
        )

    def with_pose(self, cam_from_world: Tensor) -> Camera:
        return replace(self, cam_from_world=cam_from_world)

    @property
    def fov_x(self) -> float:
        """Horizontal field of view in radians."""
        return 2.0 * math.atan(self.width / (2.0 * self.fx))

    @classmethod
    def from_fov(
        cls, width: int, height: int, fov_x_deg: float, cam_from_world: Tensor, name: str = ""
    ) -> Camera:
        """A camera with square pixels, the principal point at the image centre."""
        f = width / (2.0 * math.tan(math.radians(fov_x_deg) / 2.0))
        return cls(width, height, f, f, width / 2.0, height / 2.0, cam_from_world, name)

    def to_dict(self) -> dict[str, Any]:
        """The `cameras.json` entry: intrinsics and the 4x4 row-major `cam_from_world`."""
        return {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "cam_from_world": self.cam_from_world.detach().cpu().double().tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], name: str | None = None) -> Camera:
        """Read a `cameras.json` entry; also accepts a 3x4 `c2w_opencv` (camera-to-world) matrix."""
        label = name if name is not None else str(data.get("name", ""))
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in data]
        if missing:
            raise CameraError(f"camera {label!r}: missing fields {missing}")
        if "cam_from_world" in data:
            pose = _as_4x4(torch.tensor(data["cam_from_world"], dtype=torch.float64), label)
        elif "c2w_opencv" in data:
            pose = rigid_inverse(_as_4x4(torch.tensor(data["c2w_opencv"], dtype=torch.float64), label))
        else:
            raise CameraError(f"camera {label!r}: needs 'cam_from_world' (or 'c2w_opencv')")
        return cls(
            int(data["width"]),
            int(data["height"]),
            float(data["fx"]),
            float(data["fy"]),
            float(data["cx"]),
            float(data["cy"]),
            pose,
            label,
        )


def camera_entries(raw: dict[str, Any] | list[dict[str, Any]]) -> list[tuple[str, dict[str, Any]]]:
    """(name, entry) pairs of a parsed `cameras.json`: {name: entry}, or a list of entries named by
    their "name" field (else by their position)."""
    if isinstance(raw, dict):
        return list(raw.items())
    return [(str(e.get("name", str(i))), e) for i, e in enumerate(raw)]


def _as_4x4(m: Tensor, label: str) -> Tensor:
    if tuple(m.shape) == (4, 4):
        return m
    if tuple(m.shape) == (3, 4):
        out = torch.eye(4, dtype=m.dtype)
        out[:3] = m
        return out
    raise CameraError(f"camera {label!r}: pose must be 3x4 or 4x4, got {tuple(m.shape)}")


def rigid_inverse(a_from_b: Tensor) -> Tensor:
    """Invert a rigid 4x4 transform: returns b_from_a.  a_from_b: [4, 4]."""
    rot_t = a_from_b[:3, :3].transpose(0, 1)
    out = torch.eye(4, dtype=a_from_b.dtype, device=a_from_b.device)
    out[:3, :3] = rot_t
    out[:3, 3] = -rot_t @ a_from_b[:3, 3]
    return out


def look_at(eye: Tensor, target: Tensor, up: Tensor | None = None) -> Tensor:
    """cam_from_world [4, 4] of a camera at `eye` [3] looking at `target` [3] (OpenCV axes).

    `up` [3] is the world's up direction (default +z); the image's y axis points away from it.
    """
    eye, target = eye.double(), target.double()
    up_vec = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64) if up is None else up.double()
    z = target - eye
    z = z / z.norm()
    x = torch.linalg.cross(-up_vec, z)
    if x.norm() < 1e-9:  # looking straight along `up`: pick any perpendicular
        x = torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), z)
    x = x / x.norm()
    y = torch.linalg.cross(z, x)
    world_from_cam = torch.eye(4, dtype=torch.float64)
    world_from_cam[:3, 0], world_from_cam[:3, 1], world_from_cam[:3, 2], world_from_cam[:3, 3] = (
        x,
        y,
        z,
        eye,
    )
    return rigid_inverse(world_from_cam)
