"""Generate a change scenario: images of both states, ground-truth masks, cameras, and the change list."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from scar3d_core.scene.camera import Camera
from scar3d_core.scene.colmap import write_colmap_text
from scar3d_core.synthetic.cameras import CameraConfig, covered_by, pre_walk, targeted_views, walk_views
from scar3d_core.synthetic.changes import ChangeConfig, make_changes
from scar3d_core.synthetic.layout import Layout, LayoutConfig, make_layout
from scar3d_core.synthetic.scene import SceneState, render_view

Progress = Callable[[int, int, str], None]
"""progress(done, total, message)"""

FORMAT_VERSION = 1


@dataclass(frozen=True)
class ScenarioConfig:
    """One synthetic change scenario."""

    layout_seed: int = 0
    """Which room: the same seed gives the same room and the same pre-change walk."""
    change: str = "insert"
    """insert, remove, translate, rotate, mixed, or none (a control batch with nothing changed)."""
    objects: int = 1
    """Number of changed objects."""
    seed: int = 0
    """Seed of the changes and of the post-change and test cameras."""
    supersample: int = 2
    """Colour rays per pixel along each axis (anti-aliasing)."""
    shadows: bool = True
    """Cast shadows from the point lights."""
    min_change_fraction: float = 0.003
    """A post or test view is redrawn (up to a limit) until changed objects cover this fraction of it."""
    cameras: CameraConfig = field(default_factory=CameraConfig)
    """Camera paths and image size."""
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    """Room generator ranges."""
    change_config: ChangeConfig = field(default_factory=ChangeConfig)
    """Change placement."""


@dataclass
class ViewTruth:
    """Ground truth of one post-change or test view."""

    addition: np.ndarray  # [H, W] bool: a changed object is visible here in the post-change state
    removal: np.ndarray  # [H, W] bool: a changed object is visible here in the pre-change state
    ids_pre: np.ndarray  # [H, W] int32 object ids, pre-change
    ids_post: np.ndarray  # [H, W] int32 object ids, post-change
    depth_pre: np.ndarray  # [H, W] float32 camera-space z, pre-change
    depth_post: np.ndarray  # [H, W] float32 camera-space z, post-change


def change_masks(
    ids_pre: np.ndarray, ids_post: np.ndarray, changed_pre: set[int], changed_post: set[int]
) -> tuple[np.ndarray, np.ndarray]:
    """(addition, removal) [H, W] bool from per-pixel object ids of both states."""
    addition = np.isin(ids_post, sorted(changed_post)) if changed_post else np.zeros(ids_post.shape, bool)
    removal = np.isin(ids_pre, sorted(changed_pre)) if changed_pre else np.zeros(ids_pre.shape, bool)
    return addition, removal


def _save_png(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if array.dtype == bool:
        Image.fromarray(array.astype(np.uint8) * 255).save(path)
    else:
        Image.fromarray(np.round(np.clip(array, 0, 1) * 255).astype(np.uint8)).save(path)


def render_pre(
    layout: Layout, cameras: list[Camera], cfg: ScenarioConfig, progress: Progress | None
) -> list[np.ndarray]:
    images = []
    for i, cam in enumerate(cameras):
        images.append(render_view(layout.state, cam, cfg.supersample, True, cfg.shadows).image)
        if progress:
            progress(i + 1, len(cameras), "pre views")
    return images  # type: ignore[return-value]


def generate_scenario(
    out_dir: str | Path,
    config: ScenarioConfig | None = None,
    progress: Progress | None = None,
    pre_images: dict[tuple[object, ...], list[np.ndarray]] | None = None,
) -> Path:
    """Render one scenario into `out_dir` (layout in docs/datasets.md) and return the folder.

    `pre_images` caches pre-change renders between scenarios of the same room (suites).
    """
    cfg = config or ScenarioConfig()
    start = time.perf_counter()
    out = Path(out_dir)
    layout = make_layout(cfg.layout_seed, cfg.layout)
    pre_rng = np.random.default_rng([cfg.layout_seed, 1])
    rng = np.random.default_rng([cfg.layout_seed, cfg.seed, 2])
    post_state, changes = make_changes(layout, cfg.change, cfg.objects, rng, cfg.change_config, cfg.layout)
    changed_pre = {c.object_id for c in changes if c.before is not None}
    changed_post = {c.object_id for c in changes if c.after is not None}

    pre_cams = pre_walk(layout, pre_rng, cfg.cameras)
    key = (
        cfg.layout_seed,
        cfg.supersample,
        cfg.shadows,
        asdict(cfg.cameras).__repr__(),
        asdict(cfg.layout).__repr__(),
    )
    if pre_images is not None and key in pre_images:
        pre = pre_images[key]
    else:
        pre = render_pre(layout, pre_cams, cfg, progress)
        if pre_images is not None:
            pre_images[key] = pre

    targets = []
    for c in changes:
        for obj in (c.before, c.after):
            if obj is not None:
                lo, hi = obj.box()
                targets.append((lo + hi) / 2)
    if not changes:  # a control batch: look at objects that did not change, as a robot would
        props = [o for o in layout.state.objects if o.movable]
        for i in rng.permutation(len(props))[: cfg.cameras.post_views]:
            lo, hi = props[int(i)].box()
            targets.append((lo + hi) / 2)

    def shows_change(cam: Camera, target: np.ndarray) -> bool:
        if not covered_by(cam, target, pre_cams, cfg.cameras):
            return False
        if not changes:
            return True
        small = cam.scaled(cam.width // 4, cam.height // 4)
        a = render_view(post_state, small, shade=False).ids
        b = render_view(layout.state, small, shade=False).ids
        add, rem = change_masks(b, a, changed_pre, changed_post)
        return float((add | rem).mean()) >= cfg.min_change_fraction

    post_cams = targeted_views(
        layout, targets, cfg.cameras.post_views, rng, cfg.cameras, "post", shows_change
    )
    test_cams = targeted_views(
        layout, targets, cfg.cameras.test_views, rng, cfg.cameras, "test", shows_change
    )
    walk_cams = walk_views(pre_cams, cfg.cameras.walk_views, cfg.cameras)

    for name in ("pre", "post", "test", "walk"):
        (out / name / "images").mkdir(parents=True, exist_ok=True)
    for cam, image in zip(pre_cams, pre, strict=True):
        _save_png(out / "pre" / "images" / f"{cam.name}.png", image)
    truth: dict[str, dict[str, float]] = {}
    for split, cams in (("post", post_cams), ("test", test_cams), ("walk", walk_cams)):
        for i, cam in enumerate(cams):
            after = render_view(post_state, cam, cfg.supersample, True, cfg.shadows)
            before = render_view(layout.state, cam, shade=False)
            add, rem = change_masks(before.ids, after.ids, changed_pre, changed_post)
            _save_png(out / split / "images" / f"{cam.name}.png", after.image)  # type: ignore[arg-type]
            _save_png(out / split / "masks" / f"{cam.name}_addition.png", add)
            _save_png(out / split / "masks" / f"{cam.name}_removal.png", rem)
            (out / split / "gt").mkdir(parents=True, exist_ok=True)
            np.savez_compressed(
                out / split / "gt" / f"{cam.name}.npz",
                ids_pre=before.ids, ids_post=after.ids, depth_pre=before.depth, depth_post=after.depth,
            )  # fmt: skip
            truth[cam.name] = {"addition_fraction": float(add.mean()), "removal_fraction": float(rem.mean())}
            if progress:
                progress(i + 1, len(cams), f"{split} views")

    all_cams = (
        [(c, "pre") for c in pre_cams]
        + [(c, "post") for c in post_cams]
        + [(c, "test") for c in test_cams]
        + [(c, "walk") for c in walk_cams]
    )
    cameras_json = {c.name: {**c.to_dict(), "split": split} for c, split in all_cams}
    (out / "cameras.json").write_text(json.dumps(cameras_json, indent=1))
    write_colmap_text(
        out / "colmap", [c for c, _ in all_cams], [f"{s}/images/{c.name}.png" for c, s in all_cams]
    )
    changes_json = {
        "format_version": FORMAT_VERSION,
        "scenario": {
            "layout_seed": cfg.layout_seed,
            "change": cfg.change,
            "objects": cfg.objects,
            "seed": cfg.seed,
        },
        "changes": [c.to_json() for c in changes],
        "objects_pre": [o.describe() for o in layout.state.objects],
        "objects_post": [o.describe() for o in post_state.objects],
        "views": truth,
        "seconds": round(time.perf_counter() - start, 2),
    }
    (out / "changes.json").write_text(json.dumps(changes_json, indent=1))
    return out


def state_of(config: ScenarioConfig) -> tuple[Layout, SceneState, list]:  # type: ignore[type-arg]
    """The pre-change layout, post-change state and changes of a scenario, without rendering."""
    layout = make_layout(config.layout_seed, config.layout)
    rng = np.random.default_rng([config.layout_seed, config.seed, 2])
    post, changes = make_changes(
        layout, config.change, config.objects, rng, config.change_config, config.layout
    )
    return layout, post, changes
