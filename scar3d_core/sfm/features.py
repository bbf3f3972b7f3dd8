"""SIFT features of new photos and of a baseline's registered images, matching and retrieval.

Keypoints are in COLMAP's pixel convention (the centre of the top-left pixel is (0.5, 0.5)), the
same as the baseline's SfM model and `Camera`. Descriptors are pycolmap's (L1-root SIFT, uint8)
as float unit vectors, so the dot product of two is their cosine similarity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from scar3d_core.colmap_import import pycolmap

DESCRIPTOR_QUANTISATION = 512.0  # COLMAP stores unit descriptors as uint8 of 512 x value


@dataclass(frozen=True)
class FeatureConfig:
    """SIFT extraction. The defaults equal the baseline's SfM (`SfmConfig`), so that the baseline
    images' features can be recomputed exactly and tied to the model's 3D points."""

    max_num_features: int = 8192
    """SIFT features per image."""
    peak_threshold: float = 0.002
    """Detection threshold (see `SfmConfig.peak_threshold`)."""
    domain_size_pooling: bool = True
    """DSP-SIFT descriptors."""
    num_threads: int = -1
    """Threads for pycolmap (-1: all cores)."""


@dataclass(frozen=True)
class MatchConfig:
    """Nearest-neighbour descriptor matching (COLMAP's defaults)."""

    max_ratio: float = 0.8
    """Lowe's ratio test: best distance / second-best distance below this."""
    max_distance: float = 0.7
    """Largest descriptor distance (unit descriptors: distance = sqrt(2 - 2 cos))."""
    cross_check: bool = True
    """Keep a match only when each descriptor is the other's nearest neighbour."""


class SiftExtractor:
    """pycolmap SIFT on the CPU, created once and reused. Grey conversion is COLMAP's own, so the
    keypoints equal those its feature extraction stored for the same image file."""

    def __init__(self, config: FeatureConfig | None = None) -> None:
        cfg = config or FeatureConfig()
        options = pycolmap.FeatureExtractionOptions()
        options.num_threads = cfg.num_threads
        options.sift.max_num_features = cfg.max_num_features
        options.sift.peak_threshold = cfg.peak_threshold
        options.sift.domain_size_pooling = cfg.domain_size_pooling
        self._extractor = pycolmap.FeatureExtractor.create(options, pycolmap.Device.cpu)

    def extract(self, image: Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Keypoints of an RGB image [H, W, 3] in [0, 1].

        Returns:
            xy: [M, 2] float64 positions (COLMAP convention), scale: [M] float32,
            descriptors: [M, 128] float32 unit vectors.
        """
        rgb = np.ascontiguousarray(np.round(image.clamp(0, 1).numpy() * 255.0).astype(np.uint8))
        grey = pycolmap.Bitmap.from_array(rgb).clone_as_grey()
        keypoints, descriptors = self._extractor.extract(grey)
        kp = np.array([(k.x, k.y, k.compute_scale()) for k in keypoints], np.float64).reshape(-1, 3)
        desc = dequantise(np.asarray(descriptors.data).reshape(len(kp), -1))
        return kp[:, :2], kp[:, 2].astype(np.float32), desc


def quantise(desc: np.ndarray) -> np.ndarray:
    """Unit descriptors [M, D] as COLMAP's uint8 (512 x value, clipped)."""
    return np.clip(np.round(desc * DESCRIPTOR_QUANTISATION), 0, 255).astype(np.uint8)


def dequantise(desc: np.ndarray) -> np.ndarray:
    """uint8 descriptors [M, D] back to float32 unit vectors."""
    out = desc.astype(np.float32)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(norm > 0, norm, 1.0)


def match(query: np.ndarray, train: np.ndarray, config: MatchConfig | None = None) -> np.ndarray:
    """Match descriptors of two images.

    Args:
        query: [M, D] and train: [P, D] unit descriptors.
    Returns:
        [K, 2] int64 index pairs (query index, train index).
    """
    cfg = config or MatchConfig()
    if len(query) < 1 or len(train) < 2:
        return np.zeros((0, 2), np.int64)
    sim = torch.from_numpy(query) @ torch.from_numpy(train).T  # [M, P]
    top = sim.topk(2, dim=1)
    dist = torch.sqrt((2.0 - 2.0 * top.values).clamp_min(0.0))
    best = top.indices[:, 0]
    keep = (dist[:, 0] <= cfg.max_distance) & (dist[:, 0] < cfg.max_ratio * dist[:, 1])
    if cfg.cross_check:
        back = sim.argmax(dim=0)  # [P] best query of each train descriptor
        keep &= back[best] == torch.arange(len(query))
    q = torch.nonzero(keep).squeeze(1)
    return torch.stack([q, best[q]], dim=1).numpy().astype(np.int64)


def count_matches(
    query: np.ndarray, database: np.ndarray, config: MatchConfig | None = None, chunk: int = 256
) -> np.ndarray:
    """Retrieval score: how many query descriptors pass the ratio test against each database image.

    Args:
        query: [M, D] unit descriptors of the new image (a subset: the largest-scale ones).
        database: [B, S, D] up to S descriptors of each of B baseline images (zero rows pad).
    Returns:
        [B] int64 counts.
    """
    cfg = config or MatchConfig()
    counts = np.zeros(len(database), np.int64)
    if database.shape[1] < 2 or len(query) == 0:
        return counts
    db = torch.from_numpy(database)
    q_all = torch.from_numpy(query)
    for start in range(0, len(query), chunk):
        q = q_all[start : start + chunk]
        sim = torch.einsum("md,npd->mnp", q, db)  # [m, n_images, per]
        top = sim.topk(2, dim=2).values
        dist = torch.sqrt((2.0 - 2.0 * top).clamp_min(0.0))
        ok = (dist[..., 0] <= cfg.max_distance) & (dist[..., 0] < cfg.max_ratio * dist[..., 1])
        counts += ok.sum(0).numpy()
    return counts
