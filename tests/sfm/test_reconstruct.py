from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from scar3d_core.colmap_import import pycolmap
from scar3d_core.pipeline import _same_sift
from scar3d_core.scene.imageio import load_image
from scar3d_core.sfm import SfmConfig, SfmError, reconstruct
from scar3d_core.sfm.align import pose_errors, umeyama
from scar3d_core.sfm.features import FeatureConfig, SiftExtractor
from scar3d_core.sfm.index import _stored_features
from scar3d_core.sfm.model import read_sfm_model
from scar3d_core.synthetic import ScenarioConfig, generate_scenario, load_scene
from scar3d_core.synthetic.cameras import CameraConfig


def test_umeyama_recovers_a_similarity() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    dst = 2.5 * src @ rot.T + np.array([1.0, -2.0, 0.5])
    scale, r, t = umeyama(src, dst)
    assert scale == pytest.approx(2.5) and np.allclose(r, rot) and np.allclose(t, [1.0, -2.0, 0.5])


@pytest.mark.slow
def test_reconstruct_a_generated_walk(tmp_path: Path) -> None:
    config = replace(
        ScenarioConfig(layout_seed=1), cameras=CameraConfig(pre_views=30, post_views=1, test_views=0)
    )
    scene = load_scene(generate_scenario(tmp_path / "scene", config))
    result = reconstruct(scene.root / "pre" / "images", tmp_path / "sfm")
    assert result.fraction >= 0.95, result.history
    model = read_sfm_model(result.model_dir)
    names = [c.name for c in model.cameras]
    est = np.array([c.cam_from_world.numpy() for c in model.cameras])
    gt = np.array([scene.cameras[Path(n).stem].cam_from_world.numpy() for n in names])
    errors = pose_errors(est, gt)
    assert errors.median_rotation_deg < 0.3
    assert errors.median_center_error_fraction < 0.01
    assert len(model.points) > 1000
    # The feature index reads the SfM database instead of extracting again: the same values.
    database = pycolmap.Database.open(str(result.database))
    extractor = SiftExtractor(FeatureConfig())
    for image in sorted(result.reconstruction.images.values(), key=lambda im: im.name)[:3]:
        stored = _stored_features(database, image.image_id)
        fresh = extractor.extract(load_image(scene.root / "pre" / "images" / image.name))
        assert len(stored[0]) == len(image.points2D) == len(fresh[0]) > 100
        for a, b in zip(stored, fresh, strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)
    database.close()


def test_the_index_reads_the_sfm_database_only_when_its_sift_is_the_same() -> None:
    assert _same_sift(SfmConfig(), FeatureConfig())  # the defaults agree
    assert not _same_sift(SfmConfig(domain_size_pooling=False), FeatureConfig())
    assert not _same_sift(SfmConfig(), FeatureConfig(max_num_features=1024))
    assert not _same_sift(SfmConfig(estimate_affine_shape=True), FeatureConfig())


@pytest.mark.slow
def test_sequential_pairing_registers_a_walk(tmp_path: Path) -> None:
    """The path above `max_exhaustive_images`: registers, but without loop closure the poses drift
    (seen: median rotation error 3 degrees on this 30-view loop), so only registration is checked."""
    config = replace(
        ScenarioConfig(layout_seed=1), cameras=CameraConfig(pre_views=30, post_views=1, test_views=0)
    )
    scene = load_scene(generate_scenario(tmp_path / "scene", config))
    # Plain SIFT (no DSP): the pairing is under test, not the descriptors; 8x faster to extract.
    # A target no model reaches: every attempt runs, on the features extracted once.
    sfm = SfmConfig(max_exhaustive_images=10, domain_size_pooling=False, target_fraction=1.01)
    stages: list[str] = []
    result = reconstruct(scene.root / "pre" / "images", tmp_path / "sfm", sfm, lambda s, f: stages.append(s))
    assert result.fraction >= 0.95, result.history
    assert [h["attempt"] for h in result.history][: len(sfm.attempts)] == [a.name for a in sfm.attempts]
    assert sum(s.endswith(": features") for s in stages) == 1, stages
    keypoints = []
    for folder in sorted((tmp_path / "sfm").glob("attempt_*")):
        database = pycolmap.Database.open(str(folder / "database.db"))
        keypoints.append([_stored_features(database, i)[0] for i in (1, 2)])
        database.close()
    assert len(keypoints) == len(sfm.attempts) >= 2
    for other in keypoints[1:]:
        assert all(np.array_equal(a, b) for a, b in zip(keypoints[0], other, strict=True))


@pytest.mark.slow
def test_one_thread_gives_the_same_model_on_every_run(tmp_path: Path) -> None:
    """pycolmap's threaded matching and mapping give a slightly different model on each run (seen
    on the tests' shared site); at `num_threads=1` two runs agree to the bit."""
    config = replace(
        ScenarioConfig(layout_seed=1), cameras=CameraConfig(pre_views=12, post_views=1, test_views=0)
    )
    scene = load_scene(generate_scenario(tmp_path / "scene", config))
    sfm = SfmConfig(domain_size_pooling=False, num_threads=1)  # plain SIFT: faster to extract
    runs = [reconstruct(scene.root / "pre" / "images", tmp_path / f"sfm{i}", sfm) for i in range(2)]
    models = [read_sfm_model(r.model_dir) for r in runs]
    assert runs[0].fraction >= 0.95, runs[0].history
    assert [c.name for c in models[0].cameras] == [c.name for c in models[1].cameras]
    for a, b in zip(models[0].cameras, models[1].cameras, strict=True):
        assert np.array_equal(a.cam_from_world.numpy(), b.cam_from_world.numpy()), a.name
    assert torch.equal(models[0].points, models[1].points)


def test_bad_inputs_are_clear_errors(tmp_path: Path) -> None:
    few = tmp_path / "few"
    few.mkdir()
    for i in range(2):
        Image.fromarray(np.zeros((20, 30, 3), np.uint8)).save(few / f"{i}.png")
    with pytest.raises(SfmError, match="SfM needs at least 3"):
        reconstruct(few, tmp_path / "w1")
    Image.fromarray(np.zeros((40, 30, 3), np.uint8)).save(few / "big.png")
    with pytest.raises(SfmError, match="different sizes"):
        reconstruct(few, tmp_path / "w2")
    (few / "big.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(SfmError, match="not a readable image"):
        reconstruct(few, tmp_path / "w3")
