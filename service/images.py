"""Images: uploads decoded and checked before anything is stored or queued; change masks drawn over
photos for people to look at (the demo report, the dashboard)."""

from __future__ import annotations

import hashlib
import io
import re
import warnings
from dataclasses import dataclass
from pathlib import PurePosixPath, PureWindowsPath

import numpy as np
from PIL import Image

ACCEPTED_FORMATS = {"JPEG": ".jpg", "PNG": ".png", "WEBP": ".webp"}
SAFE_NAME = re.compile(r"[^A-Za-z0-9._-]+")
MAX_NAME = 100
ADDITION_RGB = (40, 200, 60)
"""Tint of the pixels detection labelled as added (green)."""
REMOVAL_RGB = (230, 40, 40)
"""Tint of the pixels detection labelled as removed (red)."""
OVERLAY_ALPHA = 0.55
"""Weight of the tint over the photo in a masked pixel."""
MASK_ON = 127
"""A mask pixel (PNG 0/255) above this counts as set."""


class UploadError(ValueError):
    """An uploaded file is not acceptable; the message names the file and says why."""

    def __init__(self, message: str, type_: str = "invalid-image") -> None:
        super().__init__(message)
        self.type = type_


@dataclass(frozen=True)
class CheckedImage:
    name: str
    """Safe view name: the client's base name with unsafe characters replaced, made unique."""
    client_name: str
    data: bytes
    sha256: str
    width: int
    height: int
    format: str

    @property
    def suffix(self) -> str:
        return ACCEPTED_FORMATS[self.format]


def safe_name(client_name: str, taken: set[str], index: int) -> str:
    """A file name that is safe as a path component and a URL segment, unique within `taken`."""
    base = PureWindowsPath(PurePosixPath(client_name or "").name).name
    stem = SAFE_NAME.sub("_", base.rsplit(".", 1)[0] if "." in base else base).strip("._-")[:MAX_NAME]
    stem = stem or f"image_{index:03d}"
    name, n = stem, 1
    while name in taken:
        n += 1
        name = f"{stem}_{n}"
    return name


def check_image(client_name: str, data: bytes, max_pixels: int, taken: set[str], index: int) -> CheckedImage:
    """Decode and validate one upload (format by content, size before decoding, full decode)."""
    shown = client_name or f"file #{index + 1}"
    if not data:
        raise UploadError(f"{shown}: the file is empty")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as probe:
                fmt = probe.format or ""
                width, height = probe.size
                if fmt not in ACCEPTED_FORMATS:
                    raise UploadError(
                        f"{shown}: {fmt or 'unknown'} images are not accepted; send JPEG, PNG or WebP",
                        "unsupported-media-type",
                    )
                if width * height > max_pixels:
                    raise UploadError(
                        f"{shown}: {width}x{height} is more than the {max_pixels} pixels allowed; resize it",
                        "image-too-large",
                    )
                probe.load()
    except UploadError:
        raise
    except (Image.DecompressionBombWarning, Image.DecompressionBombError) as exc:
        raise UploadError(f"{shown}: refused as a decompression bomb ({exc})", "image-too-large") from exc
    except Exception as exc:  # PIL raises many types for corrupt data
        raise UploadError(f"{shown}: not a readable image ({exc}); re-export or re-send it") from exc
    name = safe_name(client_name, taken, index)
    taken.add(name)
    return CheckedImage(name, client_name, data, hashlib.sha256(data).hexdigest(), width, height, fmt)


def content_hash(parts: list[str]) -> str:
    """One hash over the hashes (and metadata) of an upload, for idempotency checks."""
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def overlay(
    photo: np.ndarray,  # [H, W, 3] uint8
    addition: np.ndarray,  # [H, W] 0/255
    removal: np.ndarray,  # [H, W] 0/255
    alpha: float = OVERLAY_ALPHA,
) -> Image.Image:
    """The photo with the addition pixels tinted ADDITION_RGB and the removal pixels REMOVAL_RGB."""
    assert photo.shape[:2] == addition.shape[:2] == removal.shape[:2], (photo.shape, addition.shape)
    out = photo[..., :3].astype(np.float32)
    for mask, rgb in ((addition, ADDITION_RGB), (removal, REMOVAL_RGB)):
        on = mask > MASK_ON
        out[on] = (1 - alpha) * out[on] + alpha * np.array(rgb, dtype=np.float32)
    return Image.fromarray(out.clip(0, 255).astype(np.uint8))
