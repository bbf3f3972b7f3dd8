"""The paper's comparison updates (ALGORITHM.md section 6): Post-on-Pre and Mixed.

Both fine-tune every Gaussian of G_pre with the full-image loss, no masks:
- Post-on-Pre: on the post-change photos only;
- Mixed: on the baseline's pre-change photos and the post-change photos together (the paper trains
  from scratch on both sets; on a CPU we start from G_pre, the same budget as Post-on-Pre).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import Tensor

from scar3d_core.render import rasterize
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.train.baseline import GaussianTrainer, TrainConfig
from scar3d_core.update.scene_update import photometric_loss


@dataclass(frozen=True)
class FinetuneConfig:
    """Fine-tuning the whole scene (the comparison rows)."""

    iterations: int = 300
    """Steps (one photo per step)."""
    lambda_dssim: float = 0.2
    """Weight of (1 - SSIM); the rest is L1."""
    lr_means: float = 1.6e-5
    """Learning rate of the centres, times the scene extent (the baseline's final-phase rate scale)."""
    lr_sh_dc: float = 2.5e-3
    """Learning rate of the base colour."""
    lr_sh_rest_factor: float = 1.0 / 20.0
    """The higher SH bands learn at this fraction of it (their gradients are scaled)."""
    extent_margin: float = 1.1
    """The scene extent (scales the centres' rate) is the cameras' radius times this, as 3DGS."""
    lr_opacity: float = 0.05
    """Learning rate of the opacity logits."""
    lr_scales: float = 5e-3
    """Learning rate of the log-scales."""
    lr_quats: float = 1e-3
    """Learning rate of the rotations."""
    raster: RasterConfig = field(default_factory=lambda: RasterConfig(backend="cpu"))
    """Rendering settings."""
    seed: int = 0
    """Random seed (photo order)."""


def finetune(
    model: GaussianModel,
    cameras: list[Camera],
    photos: list[Tensor],
    config: FinetuneConfig | None = None,
    progress: Callable[[float], None] | None = None,
) -> GaussianModel:
    """Every Gaussian of `model` optimised on photos [H, W, 3] seen by `cameras` (same order)."""
    cfg = config or FinetuneConfig()
    if len(cameras) != len(photos) or not cameras:
        raise ValueError("finetune needs one photo per camera and at least one camera")
    centres = torch.stack([c.center.double() for c in cameras])
    extent = float(torch.linalg.norm(centres - centres.mean(0), dim=1).max()) * cfg.extent_margin or 1.0
    train = TrainConfig(lr_means=cfg.lr_means, lr_quats=cfg.lr_quats, lr_scales=cfg.lr_scales,
                        lr_opacity=cfg.lr_opacity, lr_sh_dc=cfg.lr_sh_dc,
                        lr_sh_rest_factor=cfg.lr_sh_rest_factor)  # fmt: skip
    trainer = GaussianTrainer(model, extent, train)
    gen = torch.Generator().manual_seed(cfg.seed)
    for step in range(cfg.iterations):
        k = int(torch.randint(len(cameras), (1,), generator=gen))
        photo = photos[k].to(model.dtype)
        out = rasterize(trainer.model(), cameras[k], config=cfg.raster)
        loss = photometric_loss(out.color, photo, cfg.lambda_dssim)
        trainer.opt.zero_grad(set_to_none=True)
        loss.backward()
        trainer.sh_grad_scale()
        trainer.opt.step()
        if progress is not None and step % 25 == 0:
            progress(step / cfg.iterations)
    return trainer.model().detach()
