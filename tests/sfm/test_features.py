import numpy as np
import torch

from scar3d_core.render import rasterize
from scar3d_core.scene.random_scene import default_camera, surface_scene
from scar3d_core.sfm.features import SiftExtractor, count_matches, match
from scar3d_core.sfm.index import _tie


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def test_match_recovers_a_permutation_and_drops_ambiguous_descriptors() -> None:
    rng = np.random.default_rng(0)
    train = _unit(rng.random((200, 128)))
    perm = rng.permutation(200)[:80]
    query = _unit(train[perm] + rng.normal(0, 0.01, (80, 128)))
    pairs = match(query, train)
    assert len(pairs) == 80 and np.array_equal(train[pairs[:, 1]], train[perm[pairs[:, 0]]])
    # Two near-identical train descriptors: the ratio test rejects the query that matches both.
    twin = np.concatenate([train, _unit(train[perm[:1]] + 1e-4)])
    again = match(query, twin)
    assert 0 not in again[:, 0] and len(again) == 79


def test_retrieval_counts_rank_the_overlapping_image_first() -> None:
    rng = np.random.default_rng(1)
    database = np.stack([_unit(rng.random((64, 128))) for _ in range(5)])
    query = _unit(database[3, :40] + rng.normal(0, 0.01, (40, 128)))
    counts = count_matches(query, database, chunk=16)
    assert int(np.argmax(counts)) == 3 and counts[3] >= 38 and counts.sum() - counts[3] < 5


def test_keypoints_tie_to_the_nearest_model_keypoint_within_tolerance() -> None:
    xy = np.array([[10.0, 10.0], [50.2, 20.1], [90.0, 90.0]])
    model = np.array([[50.0, 20.0], [10.4, 10.3], [200.0, 0.0]])
    keep, which = _tie(xy, model, 1.0)
    assert keep.tolist() == [0, 1] and which.tolist() == [1, 0]


def test_sift_is_deterministic_and_in_colmap_pixel_convention() -> None:
    cam = default_camera(160, 120)
    with torch.no_grad():
        image = rasterize(surface_scene(8000, cam, seed=5), cam).color.clamp(0, 1)
    extractor = SiftExtractor()
    xy, scale, desc = extractor.extract(image)
    xy2, _, desc2 = extractor.extract(image)
    assert len(xy) > 100 and np.array_equal(xy, xy2) and np.array_equal(desc, desc2)
    assert np.allclose(np.linalg.norm(desc, axis=1), 1.0, atol=1e-3)
    # Shift the image by 3 pixels: keypoints move by 3 pixels.
    shifted = torch.zeros_like(image)
    shifted[:, 3:] = image[:, :-3]
    xy3, _, desc3 = extractor.extract(shifted)
    pairs = match(desc, desc3)
    moved = xy3[pairs[:, 1]] - xy[pairs[:, 0]]
    assert len(pairs) > 50 and np.median(moved[:, 0]) == np.float64(np.median(moved[:, 0]))
    assert abs(np.median(moved[:, 0]) - 3.0) < 0.05 and abs(np.median(moved[:, 1])) < 0.05
    assert scale.min() > 0
