"""LPIPS through a user-supplied ONNX file, run with onnxruntime on the CPU.

LPIPS (Zhang et al. 2018) compares deep features of a pretrained network (AlexNet or VGG with
learned per-channel weights). Those weights cannot be downloaded at run time; the user exports the
network to ONNX (e.g. the `lpips` package's `LPIPS(net="alex")` with `torch.onnx.export`, inputs
in [-1, 1]) and passes the file (`UpdateEvalConfig.lpips_model`, `scar3d eval --update
--lpips-model FILE`). onnxruntime is imported only when a model is opened (`pip install
onnxruntime`).

Expected signature, that of the common LPIPS ONNX exports:
    inputs  two, float32 [1, 3, H, W], RGB in [-1, 1] (image * 2 - 1); the first and the second
            input in the model's order, whatever their names; H and W fixed or dynamic
    output  one, the distance: any shape with exactly one element (e.g. [1, 1, 1, 1])
Where the model fixes H or W, both images are resized to that size (bilinear, half-pixel centres,
aspect not kept); dynamic dims take the images as they are.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from scar3d_core.detect.sam_onnx import import_onnxruntime
from scar3d_core.errors import Scar3dError

log = logging.getLogger(__name__)

PROVIDERS = ("CPUExecutionProvider",)  # the evaluation's other scores run on the CPU too
INPUT_SCALE = 2.0  # image * INPUT_SCALE + INPUT_OFFSET maps [0, 1] to the [-1, 1] LPIPS was trained on
INPUT_OFFSET = -1.0
INPUT_COUNT = 2  # the two images compared
INPUT_TYPE = "tensor(float)"
OUTPUT_TYPES = ("tensor(float)", "tensor(double)", "tensor(float16)")

SIGNATURE = (
    "two float32 inputs [1, 3, H, W] in [-1, 1] (image * 2 - 1; H and W fixed or dynamic) and one "
    "output holding the distance (exactly one element, e.g. [1, 1, 1, 1])"
)
EXPORT_HINT = (
    'export an LPIPS network with torch.onnx.export (e.g. the lpips package\'s LPIPS(net="alex") '
    "called on two [1, 3, H, W] tensors in [-1, 1])"
)

Dim = int | str | None  # an onnxruntime shape entry: a size, a symbolic name or unknown


class LpipsModelError(Scar3dError, ValueError):
    """An LPIPS ONNX file is missing, unreadable, or does not have the signature expected."""


def _describe(arg: Any) -> str:
    """'name [d0, d1, ...] type' of an onnxruntime NodeArg, for error messages."""
    dims = ", ".join("?" if d is None else str(d) for d in (arg.shape or []))
    return f"{arg.name} [{dims}] {arg.type}"


def _fits(dim: Dim, size: int) -> bool:
    """Whether a shape entry accepts `size` (it is symbolic, unknown or equal to it)."""
    return not isinstance(dim, int) or dim == size


class LpipsOnnx:
    """The LPIPS distance of two images, from an ONNX file (signature: module docstring)."""

    def __init__(self, path: str | Path) -> None:
        """Open and check the file.

        Args:
            path: the LPIPS ONNX file.
        Raises:
            LpipsModelError: the file is missing, not ONNX, or has another signature.
            BackendUnavailableError: onnxruntime is not installed.
        """
        ort = import_onnxruntime("LPIPS ONNX models")
        self.path = Path(path)
        if not self.path.is_file():
            raise LpipsModelError(
                f"LPIPS ONNX file not found: {self.path}. Pass the path of an existing ONNX file with "
                f"{SIGNATURE}; {EXPORT_HINT}"
            )
        try:
            self._session = ort.InferenceSession(str(self.path), providers=list(PROVIDERS))
        except Exception as exc:  # onnxruntime raises its own pybind exception types
            raise LpipsModelError(
                f"{self.path} could not be loaded as an ONNX model ({type(exc).__name__}: {exc}). Pass "
                f"an LPIPS ONNX file with {SIGNATURE}; {EXPORT_HINT}"
            ) from exc
        inputs, outputs = self._session.get_inputs(), self._session.get_outputs()
        found = (
            f"it has inputs {', '.join(map(_describe, inputs)) or 'none'} and outputs "
            f"{', '.join(map(_describe, outputs)) or 'none'}"
        )
        if len(inputs) != INPUT_COUNT:
            raise self._signature_error(f"{len(inputs)} inputs instead of {INPUT_COUNT}", found)
        if len(outputs) != 1:
            raise self._signature_error(f"{len(outputs)} outputs instead of one", found)
        for inp in inputs:
            shape = inp.shape
            if inp.type != INPUT_TYPE or shape is None or len(shape) != 4:
                raise self._signature_error(f"input {_describe(inp)} is not float32 [1, 3, H, W]", found)
            if not (_fits(shape[0], 1) and _fits(shape[1], 3)):
                raise self._signature_error(f"input {_describe(inp)} is not float32 [1, 3, H, W]", found)
        out = outputs[0]
        fixed_out = out.shape is not None and all(isinstance(d, int) for d in out.shape)
        if out.type not in OUTPUT_TYPES or (fixed_out and math.prod(out.shape) != 1):
            raise self._signature_error(f"output {_describe(out)} is not one floating-point value", found)
        # (height, width) the model takes, None where that dim is dynamic.
        self.size: tuple[int | None, int | None] = (
            self._fixed_dim(inputs, 2, found),
            self._fixed_dim(inputs, 3, found),
        )
        self._input_names = tuple(inp.name for inp in inputs)
        log.info(
            "event=lpips_onnx_opened path=%s inputs=%s size=%s",
            self.path,
            ",".join(self._input_names),
            "x".join("?" if d is None else str(d) for d in self.size),
        )

    def _signature_error(self, why: str, found: str) -> LpipsModelError:
        return LpipsModelError(
            f"{self.path} is not an LPIPS model: {why} ({found}); expected {SIGNATURE}. Pass an LPIPS "
            f"ONNX file, or {EXPORT_HINT}"
        )

    def _fixed_dim(self, inputs: list[Any], axis: int, found: str) -> int | None:
        """The size both inputs fix along `axis`, None where neither fixes it."""
        sizes = {inp.shape[axis] for inp in inputs if isinstance(inp.shape[axis], int)}
        if len(sizes) > 1:
            raise self._signature_error("its two inputs fix different image sizes", found)
        return sizes.pop() if sizes else None

    def preprocess(self, image: Tensor) -> np.ndarray:
        """The model input of an image: resized where the model fixes the size, mapped to [-1, 1].

        Args:
            image: [H, W, 3] float RGB in [0, 1].
        Returns:
            [1, 3, h, w] float32, contiguous; (h, w) the model's fixed size, else (H, W).
        """
        if image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"expected an RGB image [H, W, 3], got shape {list(image.shape)}")
        x = image.detach().to(device="cpu", dtype=torch.float32).permute(2, 0, 1)[None]
        fixed_h, fixed_w = self.size
        size = (x.shape[2] if fixed_h is None else fixed_h, x.shape[3] if fixed_w is None else fixed_w)
        with torch.no_grad():
            if size != tuple(x.shape[2:]):
                x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
            x = x * INPUT_SCALE + INPUT_OFFSET
        return np.ascontiguousarray(x.numpy(), dtype=np.float32)

    def distance(self, a: Tensor, b: Tensor) -> float:
        """The LPIPS distance of two images of the same size (0: alike).

        Args:
            a: [H, W, 3] float RGB in [0, 1], fed to the model's first input.
            b: [H, W, 3] float RGB in [0, 1], fed to its second input.
        Returns:
            the model's output value.
        """
        if a.shape != b.shape:
            raise ValueError(f"LPIPS compares images of one size, got {list(a.shape)} and {list(b.shape)}")
        feed = {name: self.preprocess(image) for name, image in zip(self._input_names, (a, b), strict=True)}
        try:
            out = np.asarray(self._session.run(None, feed)[0])
        except Exception as exc:  # onnxruntime raises its own pybind exception types
            shapes = ", ".join(f"{k} {list(v.shape)}" for k, v in feed.items())
            raise LpipsModelError(
                f"{self.path} failed on inputs {shapes} ({type(exc).__name__}: {exc}); expected {SIGNATURE}"
            ) from exc
        if out.size != 1:
            raise LpipsModelError(
                f"{self.path} returned an output of shape {list(out.shape)}, not one distance; "
                f"expected {SIGNATURE}"
            )
        return float(out.reshape(-1)[0])
