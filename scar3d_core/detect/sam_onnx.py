"""EfficientSAM through user-supplied ONNX files, run with onnxruntime: feature encoder and segmenter.

EfficientSAM's weights cannot be downloaded at run time; the user exports (or downloads) the two
ONNX files of the common EfficientSAM export (yformer/EfficientSAM `export_to_onnx.py`, also used
by labelme) and passes their paths. onnxruntime is imported only when a model is opened
(`pip install onnxruntime`, or `onnxruntime-gpu` for CUDA).

Encoder file (first input, first output):
    input   [1, 3, 1024, 1024] float32 (dims may be dynamic)
    output  [1, 256, 64, 64] float32, the image embedding after the neck
The RGB image [H, W, 3] in [0, 1] is resized to 1024x1024 (bilinear, half-pixel centres, aspect
not kept). It is then normalised with the ImageNet mean and std unless the model does that itself:
the common export's graph (input `batched_images` [batch, 3, height, width]) normalises
in-graph, so feeding it a normalised image would normalise twice. `preprocess_in_model=None`
(auto) assumes in-graph normalisation when the input's height and width are both dynamic and
external normalisation when they are fixed at 1024; pass True or False to say which.

Decoder file, matched by name when the model has these names, else by position in this order:
    inputs  image_embeddings      [B, 256, 64, 64] float32
            batched_point_coords  [B, Q, N, 2] float32, (x, y) pixels in the ORIGINAL image
            batched_point_labels  [B, Q, N] float32, 1 = positive, -1 = padding
            orig_im_size          [2] int64 (h, w), optional
    outputs output_masks          [B, Q, K, h, w] mask logits (h, w = orig_im_size when given)
            iou_predictions       [B, Q, K] predicted IoU
    (further outputs, e.g. the export's low-resolution masks, are ignored).
Each point is prompted on its own. Points are batched along Q when Q is dynamic (one embedding),
else along B when B is dynamic (the embedding repeated), else decoded one per run. A fixed N > 1
is filled with padding points (label -1, EfficientSAM's prompt encoder ignores them). Every one of
the K candidates becomes a `Segment(mask=logits > 0, score=iou, stability=IoU(logits > +1,
logits > -1))`; masks at another size than the image are resized (nearest) to it first.
"""

from __future__ import annotations

import importlib
import logging
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from scar3d_core.detect.interfaces import Segment
from scar3d_core.errors import BackendUnavailableError, Scar3dError

log = logging.getLogger(__name__)

SAM_INPUT_SIZE = 1024  # EfficientSAM's ViT sees a square 1024x1024 image (aspect not kept)
EMBED_DIM = 256  # channels of the image embedding after the encoder's neck
EMBED_SIZE = 64  # side of the embedding grid: 1024 px / 16 px patches
IMAGENET_MEAN = (0.485, 0.456, 0.406)  # EfficientSAM's pixel mean, RGB in [0, 1]
IMAGENET_STD = (0.229, 0.224, 0.225)  # EfficientSAM's pixel std, RGB in [0, 1]
MASK_LOGIT_THRESHOLD = 0.0  # a pixel belongs to the mask where its logit exceeds this
STABILITY_OFFSET = 1.0  # stability = IoU of the masks thresholded at +offset and -offset (SAM's score)
POSITIVE_LABEL = 1.0  # label of a foreground point prompt
PAD_LABEL = -1.0  # label of a padding point, ignored by EfficientSAM's prompt encoder
PAD_COORD = -1.0  # coordinate of a padding point (the value EfficientSAM pads with)
DEFAULT_PROVIDERS = ("CUDAExecutionProvider", "CPUExecutionProvider")  # used in this order if available

# Decoder tensor names of the common EfficientSAM ONNX export.
EMBEDDINGS_INPUT = "image_embeddings"
COORDS_INPUT = "batched_point_coords"
LABELS_INPUT = "batched_point_labels"
SIZE_INPUT = "orig_im_size"
MASKS_OUTPUT = "output_masks"
IOU_OUTPUT = "iou_predictions"

# numpy dtypes of the onnxruntime element types the decoder's prompt inputs may use.
ORT_NUMPY_TYPES: dict[str, type[np.generic]] = {
    "tensor(float)": np.float32,
    "tensor(double)": np.float64,
    "tensor(float16)": np.float16,
    "tensor(int64)": np.int64,
    "tensor(int32)": np.int32,
}
FLOAT_TYPE = "tensor(float)"

ENCODER_SIGNATURE = (
    f"input [1, 3, {SAM_INPUT_SIZE}, {SAM_INPUT_SIZE}] float32 (dims may be dynamic), "
    f"output [1, {EMBED_DIM}, {EMBED_SIZE}, {EMBED_SIZE}] float32"
)
DECODER_SIGNATURE = (
    f"inputs {EMBEDDINGS_INPUT} [B, {EMBED_DIM}, {EMBED_SIZE}, {EMBED_SIZE}] float32, "
    f"{COORDS_INPUT} [B, Q, N, 2], {LABELS_INPUT} [B, Q, N], optional {SIZE_INPUT} [2] int64; "
    f"outputs {MASKS_OUTPUT} [B, Q, K, H, W], {IOU_OUTPUT} [B, Q, K]"
)
EXPORT_HINT = "export it with EfficientSAM's export_to_onnx.py (yformer/EfficientSAM)"

Dim = int | str | None  # an onnxruntime shape entry: a size, a symbolic name or unknown
BatchAxis = Literal["queries", "batch", "none"]


class OnnxModelError(Scar3dError):
    """An ONNX model file is missing, unreadable, or not the EfficientSAM model expected."""


def import_onnxruntime(what: str = "the EfficientSAM ONNX models") -> ModuleType:
    """The onnxruntime module, imported on first use so that scar3d installs without it (`what`
    needs it: named in the error when it is missing)."""
    try:
        return importlib.import_module("onnxruntime")
    except ImportError as exc:
        raise BackendUnavailableError(
            f"{what} need onnxruntime, which is not installed: "
            "pip install onnxruntime (or onnxruntime-gpu for CUDA)"
        ) from exc


def _is_dynamic(dim: Dim) -> bool:
    """Whether a shape entry is symbolic or unknown rather than a fixed size."""
    return not isinstance(dim, int)


def _fits(dim: Dim, size: int) -> bool:
    """Whether a shape entry accepts `size` (it is dynamic or equal to it)."""
    return _is_dynamic(dim) or dim == size


def _shape_fits(shape: list[Dim] | None, expected: tuple[int | None, ...]) -> bool:
    """Whether a model shape has the expected rank and sizes (None in `expected`: any size)."""
    if shape is None or len(shape) != len(expected):
        return False
    return all(want is None or _fits(dim, want) for dim, want in zip(shape, expected, strict=True))


def _describe(arg: Any) -> str:
    """'name [d0, d1, ...] type' of an onnxruntime NodeArg, for error messages."""
    dims = ", ".join("?" if d is None else str(d) for d in (arg.shape or []))
    return f"{arg.name} [{dims}] {arg.type}"


def _resolve_providers(ort: ModuleType, providers: list[str] | None) -> list[str]:
    """The execution providers to use: the given ones, else CUDA (if built in) and CPU."""
    if providers:
        return list(providers)
    available = set(ort.get_available_providers())
    return [p for p in DEFAULT_PROVIDERS if p in available] or list(ort.get_available_providers())


def _open_session(ort: ModuleType, path: Path, role: str, signature: str, providers: list[str] | None) -> Any:
    """An onnxruntime InferenceSession of `path`, with errors that say what was expected."""
    if not path.is_file():
        raise OnnxModelError(
            f"EfficientSAM {role} ONNX file not found: {path}. Pass the path of an existing {role} "
            f"file ({signature}); {EXPORT_HINT}"
        )
    try:
        return ort.InferenceSession(str(path), providers=_resolve_providers(ort, providers))
    except Exception as exc:  # onnxruntime raises its own pybind exception types
        raise OnnxModelError(
            f"{path} could not be loaded as an ONNX model ({type(exc).__name__}: {exc}). Pass an "
            f"EfficientSAM {role} ONNX file ({signature}); {EXPORT_HINT}"
        ) from exc


def _run(session: Any, path: Path, feed: dict[str, np.ndarray]) -> list[np.ndarray]:
    """All outputs of a session run; onnxruntime's failures become OnnxModelError."""
    try:
        return list(session.run(None, feed))
    except Exception as exc:
        shapes = ", ".join(f"{k} {list(v.shape)} {v.dtype}" for k, v in feed.items())
        raise OnnxModelError(
            f"{path} failed on inputs {shapes} ({type(exc).__name__}: {exc}). The file's signature "
            "does not fit what scar3d feeds it; see scar3d_core/detect/sam_onnx.py for the "
            f"supported layout, or {EXPORT_HINT}"
        ) from exc


def _check_image(image: Tensor) -> Tensor:
    """The image as a CPU float32 tensor [H, W, 3]; ValueError when it is not RGB."""
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an RGB image [H, W, 3], got shape {list(image.shape)}")
    return image.detach().to(device="cpu", dtype=torch.float32)


class EfficientSamOnnxEncoder:
    """The EfficientSAM image encoder from an ONNX file, as a `FeatureEncoder` (ALGORITHM.md 1)."""

    name: str = "efficientsam-onnx"

    def __init__(
        self,
        encoder_path: str | Path,
        providers: list[str] | None = None,
        *,
        preprocess_in_model: bool | None = None,
    ) -> None:
        """Open and check the encoder file.

        Args:
            encoder_path: the EfficientSAM image-encoder ONNX file.
            providers: onnxruntime execution providers; None: CUDA where available, then CPU.
            preprocess_in_model: whether the model normalises its input itself (the common
                export does); None decides from the input shape (see the module docstring).
        Raises:
            OnnxModelError: the file is missing, not ONNX, or has another signature.
            BackendUnavailableError: onnxruntime is not installed.
        """
        ort = import_onnxruntime()
        self.path = Path(encoder_path)
        self._session = _open_session(ort, self.path, "encoder", ENCODER_SIGNATURE, providers)
        inputs, outputs = self._session.get_inputs(), self._session.get_outputs()
        if not inputs or not outputs:
            raise self._signature_error("it has no input or no output")
        inp, out = inputs[0], outputs[0]
        if len(inputs) > 1:
            raise self._signature_error(f"it has {len(inputs)} inputs ({', '.join(map(_describe, inputs))})")
        if inp.type != FLOAT_TYPE or not _shape_fits(inp.shape, (1, 3, SAM_INPUT_SIZE, SAM_INPUT_SIZE)):
            raise self._signature_error(f"its input is {_describe(inp)}")
        if out.type != FLOAT_TYPE or (
            out.shape and not _shape_fits(out.shape, (1, EMBED_DIM, EMBED_SIZE, EMBED_SIZE))
        ):
            raise self._signature_error(f"its first output is {_describe(out)}")
        self._input_name, self._output_name = inp.name, out.name
        if preprocess_in_model is None:
            preprocess_in_model = _is_dynamic(inp.shape[2]) and _is_dynamic(inp.shape[3])
        self.preprocess_in_model = preprocess_in_model
        log.info(
            "event=sam_onnx_encoder_opened path=%s input=%s preprocess_in_model=%s providers=%s",
            self.path,
            inp.name,
            preprocess_in_model,
            ",".join(self._session.get_providers()),
        )

    def _signature_error(self, found: str) -> OnnxModelError:
        return OnnxModelError(
            f"{self.path} is not an EfficientSAM image encoder: {found}; expected {ENCODER_SIGNATURE}. "
            f"Pass the encoder file (not the decoder), or {EXPORT_HINT}"
        )

    def preprocess(self, image: Tensor) -> np.ndarray:
        """The model input of an image: resized to 1024x1024, normalised unless the model does it.

        Args:
            image: [H, W, 3] float in [0, 1], RGB.
        Returns:
            [1, 3, 1024, 1024] float32, contiguous.
        """
        x = _check_image(image).permute(2, 0, 1)[None]
        with torch.no_grad():
            x = F.interpolate(x, size=(SAM_INPUT_SIZE, SAM_INPUT_SIZE), mode="bilinear", align_corners=False)
            if not self.preprocess_in_model:
                mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
                std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
                x = (x - mean) / std
        return np.ascontiguousarray(x.numpy(), dtype=np.float32)

    def embed(self, image: Tensor) -> np.ndarray:
        """The encoder's raw embedding of an image, as the decoder takes it.

        Args:
            image: [H, W, 3] float in [0, 1], RGB.
        Returns:
            [1, 256, 64, 64] float32.
        """
        out = _run(self._session, self.path, {self._input_name: self.preprocess(image)})[0]
        expected = (1, EMBED_DIM, EMBED_SIZE, EMBED_SIZE)
        if tuple(out.shape) != expected:
            raise self._signature_error(f"it returned an output of shape {list(out.shape)}")
        return np.asarray(out, dtype=np.float32)

    def encode(self, image: Tensor) -> Tensor:
        """EfficientSAM features of an RGB image.

        Args:
            image: [H, W, 3] float32 in [0, 1].
        Returns:
            [64, 64, 256] float32 (HWC) covering the whole image (aspect not kept).
        """
        return torch.from_numpy(self.embed(image)[0]).permute(1, 2, 0).contiguous()


@dataclass(frozen=True)
class _DecoderSignature:
    """How to feed a decoder file and read its outputs."""

    embeddings: str  # input names
    coords: str
    labels: str
    size: str | None
    coords_dtype: type[np.generic]
    labels_dtype: type[np.generic]
    size_dtype: type[np.generic]
    masks_index: int  # output positions
    iou_index: int
    batch_axis: BatchAxis  # where several point prompts go in one run
    points_per_prompt: int  # N: one real point, the rest padding


def _numpy_type(arg: Any, path: Path) -> type[np.generic]:
    if arg.type not in ORT_NUMPY_TYPES:
        raise OnnxModelError(
            f"{path}: decoder input {_describe(arg)} has an unsupported element type; expected one of "
            f"{', '.join(ORT_NUMPY_TYPES)}. {DECODER_SIGNATURE}"
        )
    return ORT_NUMPY_TYPES[arg.type]


def _read_decoder_signature(session: Any, path: Path) -> _DecoderSignature:
    """Match the decoder's inputs and outputs to EfficientSAM's and check their shapes."""
    inputs, outputs = session.get_inputs(), session.get_outputs()
    found = (
        f"it has inputs {', '.join(map(_describe, inputs))} and outputs {', '.join(map(_describe, outputs))}"
    )

    def wrong(why: str) -> OnnxModelError:
        return OnnxModelError(
            f"{path} is not an EfficientSAM decoder: {why} ({found}); expected {DECODER_SIGNATURE}. "
            f"Pass the decoder file (not the encoder), or {EXPORT_HINT}"
        )

    by_name = {arg.name: arg for arg in inputs}
    required = (EMBEDDINGS_INPUT, COORDS_INPUT, LABELS_INPUT)
    if all(name in by_name for name in required):
        extra = [n for n in by_name if n not in (*required, SIZE_INPUT)]
        if extra:
            raise wrong(f"it has inputs scar3d cannot feed: {', '.join(extra)}")
        emb, coords, labels = (by_name[n] for n in required)
        size = by_name.get(SIZE_INPUT)
    elif len(inputs) in (len(required), len(required) + 1):
        log.warning("event=sam_onnx_decoder_inputs_by_position path=%s", path)
        emb, coords, labels = inputs[: len(required)]
        size = inputs[len(required)] if len(inputs) > len(required) else None
    else:
        raise wrong(f"{len(inputs)} inputs, none named like EfficientSAM's")

    if emb.type != FLOAT_TYPE or not _shape_fits(emb.shape, (None, EMBED_DIM, EMBED_SIZE, EMBED_SIZE)):
        raise wrong(f"the embedding input is {_describe(emb)}")
    if not _shape_fits(coords.shape, (None, None, None, 2)):
        raise wrong(f"the point input is {_describe(coords)}")
    if not _shape_fits(labels.shape, (None, None, None)):
        raise wrong(f"the label input is {_describe(labels)}")
    if size is not None and not _shape_fits(size.shape, (2,)):
        raise wrong(f"the image-size input is {_describe(size)}")

    out_names = [arg.name for arg in outputs]
    if MASKS_OUTPUT in out_names and IOU_OUTPUT in out_names:
        masks_index, iou_index = out_names.index(MASKS_OUTPUT), out_names.index(IOU_OUTPUT)
    elif len(outputs) >= 2:
        log.warning("event=sam_onnx_decoder_outputs_by_position path=%s", path)
        masks_index, iou_index = 0, 1
    else:
        raise wrong("it has fewer than two outputs")
    masks_rank, iou_rank = 5, 3  # [B, Q, K, H, W] and [B, Q, K]
    if outputs[masks_index].shape and len(outputs[masks_index].shape) != masks_rank:
        raise wrong(f"the mask output is {_describe(outputs[masks_index])}")
    if outputs[iou_index].shape and len(outputs[iou_index].shape) != iou_rank:
        raise wrong(f"the IoU output is {_describe(outputs[iou_index])}")

    b, q, n = coords.shape[:3]
    batch_axis: BatchAxis
    if _is_dynamic(q) and _fits(b, 1) and _fits(emb.shape[0], 1):
        batch_axis = "queries"
    elif _is_dynamic(b) and _is_dynamic(emb.shape[0]) and _fits(q, 1):
        batch_axis = "batch"
    elif _fits(b, 1) and _fits(q, 1):
        batch_axis = "none"
    else:
        raise wrong(
            f"the point input {_describe(coords)} takes neither one prompt nor a dynamic batch of them"
        )
    points_per_prompt = n if isinstance(n, int) else 1
    if points_per_prompt < 1:
        raise wrong(f"the point input {_describe(coords)} holds no point")
    return _DecoderSignature(
        embeddings=emb.name,
        coords=coords.name,
        labels=labels.name,
        size=size.name if size is not None else None,
        coords_dtype=_numpy_type(coords, path),
        labels_dtype=_numpy_type(labels, path),
        size_dtype=_numpy_type(size, path) if size is not None else np.int64,
        masks_index=masks_index,
        iou_index=iou_index,
        batch_axis=batch_axis,
        points_per_prompt=points_per_prompt,
    )


def mask_stability(logits: Tensor) -> Tensor:
    """SAM's stability score: IoU of the masks at logit +1 and -1 (0 where both are empty).

    Args:
        logits: [..., H, W] mask logits.
    Returns:
        [...] float32 in [0, 1].
    """
    # The +1 mask lies inside the -1 mask: their intersection is the first, their union the second.
    inner = (logits > MASK_LOGIT_THRESHOLD + STABILITY_OFFSET).sum(dim=(-2, -1))
    outer = (logits > MASK_LOGIT_THRESHOLD - STABILITY_OFFSET).sum(dim=(-2, -1))
    return torch.where(
        outer > 0, inner / outer.clamp_min(1), torch.zeros_like(inner, dtype=torch.float32)
    ).float()


class EfficientSamOnnxSegmenter:
    """Point-prompted EfficientSAM from encoder and decoder ONNX files, as a `Segmenter` (ALGORITHM.md 5)."""

    name: str = "efficientsam-onnx"

    def __init__(
        self,
        encoder_path: str | Path,
        decoder_path: str | Path,
        providers: list[str] | None = None,
        points_per_batch: int = 16,
        *,
        preprocess_in_model: bool | None = None,
    ) -> None:
        """Open and check both files.

        Args:
            encoder_path: the EfficientSAM image-encoder ONNX file.
            decoder_path: the EfficientSAM prompt/mask-decoder ONNX file (module docstring).
            providers: onnxruntime execution providers; None: CUDA where available, then CPU.
            points_per_batch: most point prompts decoded in one run (when the decoder batches).
            preprocess_in_model: passed to `EfficientSamOnnxEncoder`.
        Raises:
            OnnxModelError: a file is missing, not ONNX, or has another signature.
            BackendUnavailableError: onnxruntime is not installed.
        """
        if points_per_batch < 1:
            raise ValueError(f"points_per_batch must be at least 1, got {points_per_batch}")
        self.encoder = EfficientSamOnnxEncoder(
            encoder_path, providers, preprocess_in_model=preprocess_in_model
        )
        ort = import_onnxruntime()
        self.path = Path(decoder_path)
        self._session = _open_session(ort, self.path, "decoder", DECODER_SIGNATURE, providers)
        self._signature = _read_decoder_signature(self._session, self.path)
        self.points_per_batch = points_per_batch if self._signature.batch_axis != "none" else 1
        self._cached_image: Tensor | None = None
        self._cached_embedding: np.ndarray | None = None
        log.info(
            "event=sam_onnx_decoder_opened path=%s batch_axis=%s points_per_prompt=%d points_per_batch=%d",
            self.path,
            self._signature.batch_axis,
            self._signature.points_per_prompt,
            self.points_per_batch,
        )

    def _embedding(self, image: Tensor) -> np.ndarray:
        """The encoder's embedding [1, 256, 64, 64] of image [H, W, 3], reused for the last image."""
        cached = self._cached_image
        if cached is not None and cached.shape == image.shape and torch.equal(cached, image):
            assert self._cached_embedding is not None
            return self._cached_embedding
        embedding = self.encoder.embed(image)
        self._cached_image, self._cached_embedding = image.clone(), embedding
        return embedding

    def _decode(
        self, embedding: np.ndarray, points: np.ndarray, size: tuple[int, int]
    ) -> tuple[Tensor, Tensor]:
        """Decoder outputs for points prompted one each.

        Args:
            embedding: [1, 256, 64, 64] float32.
            points: [p, 2] (x, y) pixels of the original image.
            size: (H, W) of the original image.
        Returns:
            logits [p, K, h, w] float32 and predicted IoU [p, K] float32.
        """
        sig = self._signature
        p = points.shape[0]
        coords = np.full((p, sig.points_per_prompt, 2), PAD_COORD, dtype=sig.coords_dtype)
        coords[:, 0] = points
        labels = np.full((p, sig.points_per_prompt), PAD_LABEL, dtype=sig.labels_dtype)
        labels[:, 0] = POSITIVE_LABEL
        if sig.batch_axis == "batch":  # [p, 1, N, ...], one embedding per prompt
            coords, labels = coords[:, None], labels[:, None]
            embedding = np.ascontiguousarray(np.repeat(embedding, p, axis=0))
        else:  # [1, p, N, ...] (p = 1 when the decoder does not batch)
            coords, labels = coords[None], labels[None]
        feed = {sig.embeddings: embedding, sig.coords: coords, sig.labels: labels}
        if sig.size is not None:
            feed[sig.size] = np.array(size, dtype=sig.size_dtype)
        outputs = _run(self._session, self.path, feed)
        masks, iou = outputs[sig.masks_index], outputs[sig.iou_index]
        if (
            masks.ndim != 5
            or iou.ndim != 3
            or masks.shape[:3] != iou.shape
            or iou.shape[0] * iou.shape[1] != p
        ):
            raise OnnxModelError(
                f"{self.path} returned masks of shape {list(masks.shape)} and IoU of shape {list(iou.shape)} "
                f"for {p} prompts; expected {MASKS_OUTPUT} [B, Q, K, H, W] and {IOU_OUTPUT} [B, Q, K] "
                f"with B * Q = {p}. {EXPORT_HINT}"
            )
        logits = torch.from_numpy(np.asarray(masks, dtype=np.float32)).reshape(p, -1, *masks.shape[-2:])
        scores = torch.from_numpy(np.asarray(iou, dtype=np.float32)).reshape(p, -1)
        return logits, scores

    def segment(self, image: Tensor, points: Tensor) -> list[Segment]:
        """Every candidate mask of every positive point prompt, each point prompted on its own.

        Args:
            image: [H, W, 3] float32 in [0, 1].
            points: [P, 2] float (x, y) pixel coordinates (pixel centres at +0.5), passed to the
                decoder as they are.
        Returns:
            P * K segments, point by point, the K candidates of a point in the decoder's order;
            masks [H, W] bool.
        """
        image = _check_image(image)
        pts = torch.as_tensor(points, dtype=torch.float32).detach().cpu()
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"expected points [P, 2] (x, y), got shape {list(pts.shape)}")
        if pts.shape[0] == 0:
            return []
        height, width = image.shape[:2]
        embedding = self._embedding(image)
        segments: list[Segment] = []
        for start in range(0, pts.shape[0], self.points_per_batch):
            chunk = pts[start : start + self.points_per_batch].numpy()
            logits, scores = self._decode(embedding, chunk, (height, width))
            if logits.shape[-2:] != (height, width):
                logits = F.interpolate(logits, size=(height, width), mode="nearest-exact")
            masks = logits > MASK_LOGIT_THRESHOLD
            stability = mask_stability(logits)
            for i in range(logits.shape[0]):
                for k in range(logits.shape[1]):
                    segments.append(
                        Segment(
                            mask=masks[i, k].clone(),
                            score=float(scores[i, k]),
                            stability=float(stability[i, k]),
                        )
                    )
        return segments
