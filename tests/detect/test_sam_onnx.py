"""EfficientSAM ONNX encoder and segmenter, against tiny ONNX models built here with the same signatures.

The models are written with the `onnx` helper API (no torch export, no downloads): an encoder that
returns a strided sample of its input (so preprocessing can be checked pixel by pixel), and decoders
whose masks are the half of the image, left or right of the centre, that holds the prompt point.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import pytest
import torch
import torch.nn.functional as F
from onnx import TensorProto, helper, numpy_helper

from scar3d_core.detect.interfaces import FeatureEncoder, Segmenter
from scar3d_core.detect.sam_onnx import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    EfficientSamOnnxEncoder,
    EfficientSamOnnxSegmenter,
    OnnxModelError,
)
from scar3d_core.errors import BackendUnavailableError, Scar3dError

OPSET = 17
IR_VERSION = 8  # the oldest IR of opset 17: loads in any onnxruntime that runs opset 17
ROW0, COL0, STRIDE = 7, 3, 16  # the sampling encoder returns input[..., ROW0::STRIDE, COL0::STRIDE]
MASK_SCALES = (1.0, 0.5, 4.0)  # test decoder: candidate k's logits are MASK_SCALES[k] * signed x distance
IOU_BASE = (
    0.9,
    0.6,
    0.3,
)  # test decoder: candidate k's IoU is IOU_BASE[k] + IOU_EMBED_GAIN * embedding[c, 0, 0]
IOU_EMBED_GAIN = 0.01
IOU_EMBED_CHANNEL = 2  # c above: the blue channel, with the sampling encoder
H, W = 30, 40  # segmenter test image; the test decoders split it at x = W / 2
LOW_RES = (15, 20)  # mask size of the decoder without an image-size input (half of H, W)
COLOUR = (0.2, 0.5, 0.9)  # RGB of the constant test image


def _init(name: str, value: Any, dtype: Any = np.int64) -> onnx.TensorProto:
    return numpy_helper.from_array(np.asarray(value, dtype=dtype), name)


def _save(path: Path, nodes: list, inputs: list, outputs: list, inits: list) -> Path:
    graph = helper.make_graph(nodes, "test", inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], ir_version=IR_VERSION)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def sampling_encoder(path: Path, input_shape: list | None = None, out_channels: int = 256) -> Path:
    """Encoder [1, 3, 1024, 1024] -> [1, C, 64, 64], channel c = input channel c % 3 at the sampled pixels."""
    shape = input_shape or [1, 3, 1024, 1024]
    reps = -(-out_channels // 3)
    nodes = [
        helper.make_node("Slice", ["x", "starts", "ends", "axes", "steps"], ["sampled"]),
        helper.make_node("Tile", ["sampled", "reps"], ["tiled"]),
        helper.make_node("Slice", ["tiled", "c0", "c1", "c_axis"], ["emb"]),
    ]
    inits = [
        _init("starts", [ROW0, COL0]),
        _init("ends", [1024, 1024]),
        _init("axes", [2, 3]),
        _init("steps", [STRIDE, STRIDE]),
        _init("reps", [1, reps, 1, 1]),
        _init("c0", [0]),
        _init("c1", [out_channels]),
        _init("c_axis", [1]),
    ]
    inputs = [helper.make_tensor_value_info("x", TensorProto.FLOAT, shape)]
    outputs = [helper.make_tensor_value_info("emb", TensorProto.FLOAT, [1, out_channels, 64, 64])]
    return _save(path, nodes, inputs, outputs, inits)


# name: (coords dims [B, Q, N], embedding batch dim, with orig_im_size, iou output first, tensor names)
NAMES = ("image_embeddings", "batched_point_coords", "batched_point_labels", "orig_im_size")
OUT_NAMES = ("output_masks", "iou_predictions")
LAYOUTS: dict[str, dict[str, Any]] = {
    "batch_B1N": dict(coords=["B", 1, "N"], emb_batch="B"),  # [B, 1, N, 2], embedding repeated
    "queries_1Q1": dict(coords=[1, "Q", 1], emb_batch="batch"),  # yformer export_to_onnx.py
    "single_11N": dict(coords=[1, 1, "N"], emb_batch="batch"),  # labelme: one prompt per run
    "fixed_n_1Q3": dict(coords=[1, "Q", 3], emb_batch=1),  # padded with label -1 points
    "low_res_no_size": dict(coords=[1, "Q", 1], emb_batch=1, with_size=False, iou_first=True),
    "positional": dict(
        coords=["B", 1, "N"],
        emb_batch="B",
        names=("emb", "pts", "lbl", "hw"),
        out_names=("masks", "scores", "extra"),
    ),
}
RUNS_FOR_5_POINTS = {"single_11N": 5}  # decoder runs for 5 points, 2 per batch; 3 where batched


def half_plane_decoder(path: Path, layout: dict[str, Any], emb_channels: int = 256) -> Path:
    """Decoder whose K = 3 masks are the side of x = W / 2 holding the first point, times its label.

    logits[k] = MASK_SCALES[k] * label * (X - W / 2) * sign(x_point - W / 2) at pixel centres X,
    on the image grid (from orig_im_size) or, without that input, on a LOW_RES grid of the
    H x W image; iou[k] = IOU_BASE[k] + IOU_EMBED_GAIN * embedding[IOU_EMBED_CHANNEL, 0, 0].
    """
    b, q, n = layout["coords"]
    with_size = layout.get("with_size", True)
    emb_n, pts_n, lbl_n, size_n = layout.get("names", NAMES)
    masks_n, iou_n, *extra = layout.get("out_names", OUT_NAMES)
    nodes = [
        helper.make_node("Slice", [pts_n, "zero2", "one2", "axes23"], ["x_pt"]),  # [B, Q, 1, 1]
        helper.make_node("Unsqueeze", ["x_pt", "ax2"], ["x5"]),  # [B, Q, 1, 1, 1]
        helper.make_node("Slice", [lbl_n, "zero1", "one1", "ax2"], ["lab"]),  # [B, Q, 1]
        helper.make_node("Unsqueeze", ["lab", "axes34"], ["lab5"]),
        helper.make_node("Sub", ["grid", "centre"], ["dx"]),  # [h, w]
        helper.make_node("Sub", ["x5", "centre"], ["px"]),
        helper.make_node("Sign", ["px"], ["side"]),
        helper.make_node("Mul", ["dx", "side"], ["t1"]),  # [B, Q, 1, h, w]
        helper.make_node("Mul", ["t1", "lab5"], ["t2"]),
        helper.make_node("Mul", ["t2", "scales"], [masks_n]),  # [B, Q, 3, h, w]
        helper.make_node("Slice", [emb_n, "e0", "e1", "axes123"], ["em"]),  # [Be, 1, 1, 1]
        helper.make_node("Squeeze", ["em", "ax3"], ["em3"]),
        helper.make_node("Mul", ["em3", "gain"], ["em_s"]),
        helper.make_node("Mul", ["lab", "zero_f"], ["zq"]),  # zeros [B, Q, 1]
        helper.make_node("Add", ["base", "em_s"], ["iou0"]),
        helper.make_node("Add", ["iou0", "zq"], [iou_n]),  # [B, Q, 3]
    ]
    inits = [
        _init("zero2", [0, 0]),
        _init("one2", [1, 1]),
        _init("axes23", [2, 3]),
        _init("ax2", [2]),
        _init("ax3", [3]),
        _init("zero1", [0]),
        _init("one1", [1]),
        _init("axes34", [3, 4]),
        _init("e0", [IOU_EMBED_CHANNEL, 0, 0]),
        _init("e1", [IOU_EMBED_CHANNEL + 1, 1, 1]),
        _init("axes123", [1, 2, 3]),
        _init("scales", np.reshape(MASK_SCALES, (1, 1, 3, 1, 1)), np.float32),
        _init("base", np.reshape(IOU_BASE, (1, 1, 3)), np.float32),
        _init("gain", IOU_EMBED_GAIN, np.float32),
        _init("zero_f", 0.0, np.float32),
    ]
    if with_size:
        nodes[:0] = [
            helper.make_node("Slice", [size_n, "one1", "two1", "zero1"], ["w"]),
            helper.make_node("Cast", ["w"], ["wf"], to=TensorProto.FLOAT),
            helper.make_node("Div", ["wf", "two_f"], ["centre"]),
            helper.make_node("Squeeze", ["w", "zero1"], ["w0"]),
            helper.make_node("Range", ["zero_i", "w0", "one_i"], ["cols"]),
            helper.make_node("Cast", ["cols"], ["cols_f"], to=TensorProto.FLOAT),
            helper.make_node("Add", ["cols_f", "half"], ["xs"]),
            helper.make_node("Expand", ["xs", size_n], ["grid"]),
        ]
        inits += [
            _init("two1", [2]),
            _init("two_f", 2.0, np.float32),
            _init("zero_i", 0),
            _init("one_i", 1),
            _init("half", 0.5, np.float32),
        ]
    else:
        scale = W / LOW_RES[1]
        xs = (np.arange(LOW_RES[1]) + 0.5) * scale  # low-res pixel centres in image pixels
        inits += [
            _init("grid", np.broadcast_to(xs, LOW_RES), np.float32),
            _init("centre", [W / 2], np.float32),
        ]
    float_t = TensorProto.FLOAT
    inputs = [
        helper.make_tensor_value_info(emb_n, float_t, [layout["emb_batch"], emb_channels, 64, 64]),
        helper.make_tensor_value_info(pts_n, float_t, [b, q, n, 2]),
        helper.make_tensor_value_info(lbl_n, float_t, [b, q, n]),
    ]
    if with_size:
        inputs.append(helper.make_tensor_value_info(size_n, TensorProto.INT64, [2]))
    masks_out = helper.make_tensor_value_info(masks_n, float_t, [None, None, 3, None, None])
    iou_out = helper.make_tensor_value_info(iou_n, float_t, [None, None, 3])
    outputs = [iou_out, masks_out] if layout.get("iou_first") else [masks_out, iou_out]
    if extra:  # an output the segmenter must ignore, like the export's low-res masks
        nodes.append(helper.make_node("Identity", [masks_n], [extra[0]]))
        outputs.append(helper.make_tensor_value_info(extra[0], float_t, [None, None, 3, None, None]))
    return _save(path, nodes, inputs, outputs, inits)


def normalised(values: Any) -> torch.Tensor:
    """ImageNet normalisation of RGB values [..., 3], written out for the tests."""
    mean, std = torch.tensor([0.485, 0.456, 0.406]), torch.tensor([0.229, 0.224, 0.225])
    return (torch.as_tensor(values, dtype=torch.float32) - mean) / std


def constant_image(h: int = H, w: int = W) -> torch.Tensor:
    return torch.tensor(COLOUR).expand(h, w, 3).clone()


# Encoder


def test_constants_are_imagenet() -> None:
    assert IMAGENET_MEAN == (0.485, 0.456, 0.406)
    assert IMAGENET_STD == (0.229, 0.224, 0.225)


def test_encoder_output_shape_and_normalisation(tmp_path: Path) -> None:
    enc = EfficientSamOnnxEncoder(sampling_encoder(tmp_path / "enc.onnx"))
    assert isinstance(enc, FeatureEncoder) and enc.name == "efficientsam-onnx"
    assert enc.preprocess_in_model is False  # fixed 1024x1024 input: scar3d normalises
    feats = enc.encode(constant_image(17, 52))
    assert feats.shape == (64, 64, 256) and feats.dtype == torch.float32
    expected = normalised(COLOUR)  # RGB order, per-channel mean and std
    for c in (0, 1, 2, 3, 100, 255):  # channel c holds input channel c % 3
        torch.testing.assert_close(feats[..., c], expected[c % 3].expand(64, 64), rtol=0, atol=1e-5)


@pytest.mark.parametrize("size", [(30, 50), (40, 1300)])
def test_encoder_resize_is_bilinear_half_pixel_aspect_not_kept(tmp_path: Path, size: tuple[int, int]) -> None:
    """A linear ramp in x (red) and y (green) must come out as the ramp at the sampled centres."""
    h, w = size
    cols = torch.arange(w, dtype=torch.float32) / (w - 1)
    rows = torch.arange(h, dtype=torch.float32) / (h - 1)
    image = torch.zeros(h, w, 3)
    image[..., 0] = cols[None, :]
    image[..., 1] = rows[:, None]
    feats = EfficientSamOnnxEncoder(sampling_encoder(tmp_path / "enc.onnx")).encode(image)

    def ramp(n: int, first: int) -> torch.Tensor:
        # Output pixel j of 1024 reads input coordinate (j + 0.5) * n / 1024 - 0.5, clamped to the edge.
        j = torch.arange(first, 1024, STRIDE, dtype=torch.float64)
        return ((j + 0.5) * n / 1024 - 0.5).clamp(0, n - 1).float() / (n - 1)

    mean, std = IMAGENET_MEAN, IMAGENET_STD
    red = (ramp(w, COL0)[None, :].expand(64, 64) - mean[0]) / std[0]
    green = (ramp(h, ROW0)[:, None].expand(64, 64) - mean[1]) / std[1]
    torch.testing.assert_close(feats[..., 0], red, rtol=0, atol=1e-4)  # x runs along the second axis
    torch.testing.assert_close(feats[..., 1], green, rtol=0, atol=1e-4)


def test_encoder_matches_torch_reference_on_random_image(tmp_path: Path) -> None:
    image = torch.rand(45, 70, 3, generator=torch.Generator().manual_seed(0))
    feats = EfficientSamOnnxEncoder(sampling_encoder(tmp_path / "enc.onnx")).encode(image)
    x = F.interpolate(image.permute(2, 0, 1)[None], size=(1024, 1024), mode="bilinear", align_corners=False)
    x = (x[0].permute(1, 2, 0) - torch.tensor([0.485, 0.456, 0.406])) / torch.tensor([0.229, 0.224, 0.225])
    ref = x[ROW0::STRIDE, COL0::STRIDE]  # [64, 64, 3]
    torch.testing.assert_close(feats[..., :3], ref, rtol=0, atol=1e-5)
    torch.testing.assert_close(feats[..., 3:6], ref, rtol=0, atol=1e-5)


def test_encoder_leaves_normalisation_to_a_dynamic_size_model(tmp_path: Path) -> None:
    """The common export (input [batch, 3, height, width]) normalises in its graph: feed [0, 1]."""
    path = sampling_encoder(tmp_path / "enc.onnx", input_shape=["batch", 3, "height", "width"])
    auto = EfficientSamOnnxEncoder(path)
    assert auto.preprocess_in_model is True
    torch.testing.assert_close(auto.encode(constant_image())[..., 2], torch.full((64, 64), COLOUR[2]))
    forced = EfficientSamOnnxEncoder(path, preprocess_in_model=False)
    torch.testing.assert_close(
        forced.encode(constant_image())[..., 2], normalised(COLOUR)[2].expand(64, 64), rtol=0, atol=1e-5
    )


# Errors


def test_error_types() -> None:
    assert issubclass(OnnxModelError, Scar3dError)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(OnnxModelError, match="not found"):
        EfficientSamOnnxEncoder(tmp_path / "nope.onnx")
    with pytest.raises(OnnxModelError, match="decoder ONNX file not found"):
        EfficientSamOnnxSegmenter(sampling_encoder(tmp_path / "enc.onnx"), tmp_path / "nope.onnx")


def test_not_an_onnx_file(tmp_path: Path) -> None:
    path = tmp_path / "weights.onnx"
    path.write_bytes(b"PK\x03\x04 this is a zip of torch weights, not an ONNX graph")
    with pytest.raises(OnnxModelError, match="could not be loaded as an ONNX model") as err:
        EfficientSamOnnxEncoder(path)
    assert "export_to_onnx.py" in str(err.value)  # says what to do


def test_encoder_with_wrong_output(tmp_path: Path) -> None:
    path = sampling_encoder(tmp_path / "enc.onnx", out_channels=128)
    with pytest.raises(OnnxModelError, match=r"first output is emb \[1, 128, 64, 64\]") as err:
        EfficientSamOnnxEncoder(path)
    assert "expected input [1, 3, 1024, 1024] float32" in str(err.value)


def test_encoder_with_wrong_input(tmp_path: Path) -> None:
    path = sampling_encoder(tmp_path / "enc.onnx", input_shape=[1, 3, 512, 512])
    with pytest.raises(OnnxModelError, match=r"input is x \[1, 3, 512, 512\]"):
        EfficientSamOnnxEncoder(path)


def test_files_swapped(tmp_path: Path) -> None:
    enc = sampling_encoder(tmp_path / "enc.onnx")
    dec = half_plane_decoder(tmp_path / "dec.onnx", LAYOUTS["batch_B1N"])
    with pytest.raises(OnnxModelError, match="not an EfficientSAM image encoder.*4 inputs"):
        EfficientSamOnnxEncoder(dec)
    with pytest.raises(OnnxModelError, match="not an EfficientSAM decoder"):
        EfficientSamOnnxSegmenter(enc, enc)


def test_decoder_with_wrong_embedding(tmp_path: Path) -> None:
    dec = half_plane_decoder(tmp_path / "dec.onnx", LAYOUTS["batch_B1N"], emb_channels=128)
    with pytest.raises(OnnxModelError, match=r"embedding input is image_embeddings \[B, 128, 64, 64\]"):
        EfficientSamOnnxSegmenter(sampling_encoder(tmp_path / "enc.onnx"), dec)


def test_missing_onnxruntime(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = sampling_encoder(tmp_path / "enc.onnx")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import onnxruntime raises ImportError
    with pytest.raises(BackendUnavailableError, match="pip install onnxruntime"):
        EfficientSamOnnxEncoder(path)


def test_module_imports_without_onnxruntime() -> None:
    code = (
        "import sys; sys.modules['onnxruntime'] = None; sys.modules['onnx'] = None\n"
        "import scar3d_core.detect.sam_onnx as m; print(m.EfficientSamOnnxSegmenter.name)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "efficientsam-onnx"


# Segmenter

POINTS = [(10.5, 15.5), (30.5, 5.5), (19.75, 29.0), (20.25, 0.5), (5.0, 5.0)]
LEFT = [True, False, True, False, True]  # x < W / 2; (30.5, 5.5) would be left with x, y swapped
# Stability of candidate k: IoU of logits > +1 and > -1, counted by hand from the half-plane
# logits s_k * |X - 20| at pixel centres X (full resolution), or at the 20 low-res centres 1, 3, ..., 39
# each covering two image columns.
STABILITY_FULL = (19 / 21, 18 / 22, 1.0)
STABILITY_LOW_RES = (18 / 20, 18 / 22, 1.0)


class CountingSession:
    """Wraps an onnxruntime session and counts its runs."""

    def __init__(self, session: Any) -> None:
        self.session, self.runs = session, 0

    def run(self, *args: Any, **kwargs: Any) -> Any:
        self.runs += 1
        return self.session.run(*args, **kwargs)


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_segmenter_masks_scores_stability(tmp_path: Path, layout: str) -> None:
    enc = sampling_encoder(tmp_path / "enc.onnx")
    dec = half_plane_decoder(tmp_path / "dec.onnx", LAYOUTS[layout])
    seg = EfficientSamOnnxSegmenter(enc, dec, points_per_batch=2)
    assert isinstance(seg, Segmenter) and seg.name == "efficientsam-onnx"
    counter = CountingSession(seg._session)
    seg._session = counter

    segments = seg.segment(constant_image(), torch.tensor(POINTS))

    assert counter.runs == RUNS_FOR_5_POINTS.get(layout, 3)
    assert len(segments) == len(POINTS) * 3
    cols = torch.arange(W)
    embedded = normalised(COLOUR)[IOU_EMBED_CHANNEL].item()  # the encoder's sample of the constant image
    stability = STABILITY_LOW_RES if layout == "low_res_no_size" else STABILITY_FULL
    for i, left in enumerate(LEFT):
        expected = (cols < W // 2) if left else (cols >= W // 2)
        for k in range(3):
            s = segments[3 * i + k]
            assert s.mask.shape == (H, W) and s.mask.dtype == torch.bool
            assert torch.equal(s.mask, expected[None, :].expand(H, W)), (i, k)
            assert s.score == pytest.approx(IOU_BASE[k] + IOU_EMBED_GAIN * embedded, abs=1e-5)
            assert s.stability == pytest.approx(stability[k], abs=1e-6)


def test_segmenter_caches_the_last_embedding(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seg = EfficientSamOnnxSegmenter(
        sampling_encoder(tmp_path / "enc.onnx"),
        half_plane_decoder(tmp_path / "dec.onnx", LAYOUTS["batch_B1N"]),
    )
    calls: list[tuple[int, ...]] = []
    embed = seg.encoder.embed

    def counting_embed(image: torch.Tensor) -> np.ndarray:
        calls.append(tuple(image.shape))
        return embed(image)

    monkeypatch.setattr(seg.encoder, "embed", counting_embed)
    image, pts = constant_image(), torch.tensor(POINTS[:2])
    seg.segment(image, pts)
    seg.segment(image.clone(), pts[:1])  # the same pixels: no new encoding
    assert len(calls) == 1
    other = image.clone()
    other[0, 0, 0] = 0.0
    seg.segment(other, pts)
    seg.segment(image, pts)
    assert len(calls) == 3
    assert seg.segment(image, torch.zeros(0, 2)) == []


def test_decoder_with_wrong_mask_rank(tmp_path: Path) -> None:
    """A decoder returning masks [B, Q, h, w] (no candidate axis) is refused when opened."""
    dec = half_plane_decoder(tmp_path / "dec.onnx", LAYOUTS["batch_B1N"])
    model = onnx.load(str(dec))
    model.graph.node.append(helper.make_node("ReduceMean", ["output_masks"], ["flat"], axes=[2], keepdims=0))
    model.graph.output[0].CopyFrom(helper.make_tensor_value_info("flat", TensorProto.FLOAT, None))
    onnx.save(model, str(dec))
    with pytest.raises(OnnxModelError, match=r"the mask output is flat \[B, 1, \?, \?\]"):
        EfficientSamOnnxSegmenter(sampling_encoder(tmp_path / "enc.onnx"), dec)


def test_segmenter_checks_what_the_decoder_returns(tmp_path: Path) -> None:
    """A decoder that returns one prompt's masks for a batch of two is caught at run time."""
    dec = half_plane_decoder(tmp_path / "dec.onnx", LAYOUTS["batch_B1N"])
    model = onnx.load(str(dec))
    for i, name in enumerate(OUT_NAMES):
        model.graph.node.append(
            helper.make_node("Slice", [name, "zero1", "one1", "zero1"], [f"first_{name}"])
        )
        model.graph.output[i].name = f"first_{name}"
    onnx.save(model, str(dec))
    seg = EfficientSamOnnxSegmenter(sampling_encoder(tmp_path / "enc.onnx"), dec)
    assert len(seg.segment(constant_image(), torch.tensor(POINTS[:1]))) == 3
    with pytest.raises(OnnxModelError, match=r"for 2 prompts"):
        seg.segment(constant_image(), torch.tensor(POINTS[:2]))


def test_the_detect_config_opens_the_onnx_segmenter_from_both_files(tmp_path: Path) -> None:
    """`DetectConfig(segmenter="efficientsam-onnx", encoder_model=..., segmenter_model=...)`: detection
    builds the segmenter from the two files, and a wrong decoder file fails as the class does."""
    from scar3d_core.detect.validate import make_segmenter

    enc = sampling_encoder(tmp_path / "enc.onnx")
    dec = half_plane_decoder(tmp_path / "dec.onnx", LAYOUTS[next(iter(LAYOUTS))])
    seg = make_segmenter("efficientsam-onnx", str(enc), str(dec))
    assert isinstance(seg, EfficientSamOnnxSegmenter) and seg.path == dec
    with pytest.raises(OnnxModelError, match="decoder"):
        make_segmenter("efficientsam-onnx", str(enc), str(enc))
