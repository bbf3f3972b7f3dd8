"""Scenes for the synthetic generator: objects made of analytic parts, lights, and rendering."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from scar3d_core.scene.camera import Camera
from scar3d_core.synthetic import raycast


@dataclass(frozen=True)
class Material:
    """A procedural solid texture mixing two linear RGB colours."""

    texture: int  # raycast.NOISE, TILES, WOOD, CHECKER or MARBLE
    scale: float  # metres per texture cell
    seed: int
    color0: tuple[float, float, float]
    color1: tuple[float, float, float]


@dataclass(frozen=True)
class Part:
    """One analytic primitive in its object's frame."""

    kind: int  # raycast.BOX, ELLIPSOID, CYLINDER, CONE, TORUS or BLOB
    size: tuple[
        float, float, float, float
    ]  # box/ellipsoid/blob: half sizes (+ blob bump); cylinder/cone: r, half height; torus: R, r
    offset: tuple[float, float, float]  # centre in the object frame
    material: Material
    seed: int = 0
    yaw: float = 0.0  # rotation about the object's z axis

    def local_half_extents(self) -> np.ndarray:  # [3] half sizes of the part's own bounding box
        s = self.size
        if self.kind in (raycast.BOX, raycast.ROOM, raycast.ELLIPSOID):
            return np.array(s[:3])
        if self.kind == raycast.BLOB:
            return np.array(s[:3]) + abs(s[3])
        if self.kind in (raycast.CYLINDER, raycast.CONE):
            return np.array([s[0], s[0], s[1]])
        return np.array([s[0] + s[1], s[0] + s[1], s[1]])  # torus in the xy plane


def yaw_matrix(yaw: float) -> np.ndarray:  # [3, 3] rotation about +z
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class SceneObject:
    """A rigid object: parts in its frame, placed by a position and a yaw about the world z axis."""

    id: int
    name: str
    category: str
    parts: list[Part]
    position: (
        np.ndarray
    )  # [3] world position of the object origin (centre of its footprint, on the floor/support)
    yaw: float = 0.0
    movable: bool = False
    symmetric: bool = False  # a rotation about z leaves its shape unchanged
    support: str | None = None  # name of the surface it rests on
    footprint: float = 0.0  # radius of its bounding circle in the xy plane
    height: float = 0.0

    def placed(self, position: np.ndarray, yaw: float) -> SceneObject:
        return replace(self, position=np.asarray(position, dtype=np.float64), yaw=float(yaw))

    def world_parts(self) -> list[tuple[Part, np.ndarray, np.ndarray]]:
        """(part, world rotation [3, 3], world centre [3]) for every part."""
        rot = yaw_matrix(self.yaw)
        return [(p, rot @ yaw_matrix(p.yaw), self.position + rot @ np.array(p.offset)) for p in self.parts]

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned world bounding box (min [3], max [3])."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for part, rot, centre in self.world_parts():
            half = np.abs(rot) @ part.local_half_extents()
            lo, hi = np.minimum(lo, centre - half), np.maximum(hi, centre + half)
        return lo, hi

    def describe(self) -> dict[str, object]:
        lo, hi = self.box()
        return {
            "id": self.id,
            "name": self.name,
            "category": self.category,
            "position": [round(float(v), 6) for v in self.position],
            "yaw_deg": round(math.degrees(self.yaw), 4),
            "support": self.support,
            "box_min": [round(float(v), 6) for v in lo],
            "box_max": [round(float(v), 6) for v in hi],
        }


@dataclass(frozen=True)
class LightingConfig:
    """Lambertian lighting of the synthetic rooms."""

    ambient: float = 0.25
    """Light reaching every surface regardless of lights."""
    falloff: float = 0.08
    """Point lights fall off as 1 / (1 + falloff * distance^2)."""
    gamma: float = 2.2
    """Images are stored as linear ** (1 / gamma)."""
    exposure: float = 1.0
    """Linear radiance is multiplied by this before gamma."""


@dataclass
class SceneState:
    """Everything visible in one state (pre- or post-change) of a room."""

    objects: list[SceneObject]
    lights: np.ndarray  # [L, 4] x, y, z, intensity
    lighting: LightingConfig = field(default_factory=LightingConfig)

    def by_id(self) -> dict[int, SceneObject]:
        return {o.id: o for o in self.objects}

    def arrays(self) -> dict[str, np.ndarray]:
        """Flat part arrays for `raycast.render`."""
        rows = [(o, part, rot, centre) for o in self.objects for part, rot, centre in o.world_parts()]
        n_obj = max(o.id for o in self.objects) + 1
        obj_rot = np.tile(np.eye(3), (n_obj, 1, 1))
        obj_pos = np.zeros((n_obj, 3))
        for o in self.objects:
            obj_rot[o.id] = yaw_matrix(o.yaw)
            obj_pos[o.id] = o.position
        return {
            "kinds": np.array([p.kind for _, p, _, _ in rows], np.int64),
            "rots": np.array([r for _, _, r, _ in rows], np.float64).reshape(-1, 3, 3),
            "poss": np.array([c for _, _, _, c in rows], np.float64).reshape(-1, 3),
            "sizes": np.array([p.size for _, p, _, _ in rows], np.float64).reshape(-1, 4),
            "seeds": np.array([p.seed for _, p, _, _ in rows], np.int64),
            "bounds": np.array([float(np.linalg.norm(p.local_half_extents())) for _, p, _, _ in rows]),
            "part_obj": np.array([o.id for o, _, _, _ in rows], np.int64),
            "obj_rot": obj_rot,
            "obj_pos": obj_pos,
            "tex_kind": np.array([p.material.texture for _, p, _, _ in rows], np.int64),
            "tex_scale": np.array([p.material.scale for _, p, _, _ in rows], np.float64),
            "tex_seed": np.array([p.material.seed for _, p, _, _ in rows], np.int64),
            "colors": np.array([[p.material.color0, p.material.color1] for _, p, _, _ in rows]).reshape(
                -1, 2, 3
            ),
        }


@dataclass
class ViewRender:
    """One ray-cast view."""

    image: np.ndarray | None  # [H, W, 3] float32 in [0, 1] (gamma-encoded), None if not shaded
    ids: np.ndarray  # [H, W] int32 object id at each pixel centre (-1: nothing)
    depth: np.ndarray  # [H, W] float32 camera-space z at each pixel centre


def render_view(
    state: SceneState, camera: Camera, supersample: int = 2, shade: bool = True, shadows: bool = True
) -> ViewRender:
    """Ray-cast `state` from `camera`: colour from supersample^2 rays per pixel, ids and depth at centres."""
    a = state.arrays()
    world_from_cam = camera.world_from_cam.detach().cpu().double().numpy()
    cfg = state.lighting
    rgb, ids, depth = raycast.render(
        world_from_cam, camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height,
        supersample, shade, a["kinds"], a["rots"], a["poss"], a["sizes"], a["seeds"], a["bounds"],
        a["part_obj"], a["obj_rot"], a["obj_pos"], a["tex_kind"], a["tex_scale"], a["tex_seed"],
        a["colors"], state.lights.astype(np.float64), cfg.ambient, cfg.falloff, shadows,
    )  # fmt: skip
    image = None
    if shade:
        image = (np.clip(rgb * cfg.exposure, 0.0, 1.0) ** (1.0 / cfg.gamma)).astype(np.float32)
    return ViewRender(image, ids.astype(np.int32), depth.astype(np.float32))
