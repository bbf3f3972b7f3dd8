"""Procedural CCS3D-like indoor scenes with controlled changes and exact ground truth.

`generate_scenario` renders one scenario to disk, `load_scene` reads it back, `get_suite` names
sets of scenarios (`standard`: 15 scenarios, every change type with 1, 2 and 4 objects, three rooms).
"""

from scar3d_core.synthetic.changes import CHANGE_TYPES, ChangeConfig, ChangeError
from scar3d_core.synthetic.dataset import DatasetError, SyntheticScene, load_scene
from scar3d_core.synthetic.generate import ScenarioConfig, generate_scenario
from scar3d_core.synthetic.suites import get_suite

__all__ = [
    "CHANGE_TYPES",
    "ChangeConfig",
    "ChangeError",
    "DatasetError",
    "ScenarioConfig",
    "SyntheticScene",
    "generate_scenario",
    "get_suite",
    "load_scene",
]
