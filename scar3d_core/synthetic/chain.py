"""A chain of changes in one synthetic room, for a site that lives for months: the dense baseline
walk of the first state, then one post-change batch per step, each step changing one object of the
previous step's state (some changes undone later, some objects moved twice).

Layout of the folder (`generate_chain`):

    pre/images/<cam>.png             dense walk of state 0 (the baseline's photos)
    cameras.json                     every camera (world frame): pre, each step's post views, tests
    steps/<k>/images/<cam>.png       post views of state k (k = 1 .. steps)
    steps/<k>/masks/<cam>_addition.png, _removal.png   change of state k against state k - 1
    tests/<k>/<cam>.png, <cam>_unchanged.png           fixed test views of state k; pixels no change
                                                       up to step k touched, nor its shadow (for drift
                                                       of the rest)
    probes/<i>/<first|last>/images/<cam>.png, masks/<cam>_addition.png, _removal.png
                                     probe i: one more change of an object no step touched, made
                                     both to the first state and to the last, photographed from the
                                     same cameras (detection on version 1 against the last version,
                                     on the same change)
    chain.json                       the step list: kind, object, and each view's changed fraction;
                                     the probes
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scar3d_core.scene.camera import Camera
from scar3d_core.synthetic.cameras import CameraConfig, covered_by, pre_walk, targeted_views
from scar3d_core.synthetic.changes import Change, ChangeConfig, ChangeError, _one_change
from scar3d_core.synthetic.generate import _save_png, change_masks
from scar3d_core.synthetic.layout import Layout, LayoutConfig, make_layout
from scar3d_core.synthetic.scene import SceneObject, render_view

UNDO = "undo"
"""Put back an object an earlier step removed, or take out one an earlier step inserted."""
UNDONE = " (undo)"
"""Suffix of the name of a change that undoes an earlier one."""
MOVE_AGAIN = "move-again"
"""Translate an object an earlier step translated."""


@dataclass(frozen=True)
class ChainConfig:
    """A chain of changes in one room."""

    layout_seed: int = 1
    """Which room."""
    steps: int = 20
    """Post-change batches."""
    schedule: tuple[str, ...] = ("remove", "insert", "translate", UNDO, "rotate", MOVE_AGAIN)
    """Change of step k: schedule[(k - 1) % len]; undo and move-again fall back to a removal when
    there is nothing to undo or move again."""
    seed: int = 0
    """Seed of the changes and the post cameras."""
    test_every: int = 8
    """Every this many baseline cameras is a test view (drift of the unchanged regions)."""
    supersample: int = 2
    """Colour rays per pixel along each axis."""
    min_change_fraction: float = 0.003
    """A post view is redrawn (up to a limit) until the step's object covers this fraction of it
    (a robot photographs what it came to inspect), as in the suite's scenarios. (It was 0.01, which
    no view of this room's props reached: every change was photographed from wherever the last
    try stood, some from where they could not be seen.)"""
    min_showing_views: float = 0.5
    """A step's change is drawn again (another object, up to `change_tries` draws) unless at least
    this share of its post views reach `min_change_fraction`: a small object hidden from most
    views is not a change a robot would be sent to photograph. Undo and move-again are not redrawn."""
    change_tries: int = 8
    """Draws of a step's change before the last is kept whatever its views show."""
    shade_tolerance: float = 0.01
    """A test pixel counts as unchanged only while its colour stays within this (mean absolute RGB
    in [0, 1]) of the first state's: a moved object casts its shadow on surfaces no change touched,
    and an update cannot know that from photos that do not show it."""
    probes: tuple[str, ...] = ("remove", "insert", "translate")
    """One probe per entry (a change kind): after the last step, a change of an object no step
    touched (or an insertion clear of every object of both states), made to the first state and to
    the last one, photographed from the same cameras. Detection of a probe on version 1 and on the
    last version compares the two versions on one change; the steps' own changes differ in
    object and kind, so their F1 says more about the change than about the version."""
    cameras: CameraConfig = field(default_factory=lambda: CameraConfig(pre_views=30, post_views=4))
    """Camera paths and image size (post_views: per step)."""
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    """Room generator ranges."""
    change_config: ChangeConfig = field(default_factory=ChangeConfig)
    """Change placement."""


def _step_change(kind: str, room: Layout, history: list[Change], rng: np.random.Generator,
                 cfg: ChainConfig) -> Change:  # fmt: skip
    """Apply one change of `kind` to `room` (in place); returns it."""
    if kind == UNDO:  # the most recent insertion or removal not undone yet (and not an undo)
        live = {o.id for o in room.state.objects}
        undone = {c.object_id for c in history if c.name.endswith(UNDONE)}
        for past in reversed(history):
            if past.name.endswith(UNDONE) or past.object_id in undone:
                continue
            if past.op == "remove" and past.object_id not in live and past.before is not None:
                room.state.objects.append(past.before)
                return Change("insert", past.before.id, past.before.name + UNDONE, None, past.before)
            if past.op == "insert" and past.object_id in live and past.after is not None:
                gone = next(o for o in room.state.objects if o.id == past.object_id)
                room.state.objects = [o for o in room.state.objects if o.id != past.object_id]
                return Change("remove", past.object_id, past.after.name + UNDONE, gone, None)
        kind = "remove"
    if kind == MOVE_AGAIN:
        moved = {c.object_id for c in history if c.op == "translate"}
        live = {o.id for o in room.state.objects}
        again = sorted(moved & live)
        if again:
            others = {o.id for o in room.state.objects if o.id != again[-1]}
            return _one_change("translate", room, rng, cfg.change_config, cfg.layout, others)
        kind = "remove"
    return _one_change(kind, room, rng, cfg.change_config, cfg.layout, set())


def generate_chain(out_dir: str | Path, config: ChainConfig | None = None) -> Path:
    """Render the chain into `out_dir` (layout in the module docstring); returns the folder."""
    cfg = config or ChainConfig()
    out = Path(out_dir)
    room = make_layout(cfg.layout_seed, cfg.layout)
    first = copy.deepcopy(room.state)
    pre_cams = pre_walk(room, np.random.default_rng([cfg.layout_seed, 1]), cfg.cameras)
    rng = np.random.default_rng([cfg.layout_seed, cfg.seed, 3])
    for cam in pre_cams:
        image = render_view(room.state, cam, cfg.supersample, True, True).image
        _save_png(out / "pre" / "images" / f"{cam.name}.png", image)  # type: ignore[arg-type]
    tests = pre_cams[:: cfg.test_every]
    cameras: dict[str, dict[str, object]] = {c.name: {**c.to_dict(), "split": "pre"} for c in pre_cams}
    history: list[Change] = []
    touched: set[int] = set()
    steps = []
    _write_tests(out / "tests" / "0", room, tests, first, touched, cfg)
    for k in range(1, cfg.steps + 1):
        before = copy.deepcopy(room)
        kind = cfg.schedule[(k - 1) % len(cfg.schedule)]
        for attempt in range(cfg.change_tries):
            if attempt:  # the views could not show the last draw: draw another change
                room = copy.deepcopy(before)
            change = _step_change(kind, room, history, rng, cfg)
            changed_pre = {change.object_id} if change.before is not None else set()
            changed_post = {change.object_id} if change.after is not None else set()
            targets = [
                ((o.box()[0] + o.box()[1]) / 2) for o in (change.before, change.after) if o is not None
            ]

            shown: dict[str, bool] = {}  # per camera name: did its last candidate show the change

            def shows(cam: Camera, target: np.ndarray, b: Layout = before, a: Layout = room,
                      pre: set[int] = changed_pre, post: set[int] = changed_post,
                      seen: dict[str, bool] = shown) -> bool:  # fmt: skip
                return _shows(cam, target, b, a, pre, post, pre_cams, cfg, seen)

            views = targeted_views(
                room, targets, cfg.cameras.post_views, rng, cfg.cameras, f"s{k:02d}", shows
            )
            showing = sum(shown.get(cam.name, False) for cam in views)  # the views kept were tried last
            if kind in (UNDO, MOVE_AGAIN) or showing >= cfg.min_showing_views * len(views):
                break
        history.append(change)
        touched.add(change.object_id)
        fractions = _photograph(out / "steps" / str(k), views, before, room, changed_pre, changed_post, cfg)
        for cam in views:
            cameras[cam.name] = {**cam.to_dict(), "split": f"step{k}"}
        _write_tests(out / "tests" / str(k), room, tests, first, touched, cfg)
        steps.append({"step": k, "kind": change.op, "scheduled": kind, "object": change.object_id,
                      "name": change.name, "views": fractions})  # fmt: skip
    first_room = copy.deepcopy(room)
    first_room.state = first  # type: ignore[assignment]
    probe_rng = np.random.default_rng([cfg.layout_seed, cfg.seed, 5])  # the steps stay as they were
    probes = [_probe(i, kind, first_room, room, touched, pre_cams, probe_rng, cfg, out, cameras)
              for i, kind in enumerate(cfg.probes)]  # fmt: skip
    (out / "cameras.json").write_text(json.dumps(cameras, indent=1))
    doc = {"layout_seed": cfg.layout_seed, "steps": steps, "tests": [c.name for c in tests], "probes": probes}
    (out / "chain.json").write_text(json.dumps(doc, indent=1))
    return out


def _write_tests(folder: Path, room: Layout, tests: list[Camera], first: object, touched: set[int],
                 cfg: ChainConfig) -> None:  # fmt: skip
    """The test views of the room's state and the pixels no change so far has touched."""
    for cam in tests:
        now = render_view(room.state, cam, cfg.supersample, True, True)
        was = render_view(first, cam, cfg.supersample, True, True)  # type: ignore[arg-type]
        hit = sorted(touched)
        unchanged = (was.ids == now.ids) & ~np.isin(now.ids, hit) & ~np.isin(was.ids, hit)
        lit = np.abs(np.asarray(now.image, dtype=np.float64) - np.asarray(was.image, dtype=np.float64))
        unchanged &= lit.reshape(*unchanged.shape, -1).mean(-1) <= cfg.shade_tolerance
        _save_png(folder / f"{cam.name}.png", now.image)  # type: ignore[arg-type]
        _save_png(folder / f"{cam.name}_unchanged.png", unchanged)


def _shows(cam: Camera, target: np.ndarray, before: Layout, after: Layout, pre: set[int], post: set[int],
           pre_cams: list[Camera], cfg: ChainConfig, seen: dict[str, bool]) -> bool:  # fmt: skip
    """Whether `cam` shows the change from `before` to `after` (objects `pre` changed in `before`,
    `post` in `after`) over `min_change_fraction` of its pixels, from where a baseline photo
    could have seen the target; records the answer in `seen[cam.name]`."""
    seen[cam.name] = False
    if not covered_by(cam, target, pre_cams, cfg.cameras):
        return False
    small = cam.scaled(cam.width // 4, cam.height // 4)
    ids_b = render_view(before.state, small, shade=False).ids
    ids_a = render_view(after.state, small, shade=False).ids
    add, rem = change_masks(ids_b, ids_a, pre, post)
    seen[cam.name] = float((add | rem).mean()) >= cfg.min_change_fraction
    return seen[cam.name]


def _clear(obj: SceneObject, others: list[SceneObject]) -> bool:
    """Whether the bounding box of `obj` meets none of the props among `others` (other ids; the
    furniture it may stand on or in is not a prop)."""
    lo, hi = obj.box()
    for other in others:
        if other.id == obj.id or not other.movable:
            continue
        olo, ohi = other.box()
        if bool(np.all(lo < ohi) and np.all(olo < hi)):
            return False
    return True


def _probe(index: int, kind: str, first: Layout, last: Layout, touched: set[int], pre_cams: list[Camera],
           rng: np.random.Generator, cfg: ChainConfig, out: Path,
           cameras: dict[str, dict[str, object]]) -> dict[str, object]:  # fmt: skip
    """Probe `index`: one change of `kind` made to the first and to the last state (see
    `ChainConfig.probes`), its views rendered in both; returns its chain.json entry."""
    chosen = None
    for _ in range(cfg.change_tries):
        after_last = copy.deepcopy(last)
        change = _one_change(kind, after_last, rng, cfg.change_config, cfg.layout, touched)
        after_first = copy.deepcopy(first)
        after_first.state.objects = [o for o in after_first.state.objects if o.id != change.object_id]
        if change.after is not None:
            if not _clear(change.after, after_first.state.objects):
                continue  # a prop of the first state stands there
            after_first.state.objects.append(change.after)
        pre = {change.object_id} if change.before is not None else set()
        post = {change.object_id} if change.after is not None else set()
        targets = [(o.box()[0] + o.box()[1]) / 2 for o in (change.before, change.after) if o is not None]
        shown: dict[str, bool] = {}

        def shows(cam: Camera, target: np.ndarray, seen: dict[str, bool] = shown, p: set[int] = pre,
                  q: set[int] = post, a: Layout = after_last) -> bool:  # fmt: skip
            return _shows(cam, target, last, a, p, q, pre_cams, cfg, seen)

        count = cfg.cameras.post_views
        views = targeted_views(after_last, targets, count, rng, cfg.cameras, f"p{index}", shows)
        chosen = (change, after_first, after_last, pre, post, views)
        if sum(shown.get(cam.name, False) for cam in views) >= cfg.min_showing_views * len(views):
            break
    if chosen is None:
        raise ChangeError(f"probe {index}: every {kind} drawn meets a prop of the first state")
    change, after_first, after_last, pre, post, views = chosen
    fractions: dict[str, dict[str, float]] = {}
    for tag, before, after in (("first", first, after_first), ("last", last, after_last)):
        fractions[tag] = _photograph(out / "probes" / str(index) / tag, views, before, after, pre, post, cfg)
    for cam in views:
        cameras[cam.name] = {**cam.to_dict(), "split": f"probe{index}"}
    return {"probe": index, "kind": change.op, "object": change.object_id, "name": change.name,
            "views": fractions}  # fmt: skip


def _photograph(folder: Path, views: list[Camera], before: Layout, after: Layout, pre: set[int],
                post: set[int], cfg: ChainConfig) -> dict[str, float]:  # fmt: skip
    """Render `views` of `after` into `folder`/images, with the change from `before` (objects `pre`
    changed in `before`, `post` in `after`) into `folder`/masks; returns each view's changed
    fraction."""
    fractions = {}
    for cam in views:
        image = render_view(after.state, cam, cfg.supersample, True, True)
        add, rem = change_masks(render_view(before.state, cam, shade=False).ids, image.ids, pre, post)
        _save_png(folder / "images" / f"{cam.name}.png", image.image)  # type: ignore[arg-type]
        _save_png(folder / "masks" / f"{cam.name}_addition.png", add)
        _save_png(folder / "masks" / f"{cam.name}_removal.png", rem)
        fractions[cam.name] = float((add | rem).mean())
    return fractions
