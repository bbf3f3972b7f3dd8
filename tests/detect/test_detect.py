"""Detection stages on small scenes made here: components, differencing, voting, pruning, regions."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from scar3d_core.detect import DetectConfig, detect_changes
from scar3d_core.detect.components import dilate, erode, label
from scar3d_core.detect.difference import DifferenceConfig, directional_masks, signed_distance, thresholds
from scar3d_core.detect.encoders import LocalStatsConfig, LocalStatsEncoder, make_encoder
from scar3d_core.detect.interfaces import Segment
from scar3d_core.detect.regions import cluster
from scar3d_core.detect.validate import ColorRegionSegmenter, ValidateConfig, filter_segments, snap
from scar3d_core.detect.voting import PruneConfig, VotingConfig, aggregate_votes, prune, trace_views
from scar3d_core.eval.detection import batch_scores, mask_scores
from scar3d_core.imageops import gaussian_blur
from scar3d_core.render import rasterize
from scar3d_core.scene.camera import look_at
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.scene.random_scene import default_camera, surface_scene


def test_label_finds_8_connected_components() -> None:
    m = torch.zeros(6, 7, dtype=torch.bool)
    m[0, 0] = m[1, 1] = True  # diagonal neighbours: one component
    m[4:6, 4:7] = True
    labels, count = label(m)
    assert count == 2 and labels[0, 0] == labels[1, 1] != labels[5, 6] and int((labels == 0).sum()) == 42 - 8
    assert int(dilate(m, 1).sum()) > int(m.sum()) and bool((erode(dilate(m, 1), 1) >= m).all())


def test_gaussian_blur_keeps_constants_and_mass() -> None:
    x = torch.ones(2, 9, 11, dtype=torch.float64)
    assert torch.allclose(gaussian_blur(x, 1.5), x)
    delta = torch.zeros(1, 21, 21, dtype=torch.float64)
    delta[0, 10, 10] = 1.0
    assert math.isclose(float(gaussian_blur(delta, 2.0).sum()), 1.0, rel_tol=1e-9)


def _scene_with_object():  # type: ignore[no-untyped-def]
    """A room of random splats and a compact opaque cube of splats in front of one wall."""
    cam = default_camera(96, 72)
    room = surface_scene(6000, cam, seed=1)
    g = torch.Generator().manual_seed(0)
    n = 600
    world_centre = (cam.world_from_cam.float() @ torch.tensor([0.0, 0.0, 2.0, 1.0]))[:3]  # 2 m ahead
    means = world_centre + (torch.rand(n, 3, generator=g) - 0.5) * 0.5
    obj = GaussianModel(
        means=means,
        quats=torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1),
        log_scales=torch.full((n, 3), math.log(0.03)),
        opacity_logits=torch.full((n,), 4.0),
        sh=torch.cat(
            [torch.full((n, 1, 1), 1.5), torch.full((n, 1, 1), -1.5), torch.full((n, 1, 1), -1.5)], 2
        ),
    ).with_sh_degree(room.sh_degree)
    return cam, room, obj


def _both_states(cams, room, with_obj):  # type: ignore[no-untyped-def]
    """Each camera's render [H, W, 3] of the room with the cube and without it."""
    with torch.no_grad():
        present = [rasterize(with_obj, c).color.clamp(0, 1).float() for c in cams]
        gone = [rasterize(room, c).color.clamp(0, 1).float() for c in cams]
    return present, gone


def _views(cam, count: int = 4):  # type: ignore[no-untyped-def]
    target = (cam.world_from_cam.double() @ torch.tensor([0.0, 0.0, 2.0, 1.0], dtype=torch.float64))[:3]
    cams = []
    for k in range(count):
        angle = math.radians(-12 + 8 * k)
        offset = torch.tensor([math.sin(angle) * 2.0, 0.0, 2.0 - math.cos(angle) * 2.0], dtype=torch.float64)
        eye = (cam.world_from_cam.double() @ torch.cat([offset, torch.ones(1, dtype=torch.float64)]))[:3]
        up = -cam.rotation.double()[1]
        cams.append(replace(cam, name=f"v{k}.png", cam_from_world=look_at(eye, target, up)))
    return cams


def test_signed_distance_and_thresholds_find_a_change() -> None:
    cam, room, obj = _scene_with_object()
    with torch.no_grad():
        before = rasterize(room, cam).color.clamp(0, 1)
        after = rasterize(GaussianModel.cat([room, obj]), cam).color.clamp(0, 1)
    enc = LocalStatsEncoder()
    dist = signed_distance(enc.encode(before), enc.encode(after))
    m1, m2 = directional_masks(dist, cam.height, cam.width, DifferenceConfig())
    truth = (after - before).abs().amax(-1) > 0.2
    scores = mask_scores((m1 | m2).numpy(), truth.numpy())
    assert scores.f1 > 0.7, scores
    # No change: nothing above the floor.
    same = signed_distance(enc.encode(before), enc.encode(before))
    e1, e2 = thresholds(same, DifferenceConfig())
    assert e1 - e2 >= 2 * DifferenceConfig().min_threshold - 1e-9
    n1, n2 = directional_masks(same, cam.height, cam.width, DifferenceConfig())
    assert not bool((n1 | n2).any())


def test_share_voting_selects_the_masked_object_and_pruning_keeps_it() -> None:
    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    cams = _views(cam)
    values = torch.zeros(len(scene), 1)
    values[len(room) :] = 1.0
    from scar3d_core.render import render_values

    masks = [render_values(scene, c, values)[0][..., 0] > 0.5 for c in cams]  # the object's footprint
    traces = trace_views(scene, cams, masks)
    votes, seen = aggregate_votes(traces, VotingConfig())
    selected = torch.nonzero(votes > VotingConfig().threshold).squeeze(1)
    is_obj = selected >= len(room)
    assert float(is_obj.float().mean()) > 0.8 and int(is_obj.sum()) > 0.5 * len(obj)
    keep, n_out, n_valid = prune(selected, traces, masks, scene.opacities.double(), PruneConfig())
    assert float(keep[is_obj].float().mean()) > 0.9
    # A mask on one view only: the vote is diluted by the views that see the object outside it.
    lone = [masks[0]] + [torch.zeros_like(m) for m in masks[1:]]
    votes_lone, _ = aggregate_votes(trace_views(scene, cams, lone), VotingConfig())
    assert float(votes_lone[len(room) :].mean()) < 0.5 * float(votes[len(room) :].mean())
    with pytest.raises(ValueError, match="unknown vote weighting"):
        aggregate_votes(traces, VotingConfig(weighting="magic"))


CUES = [
    ("depth", "component"),
    ("depth", "footprint"),
    ("contrast", "component"),
    ("contrast+depth", "component"),
    ("novelty", "component"),
    ("novelty+depth", "component"),
]


@pytest.mark.parametrize(("direction", "depth_area"), CUES)
def test_detection_labels_a_removal_and_an_addition(direction: str, depth_area: str) -> None:
    cam, room, obj = _scene_with_object()
    cams = _views(cam)
    with_obj = GaussianModel.cat([room, obj])
    photos_added, photos_removed = _both_states(cams, room, with_obj)
    cfg = DetectConfig(direction=direction, depth_area=depth_area)
    removal = detect_changes(with_obj, list(zip(cams, photos_removed, strict=True)), cfg)
    addition = detect_changes(room, list(zip(cams, photos_added, strict=True)), cfg)
    assert removal.objects and all(o.label == "removal" for o in removal.objects), [
        (o.label, o.gaussians, o.box_min, o.box_max) for o in removal.objects
    ]
    assert addition.objects and all(o.label == "addition" for o in addition.objects), addition.objects
    values = torch.zeros(len(with_obj), 1)
    values[len(room) :] = 1.0
    from scar3d_core.render import render_values

    for k, c in enumerate(cams):
        truth = (render_values(with_obj, c, values)[0][..., 0] > 0.5).numpy()
        assert mask_scores(removal.views[k].removal.numpy(), truth).f1 > 0.7
        assert mask_scores(addition.views[k].addition.numpy(), truth).f1 > 0.6
        assert not bool(removal.views[k].addition.any())
    # No change at all: no objects, empty masks.
    with torch.no_grad():
        same = [rasterize(room, c).color.clamp(0, 1).float() for c in cams]
    none = detect_changes(room, list(zip(cams, same, strict=True)), cfg)
    assert not none.objects and all(not bool(v.change.any()) for v in none.views)
    with pytest.raises(ValueError, match="unknown depth area"):
        detect_changes(with_obj, list(zip(cams, photos_removed, strict=True)), DetectConfig(depth_area="rim"))


def test_cluster_splits_distant_groups() -> None:
    pts = torch.cat([torch.rand(50, 3) * 0.1, torch.rand(40, 3) * 0.1 + 5.0])
    labels = cluster(pts, 0.05)
    assert (
        len(set(labels[:50].tolist())) == 1
        and len(set(labels[50:].tolist())) == 1
        and labels[0] != labels[-1]
    )


def test_validation_snaps_a_rough_component_to_the_segment() -> None:
    image = torch.zeros(40, 50, 3)
    image[10:30, 15:35] = torch.tensor([0.9, 0.1, 0.1])
    rough = torch.zeros(40, 50, dtype=torch.bool)
    rough[12:26, 18:38] = True  # misaligned by a few pixels
    snapped = snap(rough, image, ColorRegionSegmenter(), ValidateConfig(min_area=20))
    truth = (image[..., 0] > 0.5).numpy()
    assert mask_scores(snapped.numpy(), truth).iou > 0.9 > 0.6 > mask_scores(rough.numpy(), truth).iou
    weak = Segment(torch.ones(40, 50, dtype=torch.bool), 0.5, 1.0)
    small = Segment(torch.zeros(40, 50, dtype=torch.bool), 0.9, 0.95)
    assert filter_segments([weak, small], ValidateConfig()) == []


def test_scores_follow_the_paper_definitions() -> None:
    pred = np.zeros((4, 4), bool)
    truth = np.zeros((4, 4), bool)
    pred[0, :2] = True
    truth[0, 1:3] = True
    s = mask_scores(pred, truth)
    assert (s.precision, s.recall, s.iou) == (0.5, 0.5, 1 / 3)
    empty = np.zeros((4, 4), bool)
    b = batch_scores([pred, empty], [empty, empty], [truth, empty], [empty, empty])
    assert b.views == 1 and b.f1 == 0.5 and b.label_accuracy == 1.0


def test_encoder_registry_names() -> None:
    assert make_encoder("local-stats").name == "local-stats"
    with pytest.raises(ValueError, match="unknown feature encoder"):
        make_encoder("nope")
    with pytest.raises(ValueError, match="needs the path"):
        make_encoder("efficientsam-onnx")


def test_linear_light_averages_a_close_texture_to_the_colour_a_far_camera_saw() -> None:
    gamma = 2.2
    dark, light = 0.2, 0.8  # stored values of a fine checker (the close photo)
    y, x = torch.meshgrid(torch.arange(64), torch.arange(64), indexing="ij")
    close = torch.where(((x + y) % 2 == 0)[..., None], light, dark).expand(64, 64, 3).float()
    # A far camera integrates the checker's light over its pixel: the encoding of the mean light.
    far_value = ((dark**gamma + light**gamma) / 2) ** (1 / gamma)
    far = torch.full((64, 64, 3), far_value)

    def gap(encoder: LocalStatsEncoder) -> float:
        return float((encoder.encode(close) - encoder.encode(far)).abs()[4:-4, 4:-4].max())

    stored = gap(LocalStatsEncoder())
    linear = gap(LocalStatsEncoder(LocalStatsConfig(gamma=gamma)))
    assert stored > 0.08, stored  # averaging stored values makes the texture darker
    assert linear < 1e-4, linear
    configured = make_encoder("local-stats", local_stats=LocalStatsConfig(gamma=gamma))
    assert isinstance(configured, LocalStatsEncoder) and configured.config.gamma == gamma


@pytest.mark.parametrize("gamma", [1.0, 2.2])
def test_the_spread_channel_is_the_local_intensity_spread(gamma: float) -> None:
    """A coarse grey checker (cells of 8 px, 2 px after a stride of 4) has a local spread of
    half its contrast away from the border; a flat image none."""
    dark, light, weight = 0.2, 0.8, 0.5
    y, x = torch.meshgrid(torch.arange(96), torch.arange(96), indexing="ij")
    checker = torch.where((((x // 8) + (y // 8)) % 2 == 0)[..., None], light, dark).expand(96, 96, 3).float()
    cfg = LocalStatsConfig(stride=4, texture_weight=weight, scales=(4.0,), gamma=gamma)
    features = LocalStatsEncoder(cfg).encode(checker)
    assert features.shape == (24, 24, 4)  # 3 colour channels and the spread, at one scale
    inner = features[8:-8, 8:-8, 3] / weight
    if gamma == 1.0:  # stored values averaged: the spread of 0.2 / 0.8 in equal parts
        assert torch.allclose(inner, torch.full_like(inner, (light - dark) / 2), atol=0.02), inner
    else:  # spread of the encoded local means and squares: still large, and not the chroma's
        assert float(inner.min()) > 0.2, inner
    flat = LocalStatsEncoder(cfg).encode(torch.full((96, 96, 3), 0.5))
    assert float(flat[..., 3].abs().max()) < 1e-3


def test_norm_projection_sees_a_change_orthogonal_to_the_principal_direction() -> None:
    g = torch.Generator().manual_seed(0)
    f_ren = torch.zeros(8, 8, 2)
    f_ren[..., 0] = torch.rand(8, 8, generator=g) * 4.0  # the scene varies along axis 0
    f_post = f_ren.clone()
    f_post[2:4, 2:4, 1] += 1.0  # the change is along axis 1 only
    along = signed_distance(f_ren, f_post, projection="pca")
    norm = signed_distance(f_ren, f_post, projection="norm")
    assert float(along[2:4, 2:4].abs().max()) < 0.2
    assert torch.allclose(norm[2:4, 2:4].abs(), torch.ones(2, 2), atol=1e-5) and float(
        norm.abs().sum()
    ) == pytest.approx(4.0, abs=1e-4)
    with pytest.raises(ValueError, match="unknown projection"):
        signed_distance(f_ren, f_post, projection="magic")


def test_the_peak_floor_keeps_a_strong_change_s_blurred_edge_out() -> None:
    """`peak_fraction`: with exact renders the spread is 0 and only the floor decides; a floor at a
    share of the peak keeps the weak edge of a strong change out, and never loosens a threshold."""
    dist = torch.zeros(40, 40, dtype=torch.float64)
    dist[10:20, 10:20] = 1.0  # the change
    dist[8:22, 8:22] = torch.where(
        dist[8:22, 8:22] > 0, dist[8:22, 8:22], torch.tensor(0.1, dtype=torch.float64)
    )
    plain = DifferenceConfig(peak_fraction=0.0)
    floored = replace(plain, peak_fraction=0.3)
    e1, _ = thresholds(dist, plain)
    f1, f2 = thresholds(dist, floored)
    assert e1 == pytest.approx(plain.min_threshold) and f1 == pytest.approx(0.3) and f2 == pytest.approx(-0.3)
    m_plain, _ = directional_masks(dist, 40, 40, plain)
    m_floor, _ = directional_masks(dist, 40, 40, floored)
    assert int(m_plain.sum()) == 14 * 14 and int(m_floor.sum()) == 10 * 10  # the edge (0.1) is out
    quiet = torch.zeros(40, 40, dtype=torch.float64)  # no change: the floor never goes below min_threshold
    assert thresholds(quiet, floored)[0] == pytest.approx(plain.min_threshold)


def test_a_change_seen_in_one_view_only_is_dropped() -> None:
    cam, room, obj = _scene_with_object()
    with_obj = GaussianModel.cat([room, obj])
    first = _views(cam)[0]
    away = []  # views of the room beside the object: it is out of their frame
    for k, side in enumerate((-2.0, 2.0, 3.0)):
        shifted = first.world_from_cam.double() @ torch.tensor(
            [side * 1.6, 0.0, 0.0, 1.0], dtype=torch.float64
        )
        target = first.world_from_cam.double() @ torch.tensor(
            [side * 1.6, 0.0, 2.0, 1.0], dtype=torch.float64
        )
        pose = look_at(shifted[:3], target[:3], -first.rotation.double()[1])
        away.append(replace(first, name=f"away{k}.png", cam_from_world=pose))
    with torch.no_grad():
        photos = [rasterize(room, first).color.clamp(0, 1).float()]  # the object is gone in view 0
        photos += [rasterize(with_obj, c).color.clamp(0, 1).float() for c in away]
        assert all(not bool(rasterize(obj, c).alpha.gt(0.5).any()) for c in away)
    views = list(zip([first, *away], photos, strict=True))
    one = detect_changes(with_obj, views, DetectConfig(min_views=1))
    assert one.objects and all(o.views == [first.name] for o in one.objects), one.objects
    two = detect_changes(with_obj, views, DetectConfig(min_views=2))
    assert not two.objects and all(not bool(v.change.any()) for v in two.views)


def _wall_with_object() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A textured wall [40, 40, 3], the same with a magenta square on it, and a mask component
    [40, 40] a little wider than the square."""
    gen = torch.Generator().manual_seed(0)
    surface = 0.4 + 0.05 * torch.rand(40, 40, 3, generator=gen)
    with_object = surface.clone()
    with_object[15:25, 15:25] = torch.tensor([0.9, 0.2, 0.6])
    comp = torch.zeros(40, 40, dtype=torch.bool)
    comp[14:26, 14:26] = True
    return surface, with_object, comp


def test_contrast_says_which_image_holds_the_object() -> None:
    from scar3d_core.detect.detect import contrast_gone

    surface, with_object, comp = _wall_with_object()
    cfg = DetectConfig(direction="contrast")
    gone = contrast_gone(comp, comp, photo=surface, render=with_object, cfg=cfg)
    added = contrast_gone(comp, comp, photo=with_object, render=surface, cfg=cfg)
    assert gone is not None and gone > 1.0  # removal: the render holds the object
    assert added is not None and added < -1.0
    everything = torch.ones(40, 40, dtype=torch.bool)  # no unmasked ring: no vote
    assert contrast_gone(comp, everything, surface, with_object, cfg) is None
    with pytest.raises(ValueError, match="unknown direction cue"):
        cam, room, _ = _scene_with_object()
        detect_changes(room, [(cam, torch.zeros(cam.height, cam.width, 3))], DetectConfig(direction="magic"))
    with pytest.raises(ValueError, match="unknown viewpoints_of"):
        blank = [(cam, torch.zeros(cam.height, cam.width, 3))]
        detect_changes(room, blank, DetectConfig(viewpoints_of="all"))


def test_novelty_says_which_image_holds_the_object() -> None:
    from scar3d_core.detect.detect import novelty_gone
    from scar3d_core.detect.difference import novelty_map

    surface, with_object, comp = _wall_with_object()

    def vote(photo: torch.Tensor, render: torch.Tensor) -> float | None:
        photo_novelty = novelty_map(render, photo, radius=6, sigma=0.0)
        render_novelty = novelty_map(photo, render, radius=6, sigma=0.0)
        return novelty_gone(comp, photo_novelty, render_novelty, DetectConfig().novelty_floor)

    gone, added = vote(photo=surface, render=with_object), vote(photo=with_object, render=surface)
    assert gone is not None and gone > 1.0  # removal: only the render holds the object's colour
    assert added is not None and added < -1.0
    flat = torch.zeros(40, 40)
    assert novelty_gone(torch.zeros_like(comp), flat, flat, 0.02) is None
    cam, room, _ = _scene_with_object()
    blank = [(cam, torch.zeros(cam.height, cam.width, 3))]
    off = DetectConfig(direction="novelty", difference=DifferenceConfig(novelty_radius=0))
    with pytest.raises(ValueError, match="novelty_radius"):
        detect_changes(room, blank, off)


def test_viewpoints_count_near_duplicate_cameras_once() -> None:
    from scar3d_core.detect.detect import viewpoints

    cam, _, _ = _scene_with_object()
    cams = _views(cam)  # on a circle around the target, 8 degrees apart as seen from it
    target = (cam.world_from_cam.double() @ torch.tensor([0.0, 0.0, 2.0, 1.0], dtype=torch.float64))[:3]
    assert viewpoints(target, cams, 0.0) == 4 and viewpoints(target, cams, 5.0) == 4
    assert viewpoints(target, cams, 10.0) == 2  # -12 and +4 degrees; -4 and +12 are within 10 of them
    assert viewpoints(target, cams[:2], 10.0) == 1
    assert viewpoints(target, cams, 30.0) == 1


def test_too_few_views_needs_two_views_and_two_viewpoints_where_the_batch_has_them() -> None:
    from scar3d_core.detect.detect import _too_few_views

    cam, _, _ = _scene_with_object()
    arc = _views(cam)  # 4 views within 24 degrees: one viewpoint at 30
    target = (cam.world_from_cam.double() @ torch.tensor([0.0, 0.0, 2.0, 1.0], dtype=torch.float64))[:3]
    cfg = DetectConfig(min_views=2, min_view_angle=30.0)
    narrow = {c.name: c for c in arc}
    assert _too_few_views(target, ["v0.png"], narrow, cfg)  # one view: an artefact, even from a narrow arc
    assert not _too_few_views(target, ["v0.png", "v1.png"], narrow, cfg)
    # A batch with a second place to look from: two near-duplicate views no longer suffice.
    side = target + torch.tensor([3.0, 0.0, 0.0], dtype=torch.float64)
    far = look_at(side, target, -cam.rotation.double()[1])
    spread = {**narrow, "far.png": replace(cam, name="far.png", cam_from_world=far)}
    assert _too_few_views(target, ["v0.png", "v1.png"], spread, cfg)
    assert not _too_few_views(target, ["v0.png", "far.png"], spread, cfg)
    assert not _too_few_views(target, ["v0.png"], {"v0.png": arc[0]}, cfg)  # a one-view batch needs one
    # A view from elsewhere that looks away from the place: a viewpoint of the batch ('batch', the
    # default), none of the place ('in-frame').
    away = look_at(side, side + (side - target), -cam.rotation.double()[1])
    elsewhere = {**narrow, "away.png": replace(cam, name="away.png", cam_from_world=away)}
    assert _too_few_views(target, ["v0.png", "v1.png"], elsewhere, cfg)
    assert not _too_few_views(target, ["v0.png", "v1.png"], elsewhere, replace(cfg, viewpoints_of="in-frame"))
    assert _too_few_views(target, ["v0.png", "v1.png"], spread, replace(cfg, viewpoints_of="in-frame"))
    # Seen in many views from one place: through with `one_viewpoint_views` at most that many.
    many = ["v0.png", "v1.png", "v2.png"]
    assert _too_few_views(target, many, spread, cfg)
    assert not _too_few_views(target, many, spread, replace(cfg, one_viewpoint_views=3))
    assert _too_few_views(target, many, spread, replace(cfg, one_viewpoint_views=4))


def test_render_novelty_adds_the_colours_a_removal_took_away() -> None:
    """`difference.render_novelty`: a removed red cube leaves its colour in the render only; with the
    feature difference held off, the photo's novelty finds part of what it uncovered (0.28 of it) and
    the render's finds the cube (0.99)."""
    cam, room, obj = _scene_with_object()
    cams = _views(cam)
    with_obj = GaussianModel.cat([room, obj])
    with torch.no_grad():
        photos = [rasterize(room, c).color.clamp(0, 1).float() for c in cams]
    values = torch.zeros(len(with_obj), 1)
    values[len(room) :] = 1.0
    from scar3d_core.render import render_values

    no_difference = DifferenceConfig(k_sigma=1e6, min_threshold=1e6, novelty_radius=6)
    covered = {}
    for on in (False, True):
        cfg = DetectConfig(stage="2d", difference=replace(no_difference, render_novelty=on))
        result = detect_changes(with_obj, list(zip(cams, photos, strict=True)), cfg)
        found, total = 0, 0
        for k, c in enumerate(cams):
            truth = render_values(with_obj, c, values)[0][..., 0] > 0.5
            found += int((result.views[k].addition & truth).sum())
            total += int(truth.sum())
        covered[on] = found / total
    assert covered[False] < 0.5 and covered[True] > 0.9, covered


def test_the_config_names_the_segmenter_that_validates_the_masks() -> None:
    """`DetectConfig.segmenter`: 'color-region' snaps every component as `validate.snap` does (removals
    on the render, additions on the photo); 'none' leaves the masks as the 3D stages drew them."""
    from scar3d_core.detect.validate import make_segmenter

    cam, room, obj = _scene_with_object()
    cams = _views(cam)[:3]
    with_obj = GaussianModel.cat([room, obj])
    with torch.no_grad():
        photos = [rasterize(room, c).color.clamp(0, 1).float() for c in cams]
    views = list(zip(cams, photos, strict=True))
    plain = detect_changes(with_obj, views, DetectConfig())
    validated = detect_changes(with_obj, views, DetectConfig(segmenter="color-region"))
    assert "validation" in validated.seconds and "validation" not in plain.seconds
    assert any(bool(v.removal.any()) for v in plain.views)
    for before, after in zip(plain.views, validated.views, strict=True):
        removal = snap(before.removal, before.render, ColorRegionSegmenter(), ValidateConfig())
        assert torch.equal(after.removal, removal)
    assert make_segmenter("none") is None
    with pytest.raises(ValueError, match="unknown segmenter"):
        make_segmenter("sam3")
    stages: list[str] = []  # a wrong name fails before any stage runs
    with pytest.raises(ValueError, match="unknown segmenter"):
        detect_changes(with_obj, views, DetectConfig(segmenter="sam3"),
                       progress=lambda s, _: stages.append(s))  # fmt: skip
    assert stages == []
    with pytest.raises(ValueError, match="decoder ONNX file"):
        make_segmenter("efficientsam-onnx", encoder_model="encoder.onnx")


def test_hysteresis_grows_a_found_change_over_its_weaker_part_only() -> None:
    """`difference.hysteresis`: pixels past half the threshold join a mask only where they touch a
    pixel past the threshold; a weak blob on its own stays out."""
    dist = torch.zeros(60, 60, dtype=torch.float64)
    dist[10:16, 10:16] = 1.0  # the strong part of a change
    dist[16:30, 10:16] = 0.6  # its weaker rest, touching it
    dist[40:50, 40:50] = 0.6  # a weak blob on its own
    plain = DifferenceConfig(k_sigma=0.0, min_threshold=0.8, peak_fraction=0.0, min_area_fraction=0.0)
    m1, _ = directional_masks(dist, 60, 60, plain)
    grown, _ = directional_masks(dist, 60, 60, replace(plain, hysteresis=0.5))
    assert int(m1.sum()) == 36
    assert bool(grown[10:30, 10:16].all()) and int(grown.sum()) == 20 * 6
    assert not bool(grown[40:50, 40:50].any())


def test_relaxed_thresholds_keep_a_removal_that_half_the_views_show_only_faintly() -> None:
    """`relaxed_k_sigma`: the cube is gone in two views and shows only 5% of its removal in the
    other two (their difference stays under `min_threshold`). Pruned against M it is outside the
    mask in half its views and lost; voted and pruned against M joined with the difference at the
    relaxed thresholds it is one removal seen in every view, drawn where M holds it."""
    cam, room, obj = _scene_with_object()
    cams = _views(cam)
    with_obj = GaussianModel.cat([room, obj])
    present, gone = _both_states(cams, room, with_obj)
    faint = 0.05
    photos = gone[:2] + [(1 - faint) * p + faint * g for p, g in zip(present[2:], gone[2:], strict=True)]
    views = list(zip(cams, photos, strict=True))
    assert not detect_changes(with_obj, views, DetectConfig(relaxed_k_sigma=0.0)).objects
    relaxed = DetectConfig(relaxed_k_sigma=2.5)
    found = detect_changes(with_obj, views, relaxed)
    assert [o.label for o in found.objects] == ["removal"] and len(found.objects[0].views) == 4
    values = torch.zeros(len(with_obj), 1)
    values[len(room) :] = 1.0
    from scar3d_core.render import render_values

    for k in range(2):
        truth = (render_values(with_obj, cams[k], values)[0][..., 0] > 0.5).numpy()
        assert mask_scores(found.views[k].removal.numpy(), truth).f1 > 0.6
    assert not any(bool(v.addition.any()) for v in found.views)
    # Nothing changed: the relaxed thresholds find nothing either.
    assert not detect_changes(with_obj, list(zip(cams, present, strict=True)), relaxed).objects


def test_an_object_the_refinement_left_in_one_view_is_dropped() -> None:
    """`recheck_views`: after the refinement, an object owning pixels in one view of four loses
    them (masks, owners, regions); one owning pixels in two views stays as it was."""
    from scar3d_core.detect.detect import ChangeObject, ViewResult, _drop_thinly_seen

    cam, _, _ = _scene_with_object()
    cams = _views(cam)
    centre = (cam.world_from_cam.double() @ torch.tensor([0.0, 0.0, 2.0, 1.0], dtype=torch.float64))[:3]
    box = (centre - 0.1).tolist(), (centre + 0.1).tolist()
    results = []
    for k, c in enumerate(cams):
        owner = torch.full((c.height, c.width), -1, dtype=torch.int64)
        owner[10:20, 10:20] = 1 if k == 0 else -1  # the lone object: view 0 only
        owner[30:40, 30:40] = 2 if k in (1, 2) else -1
        none = torch.zeros(c.height, c.width, dtype=torch.bool)
        regions = [
            {"object": o, "label": "addition", "pixels": 100} for o in (1, 2) if bool((owner == o).any())
        ]
        results.append(ViewResult(c.name, c, owner >= 0, none, none, none, torch.zeros(c.height, c.width, 3),
                                  regions=regions, owner=owner))  # fmt: skip
    objects = [ChangeObject(1, "addition", *box, 0.0, 0, [cams[0].name]),
               ChangeObject(2, "addition", *box, 0.0, 0, [cams[1].name, cams[2].name])]  # fmt: skip
    kept = _drop_thinly_seen(results, objects, DetectConfig(recheck_views=True))
    assert [o.id for o in kept] == [2]
    assert not bool(results[0].addition.any()) and not bool((results[0].owner == 1).any())
    assert results[0].regions == []
    assert [int(r.addition.sum()) for r in results] == [0, 100, 100, 0]
    assert [e["object"] for e in results[1].regions] == [2]


def test_piece_shares_count_8_connected_pieces() -> None:
    """`piece_shares`: the share of an object's pixels in its largest 8-connected piece."""
    from scar3d_core.detect.detect import piece_shares

    owner = torch.full((20, 20), -1, dtype=torch.int64)
    owner[0:4, 0:4] = 1  # 16 px ...
    owner[10:12, 10:12] = 1  # ... and 4 px apart: 16 / 20
    for k in range(5):  # five pixels, one in every third column: five pieces of 1
        owner[18, 3 * k] = 2
    owner[5, 15], owner[6, 16] = 3, 3  # touching at a corner: one piece
    assert piece_shares(owner, [1, 2, 3, 4]) == {1: 0.8, 2: 0.2, 3: 1.0}  # 4 owns nothing


def test_an_object_scattered_in_most_of_its_views_is_dropped() -> None:
    """`min_piece_share`: object 2 is confetti in two of its three views (shares 9/19, 9/24, 9/10:
    median 0.47 < 0.5) and loses its pixels; object 1 is one blob (100/125 and 1: median 0.9) and
    stays."""
    from scar3d_core.detect.detect import ChangeObject, ViewResult, _drop_scattered

    cam, _, _ = _scene_with_object()
    cams = _views(cam)[:3]
    results = []
    for k, c in enumerate(cams):
        owner = torch.full((c.height, c.width), -1, dtype=torch.int64)
        if k < 2:
            owner[10:20, 10:20] = 1  # one blob, and in view 0 a second, smaller one: 100 / 125
            owner[25:30, 10:15] = 1 if k == 0 else -1
        pieces = {0: 10, 1: 15, 2: 0}[k]  # object 2: a 3x3 block and this many lone pixels
        owner[40:43, 40:43] = 2
        for j in range(pieces):
            owner[50, 4 * j] = 2
        if k == 2:
            owner[44, 40] = 2  # a lone pixel beside the block: 9 / 10
        none = torch.zeros(c.height, c.width, dtype=torch.bool)
        regions = [{"object": o, "label": "addition", "pixels": 1} for o in (1, 2)]
        results.append(ViewResult(c.name, c, owner >= 0, none, none, none, torch.zeros(c.height, c.width, 3),
                                  regions=regions, owner=owner))  # fmt: skip
    box = [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]
    objects = [ChangeObject(1, "addition", *box, 0.0, 0, [c.name for c in cams[:2]]),
               ChangeObject(2, "addition", *box, 0.0, 0, [c.name for c in cams])]  # fmt: skip
    assert [o.id for o in _drop_scattered(results, objects, 0.5)] == [1]
    for view in results:
        assert not bool((view.owner == 2).any()) and not bool(view.addition[40:43, 40:43].any())
        assert [e["object"] for e in view.regions] == [1]
    assert [int(r.addition.sum()) for r in results] == [125, 100, 0]


@pytest.mark.parametrize(("reach", "far_kept"), [(-1, True), (3, False), (0, False)])
def test_footprint_reach_limits_what_a_removal_footprint_completes(reach: int, far_kept: bool) -> None:
    """`DetectConfig.footprint_reach`: region 0 takes the mask's one component and its footprint
    runs 2 px past it; region 1 takes no component, its footprint lies far away. -1 lets both
    footprints complete the mask (region 1 becomes an object), 3 only region 0's next to its
    component, 0 none."""
    from scar3d_core.detect.detect import ViewResult, _fill_masks
    from scar3d_core.detect.regions import Region

    h = w = 20
    mask = torch.zeros(h, w, dtype=torch.bool)
    mask[2:6, 2:6] = True
    shares = torch.zeros(h, w, 4)  # channels: region r's selected (r), region r's kept (2 + r)
    shares[2:6, 2:8, 2] = 0.9  # region 0: the component and 2 px to its right
    shares[14:18, 14:18, 3] = 0.9  # region 1: elsewhere only
    regions = [
        Region(r, "removal", torch.arange(3), torch.arange(3), 1.0, [0.0] * 3, [1.0] * 3) for r in (0, 1)
    ]
    empty = torch.zeros(h, w, dtype=torch.bool)
    view = ViewResult("v", default_camera(w, h), empty, empty, empty, empty, torch.zeros(h, w, 3))
    objects, _ = _fill_masks([view], [mask], [label(mask)], [shares], regions, [0, 1],
                             replace(DetectConfig(), footprint_reach=reach))  # fmt: skip
    assert bool(view.removal[2:6, 2:6].all())
    assert bool(view.removal[2:6, 6:8].all()) == (reach != 0)
    assert bool(view.removal[14:18, 14:18].any()) == far_kept
    assert sorted(o.id for o in objects) == ([0, 1] if far_kept else [0])


def test_a_split_region_gives_its_dissenting_component_to_a_second_object_of_the_other_direction() -> None:
    """`DetectConfig.split_regions` in `_fill_masks`: region 0 (a removal) supports both components of
    M and its footprint covers both; the second one voted addition (`splits`), so it goes to the
    region's second object (id 7) as an addition, which the removal footprint does not take back
    and which deletes no Gaussians. Without the split both are the region's removal."""
    from scar3d_core.detect.detect import ViewResult, _fill_masks
    from scar3d_core.detect.regions import Region

    h = w = 20
    mask = torch.zeros(h, w, dtype=torch.bool)
    mask[2:6, 2:6] = True  # component 1
    mask[12:16, 12:16] = True  # component 2
    shares = torch.zeros(h, w, 2)  # channels: region 0's selected (0) and kept (1) Gaussians
    shares[1:17, 1:17, :] = 0.9
    regions = [Region(0, "removal", torch.arange(5), torch.arange(3), 0.6, [0.0] * 3, [1.0] * 3)]
    empty = torch.zeros(h, w, dtype=torch.bool)
    view = ViewResult("v", default_camera(w, h), empty, empty, empty, empty, torch.zeros(h, w, 3))
    labels = label(mask)
    second = labels[0][12, 12].item()
    objects, seen = _fill_masks([view], [mask], [labels], [shares], regions, [0], DetectConfig(),
                                [{second: 0}], {0: 7})  # fmt: skip
    assert bool(view.removal[2:6, 2:6].all()) and not bool(view.removal[12:16, 12:16].any())
    assert bool(view.addition[12:16, 12:16].all()) and int(view.addition.sum()) == 16
    assert bool(view.removal[1, 1])  # the footprint still completes the removal elsewhere
    assert view.owner is not None and int(view.owner[13, 13]) == 7 and int(view.owner[3, 3]) == 0
    assert [(o.id, o.label, o.gaussians) for o in objects] == [(0, "removal", 3), (7, "addition", 0)]
    assert seen == {0: ["v"], 7: ["v"]}
    assert sorted((e["object"], e["label"]) for e in view.regions) == [(0, "removal"), (7, "addition")]
    objects, _ = _fill_masks([view], [mask], [labels], [shares], regions, [0], DetectConfig())
    assert [o.id for o in objects] == [0] and bool(view.removal[12:16, 12:16].all())
    assert not bool(view.addition.any())


def test_weighted_median_is_torch_median_with_equal_weights_and_follows_the_weights() -> None:
    from scar3d_core.detect.detect import weighted_median

    gen = torch.Generator().manual_seed(3)
    for n in (1, 2, 5, 8):
        values = torch.randn(n, generator=gen, dtype=torch.float64)
        assert weighted_median(values.tolist(), [1.0] * n) == float(values.median())
    assert weighted_median([3.0, -1.0, -2.0], [1.0, 1.0, 1.0]) == -1.0
    assert weighted_median([3.0, -1.0, -2.0], [10.0, 1.0, 1.0]) == 3.0


@pytest.mark.parametrize(
    ("weights", "split", "label_", "flagged"),
    [("components", False, "removal", {}), ("pixels", False, "addition", {}),
     ("pixels", True, "addition", {1: 0, 2: 0}), ("components", True, "removal", {3: 0})],
)  # fmt: skip
def test_direction_votes_weigh_components_or_pixels_and_flag_the_dissenting_ones(
    weights: str, split: bool, label_: str, flagged: dict[int, int]
) -> None:
    """`_direction_by_votes` with the novelty cue: two small components of region 0 show the
    render's colours (removal votes), one large one the photo's (an addition vote). Counted per
    component the region is a removal, per pixel an addition; `split_regions` flags the components
    that vote against the label when they hold `split_share` of its pixels (the large one does: 64
    of 72; the two small ones do too: 8 of 72 > 0.1)."""
    from scar3d_core.detect.detect import _direction_by_votes
    from scar3d_core.detect.regions import Region

    h = w = 20
    mask = torch.zeros(h, w, dtype=torch.bool)
    mask[1:3, 1:3] = True  # component 1: 4 px
    mask[1:3, 16:18] = True  # component 2: 4 px
    mask[10:18, 6:14] = True  # component 3: 64 px
    photo_novelty, render_novelty = torch.zeros(h, w), torch.zeros(h, w)
    render_novelty[:5] = 1.0  # the small ones: the render's colours are gone
    photo_novelty[8:] = 1.0  # the large one: the photo's colours are new
    shares = torch.zeros(h, w, 2)
    shares[..., 0] = 0.9
    regions = [Region(0, "addition", torch.arange(5), torch.arange(3), 0.6, [0.0] * 3, [1.0] * 3)]
    labels = label(mask)
    assert [int((labels[0] == c).sum()) for c in (1, 2, 3)] == [4, 4, 64]
    cfg = replace(DetectConfig(), direction_weights=weights, split_regions=split, split_share=0.1)
    image, depth = torch.zeros(h, w, 3), torch.ones(h, w, dtype=torch.float64)
    splits = _direction_by_votes([labels], [mask], [image], [image], [depth],
                                 [(photo_novelty, render_novelty)], [shares], regions, cfg)  # fmt: skip
    assert regions[0].label == label_ and splits == [flagged]
    with pytest.raises(ValueError, match="direction_weights"):
        _direction_by_votes([labels], [mask], [image], [image], [depth], [(photo_novelty, render_novelty)],
                            [shares], regions, replace(cfg, direction_weights="area"))  # fmt: skip


def test_refinement_cuts_the_toy_masks_to_where_photo_and_render_differ() -> None:
    """`DetectConfig.refine`: on the toy removal and addition the refined masks are the unrefined
    ones cut to `differing_pixels`, at least as precise against the object's footprint, the
    objects and their per-view pixel counts follow the cut masks."""
    from scar3d_core.detect.refine import RefineConfig, differing_pixels
    from scar3d_core.render import render_values

    cam, room, obj = _scene_with_object()
    cams = _views(cam)
    with_obj = GaussianModel.cat([room, obj])
    values = torch.zeros(len(with_obj), 1)
    values[len(room) :] = 1.0
    # The refinement alone: `recheck_views` (its own test) may drop what the cut leaves thin.
    on = replace(DetectConfig(), recheck_views=False)
    off = replace(on, refine=RefineConfig(enabled=False))
    assert on.refine.enabled  # the default
    for model, scene in ((with_obj, room), (room, with_obj)):  # removal, addition
        with torch.no_grad():
            photos = [rasterize(scene, c).color.clamp(0, 1).float() for c in cams]
        views = list(zip(cams, photos, strict=True))
        plain, refined = detect_changes(model, views, off), detect_changes(model, views, on)
        assert refined.objects and {o.label for o in refined.objects} == {o.label for o in plain.objects}
        cut = 0
        for k, c in enumerate(cams):
            before, after = plain.views[k].change, refined.views[k].change
            keep = differing_pixels(photos[k], plain.views[k].render, on.refine, outside=~before)
            assert torch.equal(after, before & keep)
            cut += int(before.sum()) - int(after.sum())
            truth = (render_values(with_obj, c, values)[0][..., 0] > 0.5).numpy()
            assert mask_scores(after.numpy(), truth).precision >= mask_scores(before.numpy(), truth).precision
            owner = refined.views[k].owner
            assert owner is not None
            for entry in refined.views[k].regions:
                assert entry["pixels"] == int((owner == entry["object"]).sum()) > 0
        assert cut > 0  # the toy masks run past the object in some view


def _completion(
    points_of: str, owned: tuple[bool, bool], cfg: DetectConfig
) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """The toy cube added in front of the room, seen by 2 views; each view's M holds the cube's
    left half, and the cube owns it where `owned`. `_complete_additions` with the cube's splat
    centres as hull points ('all', or 'quarter': the left quarter as the first view sees them).
    Per view: (addition mask, owners, the cube's truth) [H, W]."""
    from scar3d_core.detect.detect import ChangeObject, ViewResult, _complete_additions
    from scar3d_core.render import render_values

    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    values = torch.zeros(len(scene), 1)
    values[len(room) :] = 1.0
    cams = _views(cam, 2)
    means = obj.means.detach().double()
    u = cams[0].project(means)[0][:, 0]
    points = means if points_of == "all" else means[u < float(u.quantile(0.25))]
    results, photos, truths, masks, depths = [], [], [], [], []
    for c, own in zip(cams, owned, strict=True):
        with torch.no_grad():
            photo = rasterize(scene, c).color.clamp(0, 1).float()
            base = rasterize(room, c)  # the baseline: no cube
        truth = render_values(scene, c, values)[0][..., 0] > 0.5
        xs = torch.nonzero(truth, as_tuple=True)[1]
        part = truth & (torch.arange(c.width)[None, :] < int(xs.float().median()))
        none = torch.zeros_like(part)
        owner = torch.where(part & own, 7, -1)
        render = base.color.clamp(0, 1).float()
        results.append(ViewResult(c.name, c, part & own, none, none, none, render, owner=owner))
        photos.append(photo)
        truths.append(truth)
        masks.append(part)
        depths.append(base.depth.double())
    names = [c.name for c, own in zip(cams, owned, strict=True) if own]
    added = ChangeObject(7, "addition", [0.0] * 3, [0.0] * 3, 0.0, 0, names)
    _complete_additions(results, photos, [added], {7: points}, cfg, masks, depths)
    return [(r.addition, r.owner, t) for r, t in zip(results, truths, strict=True)]


def test_completion_grows_an_addition_from_its_part_to_the_object() -> None:
    cfg = DetectConfig()  # complete_additions is on by default
    for mask, owner, truth in _completion("all", (True, True), cfg):  # points span the cube: all of it
        scores = mask_scores(mask.numpy(), truth.numpy())
        # (precision: the cube's soft rim, under half its alpha, differs from the render too)
        assert scores.recall > 0.95 and scores.precision > 0.75, (scores.recall, scores.precision)
        assert bool((owner[mask] == 7).all())
    # Points of the cube's left quarter only: the box, and so the mask, stays near the left half
    # the mask held (the box spans the cube's depth too).
    mask, _, truth = _completion("quarter", (True, True), cfg)[0]
    assert mask_scores(mask.numpy(), truth.numpy()).recall < 0.8


def test_completion_of_a_view_where_the_addition_owned_nothing_starts_from_m() -> None:
    """The second view's M holds the cube's left half, but the cube owns none of it there."""
    off = _completion("all", (True, False), DetectConfig(complete_unowned_views=False))[1]
    assert not bool(off[0].any())
    mask, owner, truth = _completion("all", (True, False), DetectConfig())[1]  # on by default
    assert mask_scores(mask.numpy(), truth.numpy()).recall > 0.95 and bool((owner[mask] == 7).all())


def test_in_convex_hull_matches_the_brute_force_reference() -> None:
    from scar3d_core.detect.components import in_convex_hull, in_convex_hull_reference

    g = torch.Generator().manual_seed(3)
    filled = 0
    for density in (0.03, 0.08, 0.2):
        for _ in range(8):
            mask = torch.rand(9, 11, generator=g) < density
            candidates = torch.rand(9, 11, generator=g) < 0.7
            fast = in_convex_hull(mask, candidates)
            assert torch.equal(fast, in_convex_hull_reference(mask, candidates))
            filled += int((fast & ~mask).sum())
    assert filled > 0, "some candidates outside the masks lie in their hulls"
    line = torch.zeros(5, 5, dtype=torch.bool)
    line[2, :] = True  # collinear: no inside
    assert torch.equal(in_convex_hull(line, torch.ones(5, 5, dtype=torch.bool)), line)


def test_hull_fill_gives_an_object_back_the_inside_that_photo_and_render_share() -> None:
    """A turned object over its old place: photo and render differ on a frame around the object's
    middle only. The refinement keeps the frame; `hull_fill` gives back the middle, and nothing
    of the mask outside the frame's hull."""
    from scar3d_core.detect.detect import ChangeObject, ViewResult, _refine_masks
    from scar3d_core.detect.refine import RefineConfig

    cam = default_camera(40, 30)
    render = torch.full((30, 40, 3), 0.5)
    photo = render.clone()
    photo[8:22, 10:30] = torch.tensor([0.9, 0.1, 0.1])
    photo[11:19, 13:27] = 0.5  # the middle agrees with the render
    mask = torch.zeros(30, 40, dtype=torch.bool)
    mask[6:24, 8:32] = True  # the footprint, spilling 2 px past the object
    for fill, middle in ((False, False), (True, True)):
        none = torch.zeros_like(mask)
        view = ViewResult(
            "v.png", cam, none, mask.clone(), none, none, render, owner=torch.where(mask, 3, -1)
        )
        obj = ChangeObject(3, "removal", [0.0] * 3, [0.0] * 3, 1.0, 10, ["v.png"])
        _refine_masks([view], [photo], [obj], RefineConfig(blur=0, hull_fill=fill))
        assert bool(view.removal[8:22, 10:30][:3].all()) and bool(view.removal[20, 12])  # the frame
        assert bool(view.removal[11:19, 13:27].all()) == middle
        assert not bool(view.removal[6:8].any()) and not bool(view.removal[:, 8:10].any())  # the spill
        assert bool((view.owner[view.removal] == 3).all())


@pytest.mark.parametrize(("limit", "grown"), [(0.3, True), (0.2, False)])
def test_a_compact_removal_completes_its_masks_over_its_box_s_footprint(limit: float, grown: bool) -> None:
    """`DetectConfig.complete_removals`: a removal whose mask holds a 6x6 patch of the cube (its box
    0.5 m wide at 2 m, a fraction of 0.25) grows over the cube's whole footprint with a limit of
    0.3, taking the cube's addition pixels; with 0.2 the box counts as too wide and nothing moves."""
    from scar3d_core.detect.detect import ChangeObject, ViewResult, _complete_removals

    cam, room, obj = _scene_with_object()
    scene = GaussianModel.cat([room, obj])
    with torch.no_grad():
        cube = rasterize(obj, cam).alpha  # [H, W]: where the cube alone covers the view
    ys, xs = torch.nonzero(cube > 0.99, as_tuple=True)
    cy, cx = int(ys.float().mean()), int(xs.float().mean())
    removal = torch.zeros(cam.height, cam.width, dtype=torch.bool)
    removal[cy - 3 : cy + 3, cx - 3 : cx + 3] = True
    addition = torch.zeros_like(removal)
    addition[ys[:5], xs[:5]] = True  # pixels of the cube another object had labelled additions
    owner = torch.where(removal, 0, torch.where(addition, 1, -1))
    none = torch.zeros_like(removal)
    view = ViewResult(cam.name, cam, addition.clone(), removal.clone(), none, none,
                      torch.zeros(cam.height, cam.width, 3), owner=owner.clone())  # fmt: skip
    lo, hi = obj.means.min(0).values, obj.means.max(0).values
    objects = [ChangeObject(0, "removal", lo.tolist(), hi.tolist(), 0.0, 600, [cam.name]),
               ChangeObject(1, "addition", lo.tolist(), hi.tolist(), 0.0, 0, [cam.name])]  # fmt: skip
    _complete_removals(scene, [view], objects, replace(DetectConfig(), complete_removals=limit))
    if not grown:
        assert torch.equal(view.removal, removal) and torch.equal(view.addition, addition)
        assert torch.equal(view.owner, owner)
        return
    assert bool(view.removal[cube > 0.99].all())  # the whole opaque footprint
    assert not bool(view.removal[cube < 0.01].any())  # nothing of the room around it
    assert not bool(view.addition.any()) and bool((view.owner[view.removal] == 0).all())
