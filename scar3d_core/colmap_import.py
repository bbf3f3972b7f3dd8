"""The one place scar3d imports pycolmap.

Seen with pycolmap 4.2.1 and opencv-python-headless 5.1 in one process: when pycolmap is imported
before cv2, cv2's PNG encoder later aborts the whole process (`free(): invalid pointer` in
`deflateEnd`); importing cv2 first works. So if OpenCV is installed, it is imported here first.
Every module that needs pycolmap does `from scar3d_core.colmap_import import pycolmap`.
"""

from __future__ import annotations

import importlib.util

if importlib.util.find_spec("cv2") is not None:
    import cv2  # noqa: F401  (must be loaded before pycolmap; see the module docstring)

import pycolmap

__all__ = ["pycolmap"]
