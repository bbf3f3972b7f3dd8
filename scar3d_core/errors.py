"""Exceptions a user can cause; each message says what to do about it."""


class Scar3dError(Exception):
    """Base class of every error scar3d raises on purpose."""


class PlyFormatError(Scar3dError):
    """A file is not a readable 3D Gaussian Splatting PLY."""


class CameraError(Scar3dError):
    """Camera parameters are missing or inconsistent."""


class BackendUnavailableError(Scar3dError):
    """A requested compute backend (e.g. gsplat on CUDA) cannot be used here."""
