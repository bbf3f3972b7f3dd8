"""Compare camera poses up to a similarity transform (SfM frames are arbitrary)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from scar3d_core.scene.camera import Camera


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (scale s, rotation R [3, 3], translation t [3]) minimising |s R src + t - dst|^2.

    src, dst: [N, 3] corresponding points, N >= 3 and not collinear.
    """
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rot = u @ sign @ vt
    scale = float(np.trace(np.diag(d) @ sign) / (xs**2).sum(1).mean())
    return scale, rot, mu_d - scale * rot @ mu_s


@dataclass
class PoseErrors:
    """Errors of estimated poses after the best similarity alignment to ground truth."""

    rotation_deg: np.ndarray  # [N]
    center_error: np.ndarray  # [N] in ground-truth units
    extent: float  # largest distance between two ground-truth camera centres (approx.: bounding-box diagonal)

    @property
    def median_rotation_deg(self) -> float:
        return float(np.median(self.rotation_deg))

    @property
    def median_center_error_fraction(self) -> float:
        return float(np.median(self.center_error) / self.extent)


def pose_errors(est_cam_from_world: np.ndarray, gt_cam_from_world: np.ndarray) -> PoseErrors:
    """Align estimated camera centres to ground truth (Umeyama) and measure rotation and centre errors.

    Both arguments: [N, 4, 4] (or [N, 3, 4]) cam_from_world of the same N images.
    """

    def centers(p: np.ndarray) -> np.ndarray:
        return -np.einsum("nji,nj->ni", p[:, :3, :3], p[:, :3, 3])

    c_est, c_gt = centers(est_cam_from_world), centers(gt_cam_from_world)
    scale, rot, trans = umeyama(c_est, c_gt)
    aligned = scale * c_est @ rot.T + trans
    # world_gt = s R world_est + t, so R_gt ~ R_est R^T.
    r_est = est_cam_from_world[:, :3, :3] @ rot.T
    rel = np.einsum("nij,nkj->nik", r_est, gt_cam_from_world[:, :3, :3])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    extent = float(np.linalg.norm(c_gt.max(0) - c_gt.min(0)))
    return PoseErrors(np.degrees(np.arccos(cos)), np.linalg.norm(aligned - c_gt, axis=1), extent)


def rotation_angle_deg(rot: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(rot) - 1) / 2, -1.0, 1.0))))


def centre_displacement_px(est: Camera, gt: Camera, points: np.ndarray, reference_width: int = 320) -> float:
    """How far (pixels at `reference_width`) the scene point seen at the centre of `gt` lands in `est`.

    The point lies on `gt`'s optical axis at the median depth of `points` [P, 3] in front of it
    (the scene depth there); both cameras share intrinsics and frame.
    """
    uv, z = gt.project(torch.from_numpy(points))
    seen = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < gt.width) & (uv[:, 1] >= 0) & (uv[:, 1] < gt.height)
    depth = float(z[seen].median()) if bool(seen.any()) else 1.0
    ray = torch.tensor(
        [(gt.width / 2 - gt.cx) / gt.fx, (gt.height / 2 - gt.cy) / gt.fy, 1.0], dtype=torch.float64
    )
    world = gt.world_from_cam.double() @ torch.cat([ray * depth, torch.ones(1, dtype=torch.float64)])
    uv_est, _ = est.project(world[None, :3])
    shift = uv_est[0] - torch.tensor([gt.width / 2, gt.height / 2], dtype=torch.float64)
    return float(shift.norm()) * reference_width / gt.width


def relative_rotation_deg(est: Camera, gt: Camera) -> float:
    """Angle of the rotation between two cameras' orientations (same frame)."""
    return rotation_angle_deg(
        est.cam_from_world.double().numpy()[:3, :3] @ gt.cam_from_world.double().numpy()[:3, :3].T
    )


def camera_extent(cameras: Sequence[Camera]) -> float:
    """Diagonal of the box around the cameras' centres (1.0 when they coincide)."""
    centers = np.array([c.center.double().numpy() for c in cameras]).reshape(-1, 3)
    if not len(centers):
        return 1.0
    return float(np.linalg.norm(centers.max(0) - centers.min(0))) or 1.0


def nearest_views(cam_from_world: Tensor, cameras: Sequence[Camera], extent: float) -> list[int]:
    """Indices of `cameras` ordered by closeness to a pose [4, 4]: centre distance over `extent`
    plus (1 - cosine) of the viewing directions."""
    p = cam_from_world.double()
    center = -p[:3, :3].T @ p[:3, 3]
    axis = p[2, :3]
    scores = []
    for cam in cameras:
        dist = float((cam.center.double() - center).norm()) / extent
        cos = float(cam.cam_from_world.double()[2, :3] @ axis)
        scores.append(dist + (1.0 - cos))
    return [int(i) for i in np.argsort(scores)]


def reprojection(camera: Camera, points: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel errors [N] of points [N, 3] against keypoints [N, 2], and their depths [N]."""
    uv, z = camera.project(torch.from_numpy(points).double())
    err = (uv - torch.from_numpy(xy).double()).norm(dim=1)
    return err.numpy(), z.numpy()
