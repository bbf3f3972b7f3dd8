"""Folding a batch's registered views into the registration model (re-baselining, sfm/fold.py)."""

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from scar3d_core.pipeline import cameras_into_bundle_frame
from scar3d_core.scene.bundle import FOLDS_DIR, load_bundle
from scar3d_core.scene.camera import Camera, look_at
from scar3d_core.scene.imageio import load_image, save_image
from scar3d_core.sfm.align import relative_rotation_deg
from scar3d_core.sfm.fold import (
    Fold,
    FoldView,
    apply_folds,
    fold_batch,
    fold_file_name,
    load_folds,
    points_in_boxes,
    registration_index,
    triangulate_pairs,
)
from scar3d_core.sfm.index import FeatureIndex
from scar3d_core.sfm.localize import LocalizeConfig, localize
from scar3d_core.sfm.refine import RefineConfig
from tests.conftest import SyntheticSite

# The held-out photo against the folded model, compared with the truth: its rotation error may grow by
# at most the slack over its error before the fold (or stay under the bar), its centre error at most
# double (or stay under the bar, a fraction of the scene's extent).
FOLD_ROTATION_SLACK_DEG = 0.3
FOLD_ROTATION_BAR_DEG = 0.5
FOLD_CENTRE_BAR = 0.01
# PnP poses, without the photometric refinement: on the fixture's 150-iteration (blurry) baseline the
# refinement's acceptance is a knife edge (a 4% lower cost moved post_0003 by 0.78 deg, away from the
# truth, on one build of the site and not on another), and the fold's points inherit the poses' errors:
# with refined poses this test failed once (median depth error 0.048). The fold is what is tested here.
PNP_ONLY = LocalizeConfig(refine=RefineConfig(enabled=False))


def _camera(eye: list[float], name: str) -> Camera:
    pose = look_at(torch.tensor(eye, dtype=torch.float64), torch.zeros(3, dtype=torch.float64))
    return Camera(320, 240, 250.0, 250.0, 160.0, 120.0, pose, name)


def test_triangulation_recovers_points_seen_by_two_cameras() -> None:
    a, b = _camera([0.0, -0.5, -4.0], "a"), _camera([1.5, -0.4, -3.5], "b")
    points = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    xy_a = a.project(torch.from_numpy(points))[0].numpy()
    xy_b = b.project(torch.from_numpy(points))[0].numpy()
    assert np.abs(triangulate_pairs(a, b, xy_a, xy_b) - points).max() < 1e-8


def test_points_inside_grown_boxes() -> None:
    points = np.array([[0.5, 0.5, 0.5], [1.05, 0.5, 0.5], [1.5, 0.5, 0.5], [-0.2, 0.0, 0.0]])
    box = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]])
    assert points_in_boxes(points, box, 0.0).tolist() == [True, False, False, False]
    assert points_in_boxes(points, box, 0.1).tolist() == [True, True, False, False]
    assert points_in_boxes(points, np.zeros((0, 2, 3)), 0.1).tolist() == [False] * 4


def _index() -> FeatureIndex:
    rng = np.random.default_rng(1)
    desc = [rng.normal(size=(4, 128)).astype(np.float32) for _ in range(2)]
    desc = [d / np.linalg.norm(d, axis=1, keepdims=True) for d in desc]
    cams = [_camera([0.0, 0.0, -4.0], "b0.png"), _camera([1.0, 0.0, -4.0], "b1.png")]
    return FeatureIndex(["b0.png", "b1.png"], cams, desc, [np.array([0, 1, 2, 3]), np.array([2, 3, 4, 5])],
                        rng.normal(size=(6, 3)), np.zeros((2, 8, 128), np.float32))  # fmt: skip


def _fold(version: int, rows: list[int], new: int, dropped: list[int]) -> Fold:
    rng = np.random.default_rng(version)
    desc = np.abs(rng.normal(size=(len(rows), 128))).astype(np.float32)  # SIFT: non-negative
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    box = {"label": "removal", "box_min": [0.0, 0.0, 0.0], "box_max": [1.0, 1.0, 1.0]}
    return Fold(version, [f"v{version}_a.png"], [_camera([0.0, 1.0, -4.0], f"v{version}_a.png")], [desc],
                [np.array(rows, np.int64)], rng.normal(size=(new, 3)), np.array(dropped, np.int64),
                np.array([[len(rows) - 1, 0] + [-1] * 6], np.int32), [box])  # fmt: skip


def test_folds_round_trip_and_apply_in_order(tmp_path: Path) -> None:
    first, second = _fold(2, [0, 6, 7], 2, [1]), _fold(3, [2, 8], 1, [2])
    for fold in (first, second):
        fold.save(tmp_path / FOLDS_DIR / fold_file_name(fold.version))
    loaded = load_folds(tmp_path)
    assert [f.version for f in loaded] == [2, 3] and loaded[0].changes == first.changes
    assert np.allclose(loaded[0].descriptors[0], first.descriptors[0], atol=0.01)
    assert loaded[1].cameras[0].to_dict() == second.cameras[0].to_dict()

    index = apply_folds(_index(), loaded)
    assert index.names == ["b0.png", "b1.png", "v2_a.png", "v3_a.png"]
    assert len(index.points) == 6 + 2 + 1
    assert np.array_equal(index.points[6:8], first.new_points)
    # Rows 1 and 2 are inside removed objects: their observations are gone from every view.
    assert [r.tolist() for r in index.point_rows] == [[0, 3], [3, 4, 5], [0, 6, 7], [8]]
    assert [len(d) for d in index.descriptors] == [2, 3, 3, 1] and index.retrieval.shape == (4, 8, 128)
    # A fold's retrieval rows are its largest-scale descriptors, stored as their rows.
    assert np.array_equal(index.retrieval[2, :2], loaded[0].descriptors[0][[2, 0]])
    assert not index.retrieval[2, 2:].any()
    newest = apply_folds(_index(), loaded, max_views=1)  # views capped, points kept
    assert newest.names == ["b0.png", "b1.png", "v3_a.png"] and len(newest.points) == 9
    with pytest.raises(Exception, match="not a readable fold file"):
        (tmp_path / "bad.npz").write_bytes(b"not a zip")
        Fold.load(tmp_path / "bad.npz")


@pytest.mark.slow
def test_a_folded_batch_adds_surface_points_and_keeps_registration(
    synthetic_site: SyntheticSite, tmp_path: Path
) -> None:
    """Three post views folded in: points in the removed box dropped, new points triangulated on the
    scene's surfaces, and the fourth view registers against the folded model as accurately."""
    bundle = synthetic_site.bundle
    post = {p.name: p for p in synthetic_site.post_images}
    names = sorted(post)
    held = names[-1]
    before = localize(bundle, {held: post[held]}, PNP_ONLY)[0]
    assert before.registered, before.reason

    regs = localize(bundle, {n: post[n] for n in names[:-1]}, PNP_ONLY)
    assert all(r.registered for r in regs), [r.reason for r in regs]
    views = [FoldView(f"v2_{r.name}", replace(r.camera, name=f"v2_{r.name}"), load_image(post[r.name]))
             for r in regs if r.camera is not None]  # fmt: skip
    index = registration_index(bundle)
    lo, hi = np.quantile(index.points, [0.45, 0.55], axis=0)  # a box around the middle of the scene
    box = {"label": "removal", "box_min": lo.tolist(), "box_max": hi.tolist()}
    fold = fold_batch(index, views, 2, [box])
    # Registration's features of the same photos (as the change result stores them) give the same
    # fold, bit for bit, without extracting them again.
    assert all(r.features is not None for r in regs)
    reused = fold_batch(index, [replace(v, features=r.features) for v, r in zip(views, regs, strict=True)],
                        2, [box])  # fmt: skip
    assert np.array_equal(reused.new_points, fold.new_points) and len(fold.new_points)
    for a, b, rows_a, rows_b in zip(fold.descriptors, reused.descriptors, fold.point_rows, reused.point_rows,
                                    strict=True):  # fmt: skip
        assert np.array_equal(a, b) and np.array_equal(rows_a, rows_b)
    # Points in the removed box are dropped; new points reproject onto their keypoints in every view.
    assert len(fold.dropped_rows) and points_in_boxes(index.points[fold.dropped_rows], np.array(
        [[box["box_min"], box["box_max"]]]), 0.1).all()  # fmt: skip
    assert len(fold.new_points) > 50, len(fold.new_points)
    for k, view in enumerate(views):
        rows = fold.point_rows[k]
        assert not np.isin(rows, fold.dropped_rows).any()
        fresh = rows >= len(index.points)
        assert fresh.any() and (~fresh).sum() > 100, (fresh.sum(), (~fresh).sum())
        _, z = view.camera.project(torch.from_numpy(fold.new_points[rows[fresh] - len(index.points)]))
        assert bool((z > 0).all())

    # A bundle with the fold (the photos stored beside the baseline's, as an update stores them).
    root = tmp_path / "folded"
    shutil.copytree(bundle.root, root)
    fold.save(root / "sfm" / FOLDS_DIR / fold_file_name(2))
    for view in views:
        save_image(root / "images" / view.name, view.photo)
    folded = load_bundle(root)
    assert registration_index(folded).names == index.names + [v.name for v in views]
    after = localize(folded, {held: post[held]}, PNP_ONLY)[0]
    assert after.registered, after.reason
    # Registering the held-out photo against the folded model is as accurate as before (its matches
    # now include the folded views).
    assert after.num_inliers >= 0.9 * before.num_inliers, (before.num_inliers, after.num_inliers)
    assert any(n.startswith("v2_") for n in after.neighbors), after.neighbors
    # As accurate as before against the generator's true pose (in the bundle's frame): registration is
    # multi-threaded and not repeatable, so the two estimates are each compared with the truth rather
    # than with each other.
    assert after.camera is not None and before.camera is not None
    truth = cameras_into_bundle_frame(bundle, synthetic_site.scene.cameras)[Path(held).stem]  # type: ignore[attr-defined]
    extent = float(np.linalg.norm(index.points.max(0) - index.points.min(0)))
    errors = {}
    for key, reg in (("before", before), ("after", after)):
        errors[key] = (relative_rotation_deg(reg.camera, truth),
                       float((reg.camera.center - truth.center).norm()) / extent)  # fmt: skip
    print("held-out pose error (deg, fraction of extent)", errors)
    rotation_bar = max(FOLD_ROTATION_SLACK_DEG + errors["before"][0], FOLD_ROTATION_BAR_DEG)
    assert errors["after"][0] < rotation_bar, errors
    assert errors["after"][1] < max(2 * errors["before"][1], FOLD_CENTRE_BAR), errors

    # The triangulated points lie on the scene's surfaces: in every view that observed one, at the depth
    # of the generator's exact post-change geometry at its pixel, in the scale of the model's own
    # points tied in the same views (the SfM frame is the generator's up to a similarity). Checked
    # against the exact geometry, not a baseline render from another view, where a point may sit
    # behind an occluder.
    def depth_ratios(k: int, points: np.ndarray) -> torch.Tensor:  # [N] model depth / true depth
        uv, z = views[k].camera.project(torch.from_numpy(points))
        truth = synthetic_site.scene.truth(Path(regs[k].name).stem)["depth_post"].double()
        px = uv.round().long()
        inside = (px[:, 0] >= 0) & (px[:, 0] < truth.shape[1]) & (px[:, 1] >= 0) & (px[:, 1] < truth.shape[0])
        return z[inside] / truth[px[inside, 1], px[inside, 0]]

    known, fresh = [], []
    for k in range(len(views)):
        rows = fold.point_rows[k]
        known.append(depth_ratios(k, index.points[rows[rows < len(index.points)]]))
        fresh.append(depth_ratios(k, fold.new_points[rows[rows >= len(index.points)] - len(index.points)]))
    scale = torch.cat(known).median()
    errors = (torch.cat(fresh) / scale - 1).abs()
    assert len(errors) > 50, len(errors)
    assert float(errors.median()) < 0.02 and float((errors < 0.05).double().mean()) > 0.8, (
        float(errors.median()), float((errors < 0.05).double().mean()))  # fmt: skip
