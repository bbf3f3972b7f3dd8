"""Scene changes: insert, remove, translate, rotate and mixed, placed physically plausibly."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from scar3d_core.errors import Scar3dError
from scar3d_core.synthetic.layout import PROP_CATEGORIES, Layout, LayoutConfig, make_prop, place_on
from scar3d_core.synthetic.scene import SceneObject, SceneState

CHANGE_TYPES = ("insert", "remove", "translate", "rotate", "mixed")
NO_CHANGE = "none"
"""The change type of a control batch: the post views show the room exactly as before."""
"""Scenario change types; `mixed` combines the four simple ones."""
SIMPLE_OPS = ("insert", "remove", "translate", "rotate")


@dataclass(frozen=True)
class ChangeConfig:
    """How changes are drawn."""

    rotation_deg: tuple[float, float] = (45.0, 135.0)
    """Magnitude range of a rotation about the vertical axis (either sign)."""
    min_translation_footprints: float = 2.2
    """A translated object moves at least this many footprint radii (so before and after do not overlap)."""
    insert_on_floor: float = 0.2
    """Probability that an inserted object goes on the floor (drawn larger) rather than on furniture."""
    tries: int = 80
    """Attempts to find a valid placement before giving up."""


@dataclass
class Change:
    """One changed object, with its state before (None if inserted) and after (None if removed)."""

    op: str
    object_id: int
    name: str
    before: SceneObject | None
    after: SceneObject | None

    def to_json(self) -> dict[str, object]:
        return {
            "op": self.op,
            "object_id": self.object_id,
            "object": self.name,
            "before": None if self.before is None else self.before.describe(),
            "after": None if self.after is None else self.after.describe(),
        }


class ChangeError(Scar3dError):
    """A requested change cannot be made in this room (e.g. nowhere to put an object)."""


def make_changes(
    layout: Layout, kind: str, count: int, rng: np.random.Generator, config: ChangeConfig | None = None,
    layout_config: LayoutConfig | None = None,
) -> tuple[SceneState, list[Change]]:  # fmt: skip
    """The post-change state of `layout` with `count` changed objects of type `kind`."""
    cfg = config or ChangeConfig()
    lcfg = layout_config or LayoutConfig()
    if kind == NO_CHANGE:
        return copy.deepcopy(layout.state), []
    if kind not in CHANGE_TYPES:
        raise ChangeError(
            f"unknown change type {kind!r}: use one of {', '.join(CHANGE_TYPES)} or {NO_CHANGE!r}"
        )
    if count < 1:
        raise ChangeError("a scenario needs at least one changed object")
    if kind == "mixed":
        ops = [SIMPLE_OPS[i % 4] for i in rng.permutation(4)][: min(count, 4)]
        ops += [SIMPLE_OPS[int(rng.integers(4))] for _ in range(count - len(ops))]
    else:
        ops = [kind] * count
    post = copy.deepcopy(layout)
    changes: list[Change] = []
    touched: set[int] = set()
    for op in ops:
        change = _one_change(op, post, rng, cfg, lcfg, touched)
        touched.add(change.object_id)
        changes.append(change)
    return post.state, changes


def _props(layout: Layout, touched: set[int], asymmetric: bool = False) -> list[SceneObject]:
    return [
        o
        for o in layout.state.objects
        if o.movable and o.id not in touched and not (asymmetric and o.symmetric)
    ]


def _replace(layout: Layout, new: SceneObject) -> None:
    layout.state.objects = [new if o.id == new.id else o for o in layout.state.objects]


def _one_change(
    op: str, post: Layout, rng: np.random.Generator, cfg: ChangeConfig, lcfg: LayoutConfig, touched: set[int]
) -> Change:
    if op == "insert":
        for _ in range(cfg.tries):
            on_floor = rng.uniform() < cfg.insert_on_floor
            surfaces = [s for s in post.surfaces if (s.name == "floor") == on_floor]
            surface = surfaces[int(rng.integers(len(surfaces)))]
            category = PROP_CATEGORIES[int(rng.integers(len(PROP_CATEGORIES)))]
            prop = make_prop(post.next_id, category, rng, scale=2.0 if on_floor else 1.0)
            placed = place_on(prop, surface, post, rng, lcfg)
            if placed is not None:
                post.add(placed)
                return Change("insert", placed.id, placed.name, None, placed)
        raise ChangeError("found no free place to insert an object")
    candidates = _props(post, touched, asymmetric=op == "rotate")
    if not candidates:
        raise ChangeError(f"no object left to {op}")
    order = rng.permutation(len(candidates))
    if op == "remove":
        obj = candidates[int(order[0])]
        post.state.objects = [o for o in post.state.objects if o.id != obj.id]
        return Change("remove", obj.id, obj.name, obj, None)
    for index in order:
        obj = candidates[int(index)]
        if op == "rotate":
            lo, hi = cfg.rotation_deg
            angle = math.radians(rng.uniform(lo, hi)) * (1 if rng.uniform() < 0.5 else -1)
            moved = obj.placed(obj.position, obj.yaw + angle)
            _replace(post, moved)
            return Change("rotate", obj.id, obj.name, obj, moved)
        surface = post.surface(obj.support or "floor")
        for _ in range(cfg.tries // 4):
            placed = place_on(obj, surface, post, rng, lcfg, ignore={obj.id})
            if placed is None:
                break
            if (
                np.linalg.norm(placed.position[:2] - obj.position[:2])
                >= cfg.min_translation_footprints * obj.footprint
            ):
                moved = placed.placed(placed.position, obj.yaw)  # a translation keeps the orientation
                _replace(post, moved)
                return Change("translate", obj.id, obj.name, obj, moved)
    raise ChangeError(f"found no object that can {op}")
