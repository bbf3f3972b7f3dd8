"""Fixtures shared across test packages: one small synthetic site (generated room, dense photos, a
post-change batch, a baseline bundle) built once per session."""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import pytest
from filelock import FileLock


@dataclass
class SyntheticSite:
    scene: object
    bundle: object
    pre_images: list[Path]
    post_images: list[Path]


@pytest.fixture(scope="session")
def synthetic_site(tmp_path_factory: pytest.TempPathFactory) -> SyntheticSite:
    """A small room: 30 dense views, 4 post views in which one object was removed, and its baseline
    bundle (150 iterations: detection finds the removal in all 4 views; an inserted object on such
    a short baseline is not found, docs/detection.md)."""
    from scar3d_core.pipeline import BaselineConfig, build_baseline
    from scar3d_core.scene.bundle import load_bundle
    from scar3d_core.sfm.reconstruct import SfmConfig
    from scar3d_core.synthetic import ScenarioConfig, generate_scenario, load_scene
    from scar3d_core.synthetic.cameras import CameraConfig
    from scar3d_core.train import TrainConfig

    # SCAR3D_TEST_CACHE: a folder to keep the site in between runs (while working on these tests).
    # Under pytest-xdist the workers of one run share the folder above their own, and one builds it.
    cache = os.environ.get("SCAR3D_TEST_CACHE")
    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent
    root = Path(cache) / "synthetic_site" if cache else shared / "synthetic_site"
    root.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(root) + ".lock"):
        if not (root / "bundle" / "manifest.json").is_file():
            shutil.rmtree(root, ignore_errors=True)  # a build that was interrupted
            cameras = CameraConfig(pre_views=30, post_views=4, test_views=0, walk_views=0)
            config = replace(ScenarioConfig(layout_seed=1, change="remove", objects=1), cameras=cameras)
            scene = load_scene(generate_scenario(root / "scene", config))
            train = TrainConfig(iterations=150, max_gaussians=30_000, densify_from=50, densify_every=50)
            # One SfM thread: pycolmap's threaded matching and mapping give a different model on
            # each run, and some of those baselines show a false change to the tests that use this
            # site. Training is the same at any thread count, so the whole build is reproducible.
            sfm = SfmConfig(num_threads=1)
            build_baseline(
                scene.root / "pre" / "images", root / "bundle", BaselineConfig(sfm=sfm, train=train)
            )
    scene = load_scene(root / "scene")
    pre = sorted((scene.root / "pre" / "images").iterdir())
    post = sorted((scene.root / "post" / "images").iterdir())
    return SyntheticSite(scene, load_bundle(root / "bundle"), pre, post)
