"""pycolmap structure from motion: build a baseline's registration model (localisation: issue 5)."""

from scar3d_core.sfm.reconstruct import SfmAttempt, SfmConfig, SfmError, SfmResult, reconstruct

__all__ = ["SfmAttempt", "SfmConfig", "SfmError", "SfmResult", "reconstruct"]
