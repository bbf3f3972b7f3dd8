"""The chain of changes of a long-lived site (scar3d_core.synthetic.chain): undo and move-again."""

from __future__ import annotations

import numpy as np

from scar3d_core.synthetic.chain import MOVE_AGAIN, UNDO, ChainConfig, _step_change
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
