"""The chain of changes of a long-lived site (scar3d_core.synthetic.chain): undo and move-again."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from scar3d_core.synthetic.cameras import CameraConfig
from scar3d_core.synthetic.chain import MOVE_AGAIN, UNDO, ChainConfig, _step_change, generate_chain
from scar3d_core.synthetic.layout import make_layout


def test_a_chain_undoes_a_removal_and_moves_a_translated_object_again() -> None:
    cfg = ChainConfig()
    room = make_layout(cfg.layout_seed, cfg.layout)
    rng = np.random.default_rng(0)
    history = []
    ops = []
    for kind in ("remove", "insert", "translate", UNDO, "rotate", MOVE_AGAIN, UNDO):
        history.append(_step_change(kind, room, history, rng, cfg))
        ops.append(history[-1].op)
    assert ops == ["remove", "insert", "translate", "remove", "rotate", "translate", "insert"]
    removed, inserted, moved, undone, _, again, undone2 = history
    # The first undo takes the most recent insertion out again.
    assert undone.object_id == inserted.object_id
    # Move-again takes the object translated before, from where the first move left it.
    assert again.object_id == moved.object_id and again.before is not None and moved.after is not None
    assert np.allclose(again.before.position, moved.after.position)
    assert not np.allclose(again.after.position, moved.after.position)  # type: ignore[union-attr]
    # The second undo skips the first (an undo) and the insertion it undid: it puts the removed
    # object back as it was.
    assert undone2.object_id == removed.object_id and undone2.after == removed.before
    ids = {o.id for o in room.state.objects}
    assert removed.object_id in ids and inserted.object_id not in ids


def test_every_step_is_photographed_where_its_change_shows(tmp_path: Path) -> None:
    """The first draw of step 1 (a small L-block) shows in 1 of 4 views; the step draws another."""
    cfg = ChainConfig(steps=2, supersample=1, cameras=CameraConfig(pre_views=4, post_views=4))
    doc = json.loads((generate_chain(tmp_path, cfg) / "chain.json").read_text())
    for step in doc["steps"]:
        shown = [f >= cfg.min_change_fraction for f in step["views"].values()]
        assert sum(shown) >= cfg.min_showing_views * len(shown), step
    # A test view's unchanged pixels look as they did at first (no shadow of a moved object either).
    for k in (1, 2):
        for name in doc["tests"]:
            keep = np.asarray(Image.open(tmp_path / "tests" / str(k) / f"{name}_unchanged.png")) > 127
            now, was = (np.asarray(Image.open(tmp_path / "tests" / str(j) / f"{name}.png"), np.float64) / 255
                        for j in (k, 0))  # fmt: skip
            assert keep.mean() > 0.5
            assert np.abs(now - was).mean(-1)[keep].max() <= cfg.shade_tolerance + 1.5 / 255
    # Each probe changes an object no step touched, in the first state and in the last, and shows.
    assert [p["kind"] for p in doc["probes"]] == list(cfg.probes)
    touched = {step["object"] for step in doc["steps"]}
    for probe in doc["probes"]:
        assert probe["object"] not in touched
        for tag in ("first", "last"):
            views = probe["views"][tag]
            shown = [f >= cfg.min_change_fraction for f in views.values()]
            assert sum(shown) >= cfg.min_showing_views * len(shown)
            for name in views:
                masks = tmp_path / "probes" / str(probe["probe"]) / tag / "masks"
                add, rem = (np.asarray(Image.open(masks / f"{name}_{kind}.png")) > 127
                            for kind in ("addition", "removal"))  # fmt: skip
                assert (add | rem).mean() == views[name]
                assert not add.any() if probe["kind"] == "remove" else add.any()
    first = ChainConfig(steps=1, supersample=1, min_showing_views=0.0, cameras=cfg.cameras, probes=())
    plain = json.loads((generate_chain(tmp_path / "plain", first) / "chain.json").read_text())["steps"][0]
    assert plain["object"] != doc["steps"][0]["object"]
    assert sum(f >= cfg.min_change_fraction for f in plain["views"].values()) < 2, plain
