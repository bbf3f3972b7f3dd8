"""Camera paths through a synthetic room: a dense human-like walk, sparse post-change and test views."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from scar3d_core.scene.camera import Camera, look_at
from scar3d_core.synthetic.layout import Layout


@dataclass(frozen=True)
class CameraConfig:
    """Where the synthetic cameras go."""

    width: int = 320
    """Image width in pixels."""
    height: int = 240
    """Image height in pixels."""
    fov_x_deg: float = 70.0
    """Horizontal field of view."""
    pre_views: int = 60
    """Views of the dense pre-change walk."""
    post_views: int = 8
    """Sparse post-change views."""
    test_views: int = 4
    """Held-out post-change views for novel-view evaluation."""
    walk_views: int = 4
    """Held-out views along the pre-change walk, each halfway between two of its cameras and shown in
    the post-change state: full-scene novel views (the paper's "full scenes") for scoring the scene
    update, where the test views aim at the changes from the post views' range."""
    eye_height: float = 1.55
    """Mean camera height of the walk."""
    walk_radius: float = 0.6
    """The walk loops at this fraction of the room's half sizes around its centre."""
    closeups: int = 2
    """Stretches of the walk that step up to furniture and look at it closely."""
    closeup_length: int = 7
    """Views in each close-up stretch."""
    gaze_wander: float = 1.0
    """How far (metres) the gaze wanders around the point of interest it follows."""
    min_clearance: float = 0.35
    """A camera keeps at least this distance from any furniture box and from the walls."""
    target_distance: tuple[float, float] = (0.8, 2.0)
    """Post-change and test cameras stand this far (horizontally) from the object they look at."""
    target_rise: tuple[float, float] = (0.3, 0.9)
    """... and this much higher than it."""
    target_eye_height: tuple[float, float] = (0.9, 1.9)
    """... within these camera heights."""
    coverage_angle_deg: float = 30.0
    """A post-change or test camera's target must be seen by a pre-change camera from a direction
    within this angle of its own ... (the baseline must cover the view: SCaR-3D renders the
    baseline at every post view, and a view the baseline never saw cannot be rendered)."""
    coverage_scale: float = 2.0
    """... and from no more than this many times its distance."""
    target_tries: int = 60
    """Candidate cameras tried per post-change or test view before the last valid one is kept."""


def _inside_furniture(p: np.ndarray, layout: Layout, margin: float) -> bool:
    for obj in layout.state.objects[1:]:
        if obj.movable:
            continue
        lo, hi = obj.box()
        if np.all(p >= lo - margin) and np.all(p <= hi + margin):
            return True
    return False


def _camera(eye: np.ndarray, target: np.ndarray, cfg: CameraConfig, name: str) -> Camera:
    pose = look_at(torch.tensor(eye), torch.tensor(target))
    return Camera.from_fov(cfg.width, cfg.height, cfg.fov_x_deg, pose, name=name)


def pre_walk(layout: Layout, rng: np.random.Generator, cfg: CameraConfig) -> list[Camera]:
    """A closed walk around the room, gaze drifting between points of interest, with close-ups."""
    n = cfg.pre_views
    phase0 = rng.uniform(0, 2 * math.pi)
    wobble = rng.uniform(0.05, 0.12)
    lobes = int(rng.integers(2, 4))
    closeup_starts = sorted(rng.choice(np.arange(n // cfg.closeups), size=1)[0] + i * (n // cfg.closeups)
                            for i in range(cfg.closeups))  # fmt: skip
    pois = layout.points_of_interest
    cams: list[Camera] = []
    for i in range(n):
        theta = phase0 + 2 * math.pi * i / n
        radius = cfg.walk_radius * (1.0 + wobble * math.sin(lobes * theta + phase0))
        eye = np.array(
            [radius * layout.half_x * math.cos(theta), radius * layout.half_y * math.sin(theta), 0.0]
        )
        eye[2] = cfg.eye_height + 0.04 * math.sin(2.7 * theta) + rng.normal(0, 0.01)
        # Look across the room: at the point of interest most opposite to where we stand.
        ahead = -eye[:2] / max(np.linalg.norm(eye[:2]), 1e-6)
        scores = [
            float(np.dot((p[:2] - eye[:2]) / max(np.linalg.norm(p[:2] - eye[:2]), 1e-6), ahead)) for p in pois
        ]
        focus = pois[int(np.argmax(scores))]
        target = 0.5 * focus + 0.5 * np.array([0.0, 0.0, 1.0])
        drift = cfg.gaze_wander * np.array(
            [math.sin(1.3 * theta + 1.0), math.cos(0.9 * theta + 2.0), 0.3 * math.sin(2.1 * theta)]
        )
        target = target + drift
        for start in closeup_starts:
            k = i - start
            if 0 <= k < cfg.closeup_length:
                # Step towards the nearest point of interest and look down at it.
                near = min(pois, key=lambda p: float(np.linalg.norm(p[:2] - eye[:2])))
                w = math.sin(math.pi * (k + 0.5) / cfg.closeup_length)
                eye = eye + w * 0.45 * (near - eye) * np.array([1.0, 1.0, 0.0])
                eye[2] -= w * 0.25
                target = (1 - w) * target + w * near
        eye = _push_out(eye, layout, cfg)
        cams.append(_camera(eye, target, cfg, f"pre_{i:04d}"))
    return cams


def _push_out(eye: np.ndarray, layout: Layout, cfg: CameraConfig) -> np.ndarray:
    """Move a camera towards the room centre until it is clear of the furniture."""
    p = eye.copy()
    for _ in range(40):
        if not _inside_furniture(p, layout, cfg.min_clearance):
            break
        p[:2] *= 0.93
    return p


def targeted_views(
    layout: Layout,
    targets: list[np.ndarray],
    count: int,
    rng: np.random.Generator,
    cfg: CameraConfig,
    prefix: str,
    accept=None,  # type: ignore[no-untyped-def]
) -> list[Camera]:
    """Views looking at `targets` (cycled, e.g. the changed objects) from nearby places in the room.

    Each camera stands `target_distance` away from its target, higher than it, clear of the
    walls and the furniture. `accept(camera, target) -> bool` may reject a candidate (e.g. when the
    target is hidden); after `cfg.target_tries` rejections the last valid candidate is kept.
    """
    cams: list[Camera] = []
    margin = cfg.min_clearance
    for i in range(count):
        target = targets[i % len(targets)]
        name = f"{prefix}_{i:04d}"
        cam = None
        for _ in range(cfg.target_tries):
            theta = rng.uniform(0, 2 * math.pi)
            dist = rng.uniform(*cfg.target_distance)
            eye = target + np.array(
                [dist * math.cos(theta), dist * math.sin(theta), rng.uniform(*cfg.target_rise)]
            )
            eye[2] = float(np.clip(eye[2], *cfg.target_eye_height))
            if abs(eye[0]) > layout.half_x - margin or abs(eye[1]) > layout.half_y - margin:
                continue
            if _inside_furniture(eye, layout, margin):
                continue
            cam = _camera(eye, target + rng.normal(0, 0.08, size=3), cfg, name)
            if accept is None or accept(cam, target):
                break
        if cam is None:  # nowhere clear near the target: look at it from the room's centre
            cam = _camera(np.array([0.0, 0.0, cfg.eye_height]), target, cfg, name)
        cams.append(cam)
    return cams


def walk_views(pre: list[Camera], count: int, cfg: CameraConfig) -> list[Camera]:
    """`count` cameras spread evenly along the walk `pre`, each halfway between two neighbours.

    The eye is the midpoint of the two centres and the gaze the mean of their viewing directions,
    so each view lies inside the walk's coverage but is none of its cameras.
    """
    cams: list[Camera] = []
    n = len(pre)
    for k in range(count if n >= 2 else 0):
        i = int((k + 0.5) * n / count) % n
        a, b = pre[i], pre[(i + 1) % n]
        eye = 0.5 * (a.center.double() + b.center.double())
        gaze = a.rotation.double()[2] + b.rotation.double()[2]  # rows of R: the camera's axes in the world
        pose = look_at(eye, eye + gaze / gaze.norm())
        cams.append(Camera.from_fov(cfg.width, cfg.height, cfg.fov_x_deg, pose, name=f"walk_{k:04d}"))
    return cams


def covered_by(cam: Camera, target: np.ndarray, others: list[Camera], cfg: CameraConfig) -> bool:
    """Whether one of `others` sees `target` [3] (inside its image) from a direction within
    `coverage_angle_deg` of `cam`'s and from no more than `coverage_scale` times `cam`'s distance."""
    point = torch.from_numpy(np.asarray(target, dtype=np.float64))[None]
    ray = target - cam.center.double().numpy()
    dist = float(np.linalg.norm(ray))
    cos_min = math.cos(math.radians(cfg.coverage_angle_deg))
    for other in others:
        uv, z = other.project(point)
        u, v = float(uv[0, 0]), float(uv[0, 1])
        if not (float(z[0]) > 0 and 0 <= u < other.width and 0 <= v < other.height):
            continue
        theirs = target - other.center.double().numpy()
        their_dist = float(np.linalg.norm(theirs))
        if their_dist <= cfg.coverage_scale * dist and float(theirs @ ray) / (their_dist * dist) >= cos_min:
            return True
    return False
