"""Procedural indoor rooms: walls, floor and ceiling, furniture, and small objects resting on surfaces."""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import numpy as np

from scar3d_core.synthetic import raycast
from scar3d_core.synthetic.scene import LightingConfig, Material, Part, SceneObject, SceneState, yaw_matrix

PROP_CATEGORIES = ("box", "cylinder", "sphere", "cone", "torus", "blob", "lblock")
SYMMETRIC = {"cylinder", "sphere", "cone", "torus"}  # about the vertical axis
MIN_ASPECT = 1.3
"""A box or blob counts as asymmetric (worth rotating) when its footprint's sides differ by this ratio."""


@dataclass(frozen=True)
class LayoutConfig:
    """Ranges the room generator samples from (metres)."""

    room_half_x: tuple[float, float] = (2.2, 3.0)
    """Half the room's width."""
    room_half_y: tuple[float, float] = (2.0, 2.8)
    """Half the room's depth."""
    room_height: tuple[float, float] = (2.6, 3.0)
    """Floor to ceiling."""
    props: tuple[int, int] = (12, 18)
    """Number of small objects (inclusive range)."""
    min_asymmetric_props: int = 5
    """At least this many small objects change their silhouette when turned (so rotations show)."""
    floor_prop_share: float = 0.2
    """Fraction of small objects placed on the floor (they are drawn larger)."""
    prop_gap: float = 0.03
    """Minimum free space between the footprints of two objects."""
    wall_clearance: float = 0.05
    """Furniture stands this far from the walls."""
    lights: int = 3
    """Point lights under the ceiling."""
    light_intensity: tuple[float, float] = (0.5, 0.8)
    """Intensity range of each light."""
    lighting: LightingConfig = field(default_factory=LightingConfig)
    """Shading constants."""


@dataclass
class Surface:
    """A horizontal rectangle objects can rest on."""

    name: str
    object_id: int  # the furniture it belongs to (0: the floor)
    center: np.ndarray  # [2] world xy
    half: np.ndarray  # [2] half sizes in its own frame
    yaw: float
    z: float  # height of the top
    clearance: float  # tallest object that fits

    def to_world(self, local_xy: np.ndarray) -> np.ndarray:  # [2] -> [2]
        return self.center + yaw_matrix(self.yaw)[:2, :2] @ local_xy


@dataclass
class Layout:
    """A furnished room in its pre-change state."""

    seed: int
    half_x: float
    half_y: float
    height: float
    state: SceneState
    surfaces: list[Surface]
    furniture_rects: list[tuple[np.ndarray, np.ndarray, float]]  # (centre [2], half [2], yaw)
    points_of_interest: list[np.ndarray]  # [3] places a person would look at
    next_id: int  # first free object id

    def surface(self, name: str) -> Surface:
        return next(s for s in self.surfaces if s.name == name)

    def add(self, obj: SceneObject) -> SceneObject:
        """Put a newly made object (id `next_id`) into the room and advance `next_id`."""
        self.state.objects.append(obj)
        self.next_id += 1
        return obj


def _choice(rng: np.random.Generator, options: tuple[int, ...]) -> int:
    return int(options[int(rng.integers(len(options)))])


def _color(rng: np.random.Generator, saturated: bool) -> tuple[float, float, float]:
    h = rng.uniform()
    s = rng.uniform(0.5, 0.9) if saturated else rng.uniform(0.05, 0.35)
    v = rng.uniform(0.55, 0.95) if saturated else rng.uniform(0.45, 0.85)
    return colorsys.hsv_to_rgb(h, s, v)


def _material(
    rng: np.random.Generator, saturated: bool, texture: int | None = None, scale: float = 0.1
) -> Material:
    c0 = _color(rng, saturated)
    c1 = tuple(float(np.clip(c * rng.uniform(0.35, 0.7), 0, 1)) for c in _color(rng, saturated))
    kind = int(rng.integers(0, 5)) if texture is None else texture
    return Material(kind, scale * rng.uniform(0.7, 1.4), int(rng.integers(0, 2**20)), c0, c1)  # type: ignore[arg-type]


def _box(half: tuple[float, float, float], offset: tuple[float, float, float], mat: Material) -> Part:
    return Part(raycast.BOX, (*half, 0.0), offset, mat)


def make_room(half_x: float, half_y: float, height: float, rng: np.random.Generator) -> SceneObject:
    t = 0.1  # slab thickness outside the interior
    floor = _material(rng, False, _choice(rng, (raycast.TILES, raycast.WOOD)), 0.4)
    wall = _material(rng, False, _choice(rng, (raycast.NOISE, raycast.MARBLE)), 0.3)
    wall2 = _material(rng, False, raycast.NOISE, 0.25)
    ceiling = _material(rng, False, raycast.NOISE, 0.5)
    parts = [
        _box((half_x + t, half_y + t, t / 2), (0.0, 0.0, -t / 2), floor),
        _box((half_x + t, half_y + t, t / 2), (0.0, 0.0, height + t / 2), ceiling),
        _box((t / 2, half_y + t, height / 2), (half_x + t / 2, 0.0, height / 2), wall),
        _box((t / 2, half_y + t, height / 2), (-half_x - t / 2, 0.0, height / 2), wall2),
        _box((half_x + t, t / 2, height / 2), (0.0, half_y + t / 2, height / 2), wall2),
        _box((half_x + t, t / 2, height / 2), (0.0, -half_y - t / 2, height / 2), wall),
    ]
    return SceneObject(0, "room", "room", parts, np.zeros(3), height=height)


def make_table(oid: int, rng: np.random.Generator) -> tuple[SceneObject, list[Surface]]:
    hx, hy, h = rng.uniform(0.5, 0.75), rng.uniform(0.35, 0.5), rng.uniform(0.72, 0.8)
    top_mat = _material(rng, False, raycast.WOOD, 0.12)
    leg_mat = _material(rng, False, raycast.NOISE, 0.05)
    parts = [_box((hx, hy, 0.025), (0.0, 0.0, h - 0.025), top_mat)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(
                _box(
                    (0.03, 0.03, (h - 0.05) / 2),
                    (sx * (hx - 0.06), sy * (hy - 0.06), (h - 0.05) / 2),
                    leg_mat,
                )
            )
    obj = SceneObject(
        oid, f"obj{oid:03d}_table", "table", parts, np.zeros(3), footprint=math.hypot(hx, hy), height=h
    )
    return obj, [Surface("table", oid, np.zeros(2), np.array([hx - 0.03, hy - 0.03]), 0.0, h, 0.45)]


def make_shelf(oid: int, rng: np.random.Generator) -> tuple[SceneObject, list[Surface]]:
    hx, hy, h = rng.uniform(0.55, 0.8), 0.19, rng.uniform(1.7, 1.9)
    mat = _material(rng, False, raycast.WOOD, 0.15)
    back = _material(rng, False, raycast.NOISE, 0.1)
    parts = [
        _box((0.02, hy, h / 2), (-hx + 0.02, 0.0, h / 2), mat),
        _box((0.02, hy, h / 2), (hx - 0.02, 0.0, h / 2), mat),
        _box((hx, 0.01, h / 2), (0.0, hy - 0.01, h / 2), back),
    ]
    boards = [0.05, 0.5, 0.95, 1.4, h - 0.02]
    surfaces = []
    for i, z in enumerate(boards):
        parts.append(_box((hx - 0.04, hy - 0.02, 0.02), (0.0, -0.01, z - 0.02), mat))
        if i < len(boards) - 2:  # the top two are above eye height or capped
            surfaces.append((f"shelf{i}", z, boards[i + 1] - z - 0.06))
    obj = SceneObject(
        oid, f"obj{oid:03d}_shelf", "shelf", parts, np.zeros(3), footprint=math.hypot(hx, hy), height=h
    )
    return obj, [
        Surface(name, oid, np.array([0.0, -0.02]), np.array([hx - 0.07, hy - 0.05]), 0.0, z, c)
        for name, z, c in surfaces
    ]


def make_cabinet(oid: int, rng: np.random.Generator) -> tuple[SceneObject, list[Surface]]:
    hx, hy, h = rng.uniform(0.35, 0.55), rng.uniform(0.22, 0.3), rng.uniform(0.8, 1.0)
    mat = _material(rng, False, _choice(rng, (raycast.CHECKER, raycast.MARBLE, raycast.WOOD)), 0.12)
    parts = [
        _box((hx, hy, h / 2 - 0.04), (0.0, 0.0, h / 2), mat),
        _box((hx + 0.01, hy + 0.01, 0.02), (0.0, 0.0, h - 0.02), _material(rng, False, raycast.WOOD, 0.1)),
        _box((hx - 0.02, hy - 0.02, 0.02), (0.0, 0.0, 0.02), mat),
    ]
    obj = SceneObject(
        oid, f"obj{oid:03d}_cabinet", "cabinet", parts, np.zeros(3), footprint=math.hypot(hx, hy), height=h
    )
    return obj, [Surface("cabinet", oid, np.zeros(2), np.array([hx - 0.03, hy - 0.03]), 0.0, h, 0.6)]


def make_sofa(oid: int, rng: np.random.Generator) -> tuple[SceneObject, list[Surface]]:
    hx, hy = rng.uniform(0.8, 1.1), 0.42
    mat = _material(rng, True, _choice(rng, (raycast.NOISE, raycast.CHECKER)), 0.08)
    parts = [
        _box((hx, hy, 0.21), (0.0, 0.0, 0.21), mat),
        _box((hx, 0.1, 0.22), (0.0, hy - 0.1, 0.64), mat),
        _box((0.1, hy, 0.12), (-hx + 0.1, 0.0, 0.54), mat),
        _box((0.1, hy, 0.12), (hx - 0.1, 0.0, 0.54), mat),
    ]
    obj = SceneObject(
        oid, f"obj{oid:03d}_sofa", "sofa", parts, np.zeros(3), footprint=math.hypot(hx, hy), height=0.86
    )
    return obj, [
        Surface("sofa", oid, np.array([0.0, -0.08]), np.array([hx - 0.25, hy - 0.22]), 0.0, 0.42, 0.4)
    ]


def make_prop(
    oid: int, category: str, rng: np.random.Generator, scale: float = 1.0, elongated: bool = False
) -> SceneObject:
    """A small object with its origin at the centre of its base; `elongated` boxes are never near-square."""
    mat = _material(rng, True, None, 0.04 * scale)
    u = lambda lo, hi: float(rng.uniform(lo, hi)) * scale  # noqa: E731
    seed = int(rng.integers(0, 1000))
    sides: tuple[float, float] | None = None  # footprint sides of shapes whose turn may not show
    if category == "box":
        a, b, c = u(0.04, 0.12), u(0.03, 0.08), u(0.03, 0.12)
        if elongated:
            b = a / float(rng.uniform(1.5, 2.5))
        parts, foot, height = [_box((a, b, c), (0.0, 0.0, c), mat)], math.hypot(a, b), 2 * c
        sides = (a, b)
    elif category == "cylinder":
        r, h = u(0.03, 0.07), u(0.04, 0.12)
        parts, foot, height = [Part(raycast.CYLINDER, (r, h, 0.0, 0.0), (0.0, 0.0, h), mat)], r, 2 * h
    elif category == "sphere":
        r = u(0.04, 0.09)
        parts, foot, height = [Part(raycast.ELLIPSOID, (r, r, r, 0.0), (0.0, 0.0, r), mat)], r, 2 * r
    elif category == "cone":
        r, h = u(0.04, 0.08), u(0.05, 0.12)
        parts, foot, height = [Part(raycast.CONE, (r, h, 0.0, 0.0), (0.0, 0.0, h), mat)], r, 2 * h
    elif category == "torus":
        big, small = u(0.05, 0.08), u(0.015, 0.03)
        parts, foot, height = (
            [Part(raycast.TORUS, (big, small, 0.0, 0.0), (0.0, 0.0, small), mat)],
            big + small,
            2 * small,
        )
    elif category == "blob":
        rx, ry, rz, amp = u(0.05, 0.1), u(0.04, 0.08), u(0.04, 0.08), 0.012 * scale
        part = Part(raycast.BLOB, (rx, ry, rz, amp), (0.0, 0.0, rz + amp), mat, seed=seed)
        parts, foot, height = [part], max(rx, ry) + amp, 2 * (rz + amp)
        sides = (rx, ry)
    elif category == "lblock":
        a, b, c = u(0.06, 0.1), u(0.025, 0.04), u(0.025, 0.05)
        mat2 = _material(rng, True, None, 0.04 * scale)
        parts = [
            _box((a, b, c), (0.0, -b, c), mat),
            _box((b, a, c), (a - b, a - 2 * b, c), mat2),
        ]
        foot, height = math.hypot(a, a) + b, 2 * c
    else:
        raise ValueError(f"unknown prop category {category!r}")
    # The bounding circle of all parts in the xy plane (conservative for composite shapes).
    foot = max(foot, *(math.hypot(*p.offset[:2]) + math.hypot(*p.local_half_extents()[:2]) for p in parts))
    # A turn about z must change the silhouette visibly: round shapes and near-square boxes do not count.
    symmetric = category in SYMMETRIC or (sides is not None and max(sides) < MIN_ASPECT * min(sides))
    return SceneObject(
        oid, f"obj{oid:03d}_{category}", category, parts, np.zeros(3), movable=True,
        symmetric=symmetric, footprint=foot, height=height,
    )  # fmt: skip


def _rect_distance(p: np.ndarray, centre: np.ndarray, half: np.ndarray, yaw: float) -> float:
    local = yaw_matrix(-yaw)[:2, :2] @ (p - centre)
    q = np.abs(local) - half
    return float(np.linalg.norm(np.maximum(q, 0.0)) + min(max(q[0], q[1]), 0.0))


def place_on(
    prop: SceneObject,
    surface: Surface,
    layout: Layout,
    rng: np.random.Generator,
    config: LayoutConfig,
    ignore: set[int] | None = None,
    tries: int = 60,
) -> SceneObject | None:
    """Put `prop` at a random free spot of `surface` with a random yaw; None if it does not fit."""
    if prop.height > surface.clearance:
        return None
    room = (layout.half_x, layout.half_y)
    ignore = ignore or set()
    others = [
        o for o in layout.state.objects if o.movable and o.support == surface.name and o.id not in ignore
    ]
    span = surface.half - prop.footprint
    if (span <= 0).any():
        return None
    for _ in range(tries):
        xy = surface.to_world(rng.uniform(-span, span))
        if any(
            np.linalg.norm(xy - o.position[:2]) < prop.footprint + o.footprint + config.prop_gap
            for o in others
        ):
            continue
        if surface.name == "floor":
            if abs(xy[0]) > room[0] - prop.footprint - 0.1 or abs(xy[1]) > room[1] - prop.footprint - 0.1:
                continue
            if any(_rect_distance(xy, c, h, y) < prop.footprint + 0.1 for c, h, y in layout.furniture_rects):
                continue
        yaw = rng.uniform(-math.pi, math.pi)
        placed = prop.placed(np.array([xy[0], xy[1], surface.z]), yaw)
        placed.support = surface.name
        return placed
    return None


def make_layout(seed: int, config: LayoutConfig | None = None) -> Layout:
    """A furnished room; the same seed gives the same room."""
    cfg = config or LayoutConfig()
    rng = np.random.default_rng(seed)
    half_x, half_y = rng.uniform(*cfg.room_half_x), rng.uniform(*cfg.room_half_y)
    height = rng.uniform(*cfg.room_height)
    objects = [make_room(half_x, half_y, height, rng)]
    surfaces = [Surface("floor", 0, np.zeros(2), np.array([half_x, half_y]), 0.0, 0.0, 1.0)]
    rects: list[tuple[np.ndarray, np.ndarray, float]] = []
    pois: list[np.ndarray] = []

    # Wall furniture: one piece per wall, on three of the four walls, backs to the wall.
    walls = rng.permutation(4)[:3]
    makers = [make_shelf, make_cabinet, make_sofa]
    oid = 1
    for maker, wall in zip(makers, walls, strict=True):
        obj, surfs = maker(oid, rng)
        yaw = [-math.pi / 2, math.pi / 2, 0.0, math.pi][wall]  # turns the object's +y (its back) to the wall
        depth = obj.box()[1][1]
        along_len = (half_y if wall < 2 else half_x) - obj.footprint - 0.3
        along = rng.uniform(-along_len, along_len) if along_len > 0 else 0.0
        dist = (half_x if wall < 2 else half_y) - depth - cfg.wall_clearance
        xy = {0: (dist, along), 1: (-dist, along), 2: (along, dist), 3: (along, -dist)}[int(wall)]
        obj = obj.placed(np.array([xy[0], xy[1], 0.0]), yaw)
        objects.append(obj)
        lo, hi = obj.box()
        rects.append(((lo[:2] + hi[:2]) / 2, (hi[:2] - lo[:2]) / 2, 0.0))
        for s in surfs:
            s.center = obj.position[:2] + yaw_matrix(yaw)[:2, :2] @ s.center
            s.yaw = yaw
            surfaces.append(s)
            pois.append(np.array([s.center[0], s.center[1], s.z + 0.1]))
        oid += 1

    table, table_surfs = make_table(oid, rng)
    table_yaw = rng.uniform(-0.5, 0.5)
    table_xy = rng.uniform(-0.3, 0.3, size=2)
    table = table.placed(np.array([table_xy[0], table_xy[1], 0.0]), table_yaw)
    objects.append(table)
    hx, hy = table_surfs[0].half + 0.03
    rects.append((table_xy, np.array([hx, hy]), table_yaw))
    table_surfs[0].center = table_xy
    table_surfs[0].yaw = table_yaw
    surfaces.extend(table_surfs)
    pois.append(np.array([table_xy[0], table_xy[1], table.height + 0.1]))
    oid += 1

    lights = np.array(
        [
            [
                rng.uniform(-0.6, 0.6) * half_x,
                rng.uniform(-0.6, 0.6) * half_y,
                height - 0.25,
                rng.uniform(*cfg.light_intensity),
            ]
            for _ in range(cfg.lights)
        ]
    )
    layout = Layout(
        seed, half_x, half_y, height, SceneState(objects, lights, cfg.lighting), surfaces, rects, pois, oid
    )

    n_props = int(rng.integers(cfg.props[0], cfg.props[1] + 1))
    prop_surfaces = [s for s in surfaces if s.name != "floor"]
    for _ in range(n_props):
        on_floor = rng.uniform() < cfg.floor_prop_share
        surface = (
            layout.surface("floor") if on_floor else prop_surfaces[int(rng.integers(len(prop_surfaces)))]
        )
        category = PROP_CATEGORIES[int(rng.integers(len(PROP_CATEGORIES)))]
        prop = make_prop(layout.next_id, category, rng, scale=2.0 if on_floor else 1.0)
        placed = place_on(prop, surface, layout, rng, cfg)
        if placed is not None:
            layout.add(placed)
    for _ in range(4 * cfg.min_asymmetric_props):
        if sum(o.movable and not o.symmetric for o in layout.state.objects) >= cfg.min_asymmetric_props:
            break
        surface = prop_surfaces[int(rng.integers(len(prop_surfaces)))]
        category = "lblock" if rng.uniform() < 0.5 else "box"
        placed = place_on(make_prop(layout.next_id, category, rng, elongated=True), surface, layout, rng, cfg)
        if placed is not None:
            layout.add(placed)
    return layout
