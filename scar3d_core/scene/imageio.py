"""Image files: float32 RGB in [0, 1] in the core, 8-bit PNG/JPEG on disk."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError
from torch import Tensor

from scar3d_core.errors import Scar3dError


class ImageFormatError(Scar3dError):
    """A file is not an image we can read."""


def save_image(path: str | os.PathLike[str], image: Tensor) -> Path:
    """Write an image [H, W, 3] (float in [0, 1]) or a mask/grey image [H, W] as 8-bit PNG/JPEG."""
    array = image.detach().cpu().float().clamp(0.0, 1.0).numpy()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.round(array * 255.0).astype(np.uint8)).save(out)
    return out


def encode_png(image: Tensor) -> bytes:
    """An image [H, W, 3] (float in [0, 1]) or a mask [H, W] as the bytes of an 8-bit PNG."""
    import io

    array = image.detach().cpu().float().clamp(0.0, 1.0).numpy()
    buffer = io.BytesIO()
    Image.fromarray(np.round(array * 255.0).astype(np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def load_image(path: str | os.PathLike[str]) -> Tensor:
    """Read an image file as float32 RGB [H, W, 3] in [0, 1].

    Raises:
        ImageFormatError: the file is missing, truncated or not an image.
    """
    try:
        with Image.open(path) as img:
            rgb = img.convert("RGB")
            rgb.load()
    except (OSError, UnidentifiedImageError) as exc:
        raise ImageFormatError(f"{path}: not a readable image ({exc}); upload PNG or JPEG files") from exc
    return torch.from_numpy(np.asarray(rgb, dtype=np.float32) / 255.0)


def depth_to_image(depth: Tensor, alpha: Tensor | None = None) -> Tensor:
    """Grey visualisation [H, W] of a depth map [H, W]: near is bright, empty pixels black."""
    valid = depth > 0 if alpha is None else (alpha > 0.5) & (depth > 0)
    if not bool(valid.any()):
        return torch.zeros_like(depth)
    lo, hi = depth[valid].min(), depth[valid].max()
    scaled = 1.0 - (depth - lo) / (hi - lo).clamp_min(1e-12)
    return torch.where(valid, 0.1 + 0.9 * scaled, torch.zeros_like(depth))
