"""Continual reconstruction: update the scene where it changed (ALGORITHM.md section 6)."""

from scar3d_core.update.scene_update import UpdateConfig, UpdateResult, UpdateView, update_scene

__all__ = ["UpdateConfig", "UpdateResult", "UpdateView", "update_scene"]
