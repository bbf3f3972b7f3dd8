"""3DGS optimisation: baseline training (local masked updates come with issue 7)."""

from scar3d_core.train.baseline import TrainConfig, TrainResult, init_from_points, train_baseline

__all__ = ["TrainConfig", "TrainResult", "init_from_points", "train_baseline"]
