"""Named sets of scenarios for the evaluation issues."""

from __future__ import annotations

from dataclasses import replace

from scar3d_core.errors import Scar3dError
from scar3d_core.synthetic.changes import CHANGE_TYPES, NO_CHANGE
from scar3d_core.synthetic.generate import ScenarioConfig

COUNTS = (1, 2, 4)


def standard_suite(base: ScenarioConfig | None = None) -> dict[str, ScenarioConfig]:
    """15 scenarios: every change type with 1, 2 and 4 objects, spread over three rooms (5 each)."""
    base = base or ScenarioConfig()
    suite = {}
    for t, change in enumerate(CHANGE_TYPES):
        for c, count in enumerate(COUNTS):
            room = (t + c) % 3
            suite[f"room{room}_{change}{count}"] = replace(
                base, layout_seed=room, change=change, objects=count, seed=10 * t + c
            )
    return dict(sorted(suite.items()))


def smoke_suite(base: ScenarioConfig | None = None) -> dict[str, ScenarioConfig]:
    """Two quick scenarios for checking a pipeline end to end."""
    base = base or ScenarioConfig()
    return {
        "room0_insert1": replace(base, layout_seed=0, change="insert", objects=1, seed=0),
        "room1_mixed2": replace(base, layout_seed=1, change="mixed", objects=2, seed=1),
    }


def nochange_suite(base: ScenarioConfig | None = None) -> dict[str, ScenarioConfig]:
    """Control batches, one per room of the standard suite: nothing changed, so nothing may be found."""
    base = base or ScenarioConfig()
    return {f"room{room}_none": replace(base, layout_seed=room, change=NO_CHANGE, objects=0, seed=90 + room)
            for room in range(3)}  # fmt: skip


SUITES = {"standard": standard_suite, "smoke": smoke_suite, "nochange": nochange_suite}


def get_suite(name: str, base: ScenarioConfig | None = None) -> dict[str, ScenarioConfig]:
    if name not in SUITES:
        raise Scar3dError(f"unknown suite {name!r}: use one of {', '.join(SUITES)}")
    return SUITES[name](base)
