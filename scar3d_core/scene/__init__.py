"""Cameras, the Gaussian model and their files."""

from scar3d_core.scene.camera import Camera, look_at, rigid_inverse
from scar3d_core.scene.gaussians import SH_C0, GaussianModel, num_sh_bases
from scar3d_core.scene.ply import read_ply, write_ply

__all__ = [
    "Camera",
    "GaussianModel",
    "SH_C0",
    "look_at",
    "num_sh_bases",
    "read_ply",
    "rigid_inverse",
    "write_ply",
]
