"""Change detection for one registered batch: ALGORITHM.md sections 1-5 in order.

1. Render the baseline at every registered post view; encode render and photo; signed distance;
   directional masks M1, M2 (`difference.py`). The 3D stages use their union M = M1 | M2:
   the sign of D says whether the render or the photo is brighter along v, not whether an object
   was added or removed.
2. Vote on the baseline Gaussians with M (`voting.py`), select by the aggregated vote.
3. Prune with the occlusion-aware centre test.
4. Cluster the selected Gaussians into regions; a direction cue labels each (`DetectConfig.direction`:
   colour novelty by default, the paper's retention rate as an option).
5. Per view: a removal region's mask is the share of the pixel rendered by its surviving
   Gaussians (occlusion included) together with the components of M it supports; an addition's
   mask is the components of M its selected Gaussians support (their share of the pixel: the
   new object is not in the baseline, the background behind it is), outside the removal masks.
   Components no region supports are dropped (seen in one view only: render artefacts).
   Optional validation snaps every mask component to the best
   segment of an image segmenter (`validate.py`).
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from scar3d_core.detect.components import dilate, grid, in_convex_hull, label, ring
from scar3d_core.detect.consistency import ConsistencyConfig, ObjectEvidence, object_evidence
from scar3d_core.detect.difference import (
    DifferenceConfig,
    baseline_mask,
    directional_masks,
    novel_pixels,
    novelty_map,
    principal_direction,
    signed_distance,
)
from scar3d_core.detect.encoders import LocalStatsConfig, make_encoder
from scar3d_core.detect.hull import HullConfig, hull_search
from scar3d_core.detect.interfaces import FeatureEncoder, Segmenter
from scar3d_core.detect.reference import (
    BaselinePhotos,
    ReferenceConfig,
    SupportConfig,
    SupportCounter,
    backproject,
    reference_images,
    surface_depth,
)
from scar3d_core.detect.refine import RefineConfig, differing_pixels
from scar3d_core.detect.regions import ADDITION, REMOVAL, Region, RegionConfig, cluster, make_regions
from scar3d_core.detect.residual import (
    ResidualVoteConfig,
    changed_gaussians,
    residual_constant,
    residual_map,
    residual_masks,
    residual_scores,
    residual_shares,
)
from scar3d_core.detect.targets import TargetConfig
from scar3d_core.detect.validate import ColorRegionConfig, ValidateConfig, make_segmenter, validate
from scar3d_core.detect.voting import PruneConfig, VotingConfig, aggregate_votes, prune, trace_views
from scar3d_core.render import rasterize, render_values
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.sfm.align import camera_extent, nearest_views

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class DetectConfig:
    """Change detection (one configuration for every scene)."""

    encoder: str = "local-stats"
    """Feature encoder: 'local-stats' (no weights), 'efficientnet-lite0' or 'efficientsam-onnx'."""
    encoder_model: str | None = None
    """ONNX file of the EfficientSAM encoder (encoder 'efficientsam-onnx' and the SAM segmenter)."""
    local_stats: LocalStatsConfig = field(default_factory=LocalStatsConfig)
    """Settings of the 'local-stats' encoder (`encoders.py`)."""
    difference: DifferenceConfig = field(default_factory=DifferenceConfig)
    """2D signed-distance differencing."""
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    """Baseline photos warped into each post view as extra references (`reference.py`)."""
    support: SupportConfig = field(default_factory=SupportConfig)
    """M only where nearby baseline photos saw the surface (`reference.py`; needs the baseline's
    photos; the full method and 3D-Diff, not the 2D rows)."""
    residual: ResidualVoteConfig = field(default_factory=ResidualVoteConfig)
    """Residual voting: masks from per-Gaussian residuals against the baseline photos' (`residual.py`),
    joined to the 2D difference's."""
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    """Drop the change objects whose pixels the baseline's own photos, warped into the post views,
    explain (`consistency.py`: a render error where the baseline's geometry is right, not a
    change); needs the baseline's photos."""
    voting: VotingConfig = field(default_factory=VotingConfig)
    """Multi-view voting."""
    prune: PruneConfig = field(default_factory=PruneConfig)
    """Multi-view pruning."""
    regions: RegionConfig = field(default_factory=RegionConfig)
    """Change regions and their direction."""
    relaxed_k_sigma: float = 2.5
    """Voting and pruning read M joined with the 2D difference at this lower `k_sigma` (and
    `relaxed_min_threshold`), a hysteresis across views: a changed object whose difference stays
    under a view's threshold in half its views is still voted and not pruned for being outside M
    there; the masks are drawn from M as before (0: off, the paper). Default since the
    twenty-first session, with `recheck_views`: standard suite F1 0.528 -> 0.581 on one build,
    0.539 -> 0.599 on another (room0_rotate1 0 -> 0.32-0.38; the second build's room0 control gets
    a false object, docs/detection.md). Drawing the masks from the relaxed masks too gave 0.584 but
    a false object in room2's control batch."""
    relaxed_min_threshold: float = 0.03
    """... and this lower `min_threshold` (feature units)."""
    recheck_views: bool = True
    """After the pixel refinement (`refine`), apply `min_views` and the viewpoint rule again to
    the views each object still owns pixels in; one that fails loses its masks and is dropped (the
    refinement can leave an object that passed on its unrefined masks in a single view: room1's
    control batch kept one so). Default since the twenty-first session."""
    mask_share: float = 0.25
    """A pixel belongs to a removal's footprint when the region's kept Gaussians render at least
    this share of it (the footprint completes what the 2D mask missed)."""
    footprint_reach: int = -1
    """How far (pixels) a removal's footprint may complete the mask beyond the mask components the
    region took in that view: -1 anywhere (a region that took no component there still draws its
    footprint), 0 never, k within k pixels of its own components."""
    component_support: float = 0.05
    """A component of the 2D mask M is kept when some region's Gaussians render at least this mean
    share of it (multi-view support); it takes that region's label. 0 keeps every component."""
    hull_additions: bool = True
    """Components of M that no region supports become change objects when they are consistent
    across views along their rays and stand in front of the surface around them (`hull.py`): an
    added object has no baseline Gaussians to vote on, only background that differs from view to
    view. The depth cue (`depth_step`) labels them: removal when the baseline renders something
    nearer than the surroundings there, else addition."""
    hull: HullConfig = field(default_factory=HullConfig)
    """The depth search of `hull_additions`."""
    hull_support: float = 0.6
    """... a component is consistent when, at the median of its pixels, at least this share of the
    other views that see the best point along the ray have it inside their mask M ..."""
    hull_min_seen: int = 2
    """... and at least this many other views see it."""
    hull_stride: int = 2
    """Every this-many-th pixel of a component (along each axis) is tested."""
    hull_cluster_cells: float = 3.0
    """Accepted components whose hull points lie within this many region voxels
    (`regions.voxel_fraction` of the viewing depth) of each other form one change object."""
    min_views: int = 2
    """A change object must own pixels in at least this many views of the batch (fewer when the
    batch is smaller); single-view evidence is a render artefact more often than a change."""
    min_view_angle: float = 25.0
    """Degrees: for `min_views`, views whose rays to a change object's centre differ by less than
    this count as one viewpoint (0: every view counts). The object needs `min_views` views as
    before and, when the whole batch gives that many viewpoints of it, as many viewpoints; a batch
    from a narrow arc (4 views within 24 degrees) still needs two views. A render artefact is seen
    from nearly the same place: at 25, room0's control batch goes from 5 objects to none and the
    standard suite's F1 from 0.434 to 0.449 on the ninth session's baselines; on the tenth's the
    controls go from 3 objects (room0, room2) to none and F1 from 0.375 to 0.351 (docs/detection.md)."""
    one_viewpoint_views: int = 4
    """A change object owning pixels in at least this many views passes the viewpoint rule
    (`min_view_angle`) even when they all lie within that angle of each other (0: never). The ball
    of room0_insert1 (twentieth session's build) is masked in 5 of the 8 views, all within 25
    degrees of each other, while the batch gives two viewpoints of it: it was dropped. The
    default since the twentieth session (with the completion below; docs/detection.md)."""
    min_piece_share: float = 0.55
    """A change object is dropped (its pixels leave the masks) when, in the median over the views
    it owns pixels in, its largest 8-connected piece holds less than this share of its pixels in
    the view (0: off; full method only). A real object's mask is one blob or a few; a render
    artefact's is confetti: where the baseline renders a close floor blurred, its texture's dark
    stripes differ in many small places (`_drop_scattered`). On the second build of the three
    rooms (thirty-first session) the 29 true objects' medians were 0.63-1.00 and 5 of the 14 false
    objects' 0.28-0.54; with 0.55 the standard suite's F1 went 0.580 -> 0.600 with no batch lower
    (room1_remove1 0.772 -> 0.914), the dev scene's stayed equal (docs/detection.md)."""
    complete_removals: float = 0.0
    """Grow each removal's masks, in the views it owns pixels in, over the footprint of every
    baseline Gaussian whose centre lies inside its 3D box (`_complete_removals`), when the box's
    largest side is at most this fraction of its median distance to those views' cameras (0: off).
    A turned object's difference is its slivers; the object's own Gaussians draw the rest of its
    old place. The size limit keeps a false removal's wide box (room0_insert1's, 0.45 of the
    distance) from drawing the room. Thirty-fourth session, one rebuilt second build, same
    registrations: F1 0.678 -> 0.694 at 0.2 (0.701 at 0.3), single-object 0.773 -> 0.821, the
    controls as without it; nearly all of it room0_rotate1 (0.677 -> 0.933). Off until a second
    build and the dev scene agree (docs/detection.md "Completing compact removals")."""
    complete_removal_share: float = 0.5
    """... the pixels where those Gaussians render at least this share (occlusion included)."""
    complete_additions: bool = True
    """Grow each hull addition's masks over the differing pixels inside the image box of its hull
    points (`_complete_additions`): M holds the part of a new object that differs most (the ball's
    lit side, 24-36% of it in each view of room0_insert1). Default since the twentieth session."""
    complete_quantile: float = 0.05
    """The box spans these quantiles of the hull points (and 1 minus it) per axis ..."""
    complete_margin: int = 2
    """... grown by this many pixels in the image."""
    complete_unowned_views: bool = True
    """Also complete the views where the addition owns no pixel, from the free pixels of M in its
    box, where the box centre is not hidden behind the baseline's surface (`hull.occlusion_margin`)."""
    viewpoints_of: str = "batch"
    """Which views tell how many viewpoints the batch gives of a change object, for
    `min_view_angle`: 'batch' (every view of the batch) or 'in-frame' (the views that own its pixels
    or have its centre in frame: a view looking elsewhere does not raise the need). Measured on the
    tenth session's baselines: 'in-frame' gives the standard suite F1 0.377 against 0.351 (it keeps
    room2_translate1's addition, seen only from a narrow arc: 0.78 against 0.40) but lets the
    control batches through (room0 1.61% of the pixels / 2 objects, room2 0.12% / 1, against none),
    as `min_view_angle` 0 does; so 'batch' is the default (docs/detection.md)."""
    removal_margin: int = 2
    """Pixels of M within this distance of a removal mask are not additions."""
    direction: str = "novelty"
    """How a region's direction is decided: 'novelty' (ours: does the baseline render show colours
    in the changed area that the photo shows nowhere near -- an object that is gone -- or the photo
    colours the render does not -- one that was added? needs `difference.novelty_radius` > 0),
    'depth' (ours: in the baseline render, is the changed area nearer than its surroundings?),
    'contrast' (ours: does it stand out from its surroundings more in the render or in the photo?),
    'contrast+depth' and 'novelty+depth' (with `depth_weight`), or 'retention' (the paper's retention
    rate after pruning). Twelfth session, same baselines (docs/detection.md): objects labelled right
    on the standard suite, novelty 1.00 of 27 / depth 0.69 of 26; changed pixels labelled right on
    the path-traced dev scene, novelty 0.94 / depth 0.75 / novelty+depth 0.75."""
    contrast_gap: int = 2
    """'contrast': pixels between a mask component and the ring around it (`ring_width` wide) whose
    colour it is compared with; masked pixels are left out of the ring."""
    contrast_floor: float = 0.02
    """'contrast': the contrast of a component is |mean colour inside - mean colour of the ring| /
    (the ring's colour spread + this), in the render and in the photo (colour units)."""
    depth_weight: float = 5.0
    """'contrast+depth': a component's vote is log(render contrast / photo contrast) + this x (its
    depth step - `depth_step`); removal when the region's median vote is > 0. A removed object that
    uncovers a cluttered background contrasts more in the photo, but it renders far nearer than its
    surroundings (steps of 0.2-0.7 on the path-traced dev scene)."""
    novelty_floor: float = 0.02
    """'novelty': a component's vote is log((mean render novelty + this) / (mean photo novelty +
    this)) (RGB distance, `difference.novelty_map`): > 0, the render shows colours there that the
    photo shows nowhere near -- an object that is gone. 'novelty+depth' adds `depth_weight` x the
    depth step as 'contrast+depth' does."""
    direction_weights: str = "components"
    """A voted cue's (`VOTED_DIRECTIONS`) region label is the median of its components' votes:
    'components' (each component of every view counts once) or 'pixels' (each counts by its area;
    a few small components on the edge of an added object cannot outvote it). Twenty-sixth
    session, same registrations: no object's label changed, room0_insert1 F1 0.654 -> 0.625
    (docs/detection.md "Direction on a fifth build")."""
    split_regions: bool = False
    """A voted cue may split a region whose components disagree: those voting against the region's
    label by more than `split_vote` become a second change object of the other direction (same
    box; it deletes no Gaussians) when they hold at least `split_share` of the region's voted
    pixels and pass `min_views`. A moved object near its old place clusters into one region over
    both places (room0_translate2 of the twenty-fifth session's build: 1235 added and 847 removed
    pixels in one object labelled removal). On the twenty-sixth session's build it never fired."""
    split_vote: float = 0.3
    """... the vote (a log ratio, `novelty_gone`) a component needs against its region's label ..."""
    split_share: float = 0.2
    """... and the share of the region's voted pixels those components must hold together."""
    depth_step: float = 0.03
    """'depth': a region is a removal when, in the median view, its pixels render nearer than a
    ring around them by more than this fraction of the ring's depth."""
    depth_quantile: float = 0.25
    """'depth': the component's depth is this quantile of its pixels' depths (a removed object's
    mask also covers its shadow, which lies on the surroundings; the object part is nearer)."""
    median_depth: bool = True
    """'depth': compare the depth where transmittance crosses 0.5 (True) or the expected depth."""
    ring_width: int = 6
    """'depth': width in pixels of the ring around a mask component."""
    depth_area: str = "component"
    """'depth': the pixels whose depth is compared with the ring around them: 'component' (a
    component of the mask M that the region supports) or 'footprint' (where the region's selected
    Gaussians render at least `mask_share` of the pixel; independent of how wide M is)."""
    refine: RefineConfig = field(default_factory=RefineConfig)
    """Pixel refinement of the final masks (`refine.py`): a mask pixel stays where the photo and the
    render differ in chromaticity or clearly in colour (masks run past the objects' outlines)."""
    segmenter: str = "none"
    """Segmentation validation (`validate.py`, ALGORITHM.md section 5): 'none' (off), 'color-region'
    (a colour flood fill, no weights) or 'efficientsam-onnx' (`encoder_model` and `segmenter_model`).
    Each mask component is replaced by the segment of the photo (additions) or the baseline render
    (removals) that overlaps it best, when one overlaps it enough (`validate.min_iou`)."""
    segmenter_model: str | None = None
    """ONNX file of the EfficientSAM prompt/mask decoder (segmenter 'efficientsam-onnx')."""
    validate: ValidateConfig = field(default_factory=ValidateConfig)
    """The proposal filters and the overlap a segment needs to replace a component."""
    color_region: ColorRegionConfig = field(default_factory=ColorRegionConfig)
    """The 'color-region' segmenter's flood fill."""
    targets: TargetConfig = field(default_factory=TargetConfig)
    """Masks at extra target cameras, cameras that took no photo (`targets.py`, `scar3d detect --targets`)."""
    stage: str = "full"
    """'full'; or a comparison row: '3d' (voting without pruning), '2d' (the masks M only, the
    paper's Feature-Diff), 'pixel' (Pixel-Diff) or 'ssim' (SSIM-Diff)."""
    raster: RasterConfig = field(default_factory=lambda: RasterConfig(backend="cpu"))
    """Rendering settings."""


@dataclass
class ViewResult:
    """Masks of one view."""

    name: str
    camera: Camera
    addition: Tensor  # [H, W] bool
    removal: Tensor  # [H, W] bool
    m1: Tensor  # [H, W] bool, the directional masks of the 2D difference
    m2: Tensor
    render: Tensor  # [H, W, 3] the baseline rendered at the view
    regions: list[dict[str, object]] = field(default_factory=list)  # per-view labelled components
    owner: Tensor | None = None  # [H, W] int64: the change object id of each masked pixel, -1 elsewhere
    depth: Tensor | None = None  # [H, W] float64 baseline depth detection compared (`median_depth`); 0: none

    @property
    def change(self) -> Tensor:
        return self.addition | self.removal


@dataclass
class ChangeObject:
    """A change region seen in the batch."""

    id: int
    label: str
    box_min: list[float]
    box_max: list[float]
    retention: float
    gaussians: int  # selected baseline Gaussians (for a removal: those to delete)
    views: list[str]

    def to_dict(self) -> dict[str, object]:
        return {
            "id": self.id,
            "label": self.label,
            "box_min": self.box_min,
            "box_max": self.box_max,
            "retention": round(self.retention, 4),
            "gaussians": self.gaussians,
            "views": self.views,
        }


@dataclass
class DetectionResult:
    """Everything detection found in a batch."""

    views: list[ViewResult]
    objects: list[ChangeObject]
    regions: list[Region]
    seconds: dict[str, float]
    evidence: dict[int, ObjectEvidence] = field(default_factory=dict)
    """Per object id what the baseline's photos explain of it (`DetectConfig.consistency`; empty when off)."""


def detect_changes(
    model: GaussianModel,
    views: list[tuple[Camera, Tensor]],
    config: DetectConfig | None = None,
    encoder: FeatureEncoder | None = None,
    segmenter: Segmenter | None = None,
    progress: Progress | None = None,
    change_masks: list[Tensor] | None = None,
    baseline_photos: BaselinePhotos | None = None,
) -> DetectionResult:
    """Detect added and removed objects.

    Args:
        model: the baseline 3DGS.
        views: registered post views: (camera named like the photo, photo [H, W, 3] in [0, 1]).
        encoder: overrides `config.encoder`; segmenter: overrides `config.segmenter` (validates the
            masks; with neither, no validation).
        change_masks: per view [H, W] bool masks M that replace the 2D difference (to test the 3D
            stages on their own, e.g. with ground-truth masks).
        baseline_photos: the baseline's photos and cameras; nearby ones are warped into each
            post view as references (`config.reference`); None compares with the render only.
    """
    cfg = config or DetectConfig()
    if cfg.direction not in DIRECTIONS:
        raise ValueError(f"unknown direction cue {cfg.direction!r}: use one of {', '.join(DIRECTIONS)}")
    if cfg.direction in NOVELTY_DIRECTIONS and cfg.difference.novelty_radius <= 0:
        raise ValueError(f"direction {cfg.direction!r} reads colour novelty: set difference.novelty_radius")
    if cfg.depth_area not in DEPTH_AREAS:
        raise ValueError(f"unknown depth area {cfg.depth_area!r}: use 'component' or 'footprint'")
    if cfg.viewpoints_of not in VIEWPOINTS_OF:
        raise ValueError(
            f"unknown viewpoints_of {cfg.viewpoints_of!r}: use one of {', '.join(VIEWPOINTS_OF)}"
        )
    report = progress or (lambda stage, fraction: None)
    enc = encoder or make_encoder(cfg.encoder, cfg.encoder_model, local_stats=cfg.local_stats)
    if segmenter is None:  # opened first, so a wrong name or file fails before any work
        segmenter = make_segmenter(cfg.segmenter, cfg.encoder_model, cfg.segmenter_model, cfg.color_region)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    renders, depths, surfaces, features, ref_features = [], [], [], [], []
    photo_renders: dict[int, tuple[Tensor, Tensor]] = {}  # each baseline photo rendered once per batch
    for k, (cam, photo) in enumerate(views):
        report(f"render and encode {cam.name}", 0.4 * k / max(len(views), 1))
        with torch.no_grad():
            out = rasterize(model, cam, config=cfg.raster)
        ren = out.color.clamp(0, 1).float()
        renders.append(ren)
        surface = surface_depth(out)
        surfaces.append((surface, out.alpha))  # the warps and the support test read the surface depth
        depths.append((surface if cfg.median_depth else out.depth).double())
        features.append((enc.encode(ren), enc.encode(photo.float())))
        refs = reference_images(model, cam, surface, out.alpha, baseline_photos, cfg.reference, cfg.raster,
                                photo_renders)  # fmt: skip
        ref_features.append([enc.encode(torch.where(ok[..., None], warped, ren)) for warped, ok in refs])
    seconds["render_encode"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    direction = None
    if cfg.difference.pca == "batch":
        d = features[0][0].shape[-1]
        direction = principal_direction(torch.cat([f.reshape(-1, d) for pair in features for f in pair]))
    elif cfg.difference.pca != "pair":
        raise ValueError(f"unknown PCA mode {cfg.difference.pca!r}: use 'pair' or 'batch'")
    nov = cfg.difference
    # The 2D rows return before any direction cue runs, so they never read the render's novelty.
    novelty_cue = cfg.direction in NOVELTY_DIRECTIONS and cfg.stage in ("full", "3d")

    def novelty(render: Tensor, photo: Tensor) -> Tensor:
        return novelty_map(render, photo, nov.novelty_radius, nov.novelty_sigma, nov.novelty_scale)

    m1s, m2s = [], []
    relaxed = replace(cfg.difference, k_sigma=cfg.relaxed_k_sigma, min_threshold=cfg.relaxed_min_threshold)
    lows: list[Tensor] = []  # per view [H, W] bool: the 2D difference at the relaxed thresholds
    relax = cfg.relaxed_k_sigma > 0 and change_masks is None and cfg.stage in ("full", "3d")  # read by voting
    photo_novelty, render_novelty = [], []  # per view [H, W]; filled only when something reads them
    pairs = zip(views, features, ref_features, renders, strict=True)
    for (cam, photo), (f_ren, f_post), f_refs, ren in pairs:
        d = f_ren.shape[-1]
        v = direction if direction is not None else principal_direction(
            torch.cat([f_ren.reshape(-1, d), f_post.reshape(-1, d)]))  # fmt: skip
        dist = explained_distance([signed_distance(f, f_post, v, cfg.difference.projection)
                                   for f in [f_ren, *f_refs]])  # fmt: skip
        m1, m2 = directional_masks(dist, cam.height, cam.width, cfg.difference)
        m1s.append(m1)
        m2s.append(m2)
        if relax:
            low1, low2 = directional_masks(dist, cam.height, cam.width, relaxed)
            lows.append(low1 | low2)
        if nov.novelty_radius > 0 and (change_masks is None or novelty_cue):
            photo_novelty.append(novelty(ren, photo.float()))
        if novelty_cue or (nov.render_novelty and nov.novelty_radius > 0 and change_masks is None):
            # the render's colours the photo shows nowhere near: what is gone
            render_novelty.append(novelty(photo.float(), ren))
    masks = change_masks
    if masks is None:
        masks = [a | b for a, b in zip(m1s, m2s, strict=True)]
        if photo_novelty:
            masks = [m | novel_pixels(n, nov) for m, n in zip(masks, photo_novelty, strict=True)]
        if nov.render_novelty and render_novelty:
            masks = [m | novel_pixels(n, nov) for m, n in zip(masks, render_novelty, strict=True)]
    novelties = list(zip(photo_novelty, render_novelty, strict=True)) if novelty_cue else None
    seconds["difference"] = time.perf_counter() - t0
    voted = cfg.stage in ("full", "3d")
    if cfg.residual.enabled and change_masks is None and baseline_photos is not None and voted:
        report("residual voting", 0.45)
        t0 = time.perf_counter()
        extra = _residual_masks(model, views, features, renders, surfaces, baseline_photos, enc, cfg,
                                photo_renders)  # fmt: skip
        masks = [m | e for m, e in zip(masks, extra, strict=True)]
        seconds["residual"] = time.perf_counter() - t0
    if cfg.support.enabled and change_masks is None and baseline_photos is not None and voted:
        report("support", 0.48)
        t0 = time.perf_counter()
        counter = SupportCounter(model, baseline_photos, cfg.reference, cfg.support, cfg.raster)
        seen = [counter.supported(cam, dep.double(), a)
                for (cam, _), (dep, a) in zip(views, surfaces, strict=True)]  # fmt: skip
        masks = [m & ok for m, ok in zip(masks, seen, strict=True)]
        if lows:  # the relaxed masks too
            lows = [low & ok for low, ok in zip(lows, seen, strict=True)]
        seconds["support"] = time.perf_counter() - t0
    results = [ViewResult(cam.name, cam, torch.zeros_like(m), torch.zeros_like(m), a, b, ren, depth=dep)
               for (cam, _), m, a, b, ren, dep
               in zip(views, masks, m1s, m2s, renders, depths, strict=True)]  # fmt: skip
    if cfg.stage in ("2d", "pixel", "ssim"):
        for r, m, (_, photo) in zip(results, masks, views, strict=True):
            r.addition = (
                m.clone()
                if cfg.stage == "2d"
                else baseline_mask(r.render, photo.float(), cfg.stage, cfg.difference)
            )
        return DetectionResult(results, [], [], seconds)
    if cfg.stage not in ("full", "3d"):
        raise ValueError(f"unknown detection stage {cfg.stage!r}: use 'full', '3d', '2d', 'pixel' or 'ssim'")

    report("voting", 0.5)
    t0 = time.perf_counter()
    cams = [cam for cam, _ in views]
    tested = [m | low for m, low in zip(masks, lows, strict=True)] if lows else masks
    traces = trace_views(model, cams, tested, cfg.raster)
    votes, _ = aggregate_votes(traces, cfg.voting)
    selected = torch.nonzero(votes > cfg.voting.threshold).squeeze(1)
    seconds["voting"] = time.perf_counter() - t0
    report("pruning", 0.7)
    t0 = time.perf_counter()
    if cfg.stage == "3d":
        keep = torch.ones(len(selected), dtype=torch.bool)
    else:
        keep, _, _ = prune(selected, traces, tested, model.opacities.detach().double(), cfg.prune)
    centre_depths = [t.center_depth[selected][t.visible[selected]] for t in traces]
    pooled = torch.cat(centre_depths) if centre_depths else torch.zeros(0, dtype=torch.float64)
    depth_scale = float(pooled.median()) if len(pooled) else 1.0
    regions = make_regions(model.means.detach(), selected, keep, depth_scale, cfg.regions)
    if cfg.stage == "3d":  # no pruning, so no direction either: everything voted is a removal footprint
        for region in regions:
            region.label = REMOVAL
    seconds["pruning"] = time.perf_counter() - t0
    report("masks", 0.8)
    t0 = time.perf_counter()
    shares = _region_shares(model, results, regions, cfg)
    components = [label(m) for m in masks]
    photos = [photo.float() for _, photo in views]
    splits = None
    if cfg.direction == "depth":
        _direction_by_depth(components, depths, shares, regions, cfg)
    elif cfg.direction in VOTED_DIRECTIONS:
        splits = _direction_by_votes(
            components, masks, photos, renders, depths, novelties, shares, regions, cfg
        )
    objects = _masks(results, masks, components, shares, regions, cfg, splits)
    if cfg.stage == "full" and cfg.hull_additions:
        hull_points: dict[int, Tensor] = {}
        added = _hull_additions(
            results, masks, components, depths, photos, novelties, objects, cfg, hull_points
        )
        if cfg.complete_additions:
            new = [o for o in added if o.label == ADDITION]
            _complete_additions(results, photos, new, hull_points, cfg, masks, depths)
        objects += added
    if cfg.refine.enabled:
        objects = _refine_masks(results, photos, objects, cfg.refine)
        if cfg.recheck_views:
            objects = _drop_thinly_seen(results, objects, cfg)
    if cfg.stage == "full" and cfg.min_piece_share > 0:
        objects = _drop_scattered(results, objects, cfg.min_piece_share)
    seconds["masks"] = time.perf_counter() - t0
    evidence: dict[int, ObjectEvidence] = {}
    if cfg.consistency.enabled and baseline_photos is not None and objects:
        report("consistency", 0.85)
        t0 = time.perf_counter()
        owned = [(r.name, r.camera, p, r.owner, r.change) for r, p in zip(results, photos, strict=True)
                 if r.owner is not None]  # fmt: skip
        evidence = object_evidence(model, owned, baseline_photos, cfg.consistency, cfg.raster)
        explained = {i for i, e in evidence.items() if e.drops(cfg.consistency)}
        objects = _drop_objects(results, objects, explained)
        seconds["consistency"] = time.perf_counter() - t0
    if segmenter is not None:
        report("validation", 0.9)
        t0 = time.perf_counter()
        photos = [photo for _, photo in views]
        validate(results, photos, segmenter, cfg.validate)
        seconds["validation"] = time.perf_counter() - t0
    if cfg.stage == "full" and cfg.complete_removals > 0 and objects:
        t0 = time.perf_counter()
        _complete_removals(model, results, objects, cfg)
        seconds["complete_removals"] = time.perf_counter() - t0
    report("done", 1.0)
    return DetectionResult(results, objects, regions, seconds, evidence)


def _residual_masks(
    model: GaussianModel,
    views: list[tuple[Camera, Tensor]],
    features: list[tuple[Tensor, Tensor]],
    renders: list[Tensor],
    surfaces: list[tuple[Tensor, Tensor]],
    photos: BaselinePhotos,
    enc: FeatureEncoder,
    cfg: DetectConfig,
    photo_renders: dict[int, tuple[Tensor, Tensor]],
) -> list[Tensor]:
    """Residual voting (`residual.py`): per post view [H, W] bool. `renders`: the baseline's render
    [H, W, 3] of each view, `surfaces`: its surface depth and alpha [H, W]; `photo_renders`: the
    batch's cache of the baseline photos' renders (`reference_images`)."""
    rc = cfg.residual
    cams = [cam for cam, _ in views]
    post = []
    per_view = zip(cams, features, renders, surfaces, strict=True)
    for cam, (f_ren, f_post), ren, (surface, alpha) in per_view:
        residual = residual_map(f_ren, f_post, cam.height, cam.width)
        if rc.references > 0:
            ref_cfg = replace(cfg.reference, views=rc.references)
            refs = reference_images(model, cam, surface, alpha, photos, ref_cfg, cfg.raster, photo_renders)
            for warped, ok in refs:
                f_ref = enc.encode(torch.where(ok[..., None], warped, ren))
                residual = torch.minimum(residual, residual_map(f_ref, f_post, cam.height, cam.width))
        post.append(residual)
    p, seen = residual_shares(model, cams, post, rc, cfg.raster)
    extent = camera_extent(photos.cameras)
    chosen = sorted(
        {
            i
            for cam in cams
            for i in nearest_views(cam.cam_from_world, photos.cameras, extent)[: rc.baseline_views]
        }
    )
    base_cams, base_res = [], []
    for i in chosen:
        cam, photo = photos.cameras[i], photos.photo(i).float()
        if photo.shape[:2] != (cam.height, cam.width):
            cam = cam.scaled(photo.shape[1], photo.shape[0])
        with torch.no_grad():
            ren = rasterize(model, cam, config=cfg.raster).color.clamp(0, 1).float()
        base_cams.append(cam)
        base_res.append(residual_map(enc.encode(ren), enc.encode(photo), cam.height, cam.width))
    expected, base_seen = residual_shares(model, base_cams, base_res, rc, cfg.raster)
    judged = (seen >= rc.min_views) & ((base_seen > 0) | (not rc.judged_in_baseline))
    seen = torch.where(judged, seen, torch.zeros_like(seen))
    changed = changed_gaussians(residual_scores(p, expected, rc), seen, rc)
    return residual_masks(model, cams, changed, rc, cfg.raster, post, residual_constant(expected, rc))


def explained_distance(distances: list[Tensor]) -> Tensor:
    """Per pixel the signed distance [h, w] of smallest magnitude among the references' [h, w] maps:
    a pixel is unchanged when any reference (the render, a warped baseline photo) explains it."""
    stack = torch.stack(distances)
    pick = stack.abs().argmin(0, keepdim=True)
    return torch.gather(stack, 0, pick)[0]


def _region_shares(model: GaussianModel, results: list[ViewResult], regions: list[Region],
                   cfg: DetectConfig) -> list[Tensor]:  # fmt: skip
    """Per view [H, W, 2R]: the share of each pixel rendered by region r's selected Gaussians
    (channel r) and by its kept ones (channel R + r); one render per view serves every stage."""
    if not regions:
        return [torch.zeros(*r.addition.shape, 0, dtype=model.dtype) for r in results]
    values = torch.zeros(len(model), 2 * len(regions), dtype=model.dtype)
    for r, region in enumerate(regions):
        values[region.members, r] = 1.0
        values[region.kept, len(regions) + r] = 1.0
    return [render_values(model, view.camera, values, cfg.raster)[0] for view in results]


DIRECTIONS = ("depth", "contrast", "contrast+depth", "novelty", "novelty+depth", "retention")
NOVELTY_DIRECTIONS = ("novelty", "novelty+depth")
DEPTH_AREAS = ("component", "footprint")
VOTED_DIRECTIONS = ("contrast", "contrast+depth", *NOVELTY_DIRECTIONS)
"""The cues that vote per mask component (`direction_vote`)."""
VIEWPOINTS_OF = ("batch", "in-frame")
DIRECTION_WEIGHTS = ("components", "pixels")


def _region_areas(components: list[tuple[Tensor, int]], shares: list[Tensor], regions: list[Region],
                  cfg: DetectConfig, area: str) -> list[list[tuple[int, Tensor, int]]]:  # fmt: skip
    """Per view, the (region index, [H, W] bool area, component number) triples a direction cue
    looks at: 'component', each component of M some region supports, for the region that renders
    most of it; 'footprint', where each region's selected Gaussians render at least `mask_share` of
    the pixel (component number 0)."""
    if area not in DEPTH_AREAS:
        raise ValueError(f"unknown depth area {area!r}: use 'component' or 'footprint'")
    out = []
    for (labels, count), all_shares in zip(components, shares, strict=True):
        share = all_shares[..., : len(regions)]  # selected Gaussians of each region
        if area == "footprint":
            areas = [(r, share[..., r] >= cfg.mask_share, 0) for r in range(len(regions))]
        else:
            areas = []
            for c in range(1, count + 1):
                comp = labels == c
                support = share[comp].mean(0)
                if float(support.max()) >= cfg.component_support:
                    areas.append((int(torch.argmax(support)), comp, c))
        out.append([(r, comp, c) for r, comp, c in areas if bool(comp.any())])
    return out


def _direction_by_depth(components: list[tuple[Tensor, int]], depths: list[Tensor], shares: list[Tensor],
                        regions: list[Region], cfg: DetectConfig) -> None:  # fmt: skip
    """Relabel regions: a removed object rendered in the baseline stands in front of its surroundings;
    behind an added one the baseline shows background continuous with them."""
    if not regions:
        return
    steps: list[list[float]] = [[] for _ in regions]
    for areas, depth in zip(
        _region_areas(components, shares, regions, cfg, cfg.depth_area), depths, strict=True
    ):
        for best, comp, _ in areas:
            step = depth_step(comp, depth, cfg)
            if step is not None:
                steps[best].append(step)
    for region, values_r in zip(regions, steps, strict=True):
        if values_r:
            step = float(torch.tensor(values_r).median())
            region.label = REMOVAL if step > cfg.depth_step else ADDITION


def depth_step(comp: Tensor, depth: Tensor, cfg: DetectConfig) -> float | None:
    """(ring depth - near depth) / ring depth of a component ([H, W] bool) in the baseline depth
    [H, W] (0: none): the median over a ring `ring_width` wide, the `depth_quantile` inside. > 0 when
    the component renders nearer than its surroundings; None without depths."""
    inside, around = depth[comp], depth[ring(comp, cfg.ring_width)]
    inside, around = inside[inside > 0], around[around > 0]
    if not len(inside) or not len(around):
        return None
    ring_depth = float(around.median())
    return (ring_depth - float(torch.quantile(inside, cfg.depth_quantile))) / ring_depth


def direction_vote(comp: Tensor, mask: Tensor, photo: Tensor, render: Tensor, depth: Tensor,
                   cfg: DetectConfig, novelty: tuple[Tensor, Tensor] | None = None
                   ) -> float | None:  # fmt: skip
    """A component's vote for removal (> 0) or addition (< 0) under a `VOTED_DIRECTIONS` cue:
    `contrast_gone` or `novelty_gone` (novelty: the view's (photo, render) novelty maps [H, W]),
    plus for '+depth' `depth_weight` x (`depth_step` - `cfg.depth_step`)."""
    if cfg.direction in NOVELTY_DIRECTIONS:
        if novelty is None:
            raise ValueError(f"direction {cfg.direction!r} needs the view's novelty maps")
        vote: float | None = novelty_gone(comp, *novelty, cfg.novelty_floor)
    else:
        vote = contrast_gone(comp, mask, photo, render, cfg)
    if vote is None or not cfg.direction.endswith("+depth"):
        return vote
    step = depth_step(comp, depth, cfg)
    return vote if step is None else vote + cfg.depth_weight * (step - cfg.depth_step)


EPS_CONTRAST = 1e-6
"""Keeps the log of `contrast_gone` finite where both images are flat."""


def contrast_gone(
    comp: Tensor, mask: Tensor, photo: Tensor, render: Tensor, cfg: DetectConfig
) -> float | None:
    """log(render contrast / photo contrast) of a mask component ([H, W] bool; mask [H, W] bool, the
    view's whole M; photo, render [H, W, 3]): > 0 when the area stands out more in the baseline
    render (an object that is gone), < 0 when in the photo (one that was added); None without a ring.

    The contrast of an image there is |mean inside - mean of the ring| / (spread of the ring +
    `contrast_floor`), colours as they are: an object differs from the surface around it, and the
    surface continues under where it was."""
    around = ring(dilate(comp, cfg.contrast_gap), cfg.ring_width) & ~mask
    if not bool(around.any()):
        return None

    def contrast(image: Tensor) -> float:
        ring_colours = image[around]
        step = (image[comp].mean(0) - ring_colours.mean(0)).norm()
        return float(step / (ring_colours.std(0, correction=0).norm() + cfg.contrast_floor))

    return math.log((contrast(render) + EPS_CONTRAST) / (contrast(photo) + EPS_CONTRAST))


def novelty_gone(comp: Tensor, photo_novelty: Tensor, render_novelty: Tensor, floor: float) -> float | None:
    """log((mean render novelty + floor) / (mean photo novelty + floor)) over a mask component
    ([H, W] bool; novelty maps [H, W], `difference.novelty_map`): > 0 when the render shows colours
    there that the photo shows nowhere near (an object that is gone), < 0 when the photo does (one
    that was added); None for an empty component."""
    if not bool(comp.any()):
        return None
    gone = float(render_novelty[comp].mean()) + floor
    added = float(photo_novelty[comp].mean()) + floor
    return math.log(gone / added)


def _direction_by_votes(components: list[tuple[Tensor, int]], masks: list[Tensor], photos: list[Tensor],
                        renders: list[Tensor], depths: list[Tensor],
                        novelties: list[tuple[Tensor, Tensor]] | None, shares: list[Tensor],
                        regions: list[Region], cfg: DetectConfig) -> list[dict[int, int]]:  # fmt: skip
    """Relabel regions by the median of `direction_vote` over the region's components in every view
    (`direction_weights`): a removed object stands out (contrast) or shows colours (novelty) in the
    baseline render, not in the photo; an added one in the photo, not in the render.

    Returns per view {component number: region index} of the components that vote against their
    region's label strongly enough to form its second object (`split_regions`; empty when off)."""
    if cfg.direction_weights not in DIRECTION_WEIGHTS:
        raise ValueError(
            f"unknown direction_weights {cfg.direction_weights!r}: use one of {', '.join(DIRECTION_WEIGHTS)}"
        )
    splits: list[dict[int, int]] = [{} for _ in components]
    if not regions:
        return splits
    votes: list[list[tuple[int, int, float, int]]] = [[] for _ in regions]  # (view, component, vote, pixels)
    areas_per_view = _region_areas(components, shares, regions, cfg, "component")
    per_view = zip(areas_per_view, masks, photos, renders, depths, strict=True)
    for k, (areas, mask, photo, render, depth) in enumerate(per_view):
        novelty = novelties[k] if novelties is not None else None
        for best, comp, c in areas:
            gone = direction_vote(comp, mask, photo, render, depth, cfg, novelty)
            if gone is not None:
                votes[best].append((k, c, gone, int(comp.sum())))
    for r, (region, entries) in enumerate(zip(regions, votes, strict=True)):
        if not entries:
            continue
        weights = [float(px) if cfg.direction_weights == "pixels" else 1.0 for *_, px in entries]
        region.label = REMOVAL if weighted_median([e[2] for e in entries], weights) > 0 else ADDITION
        if not cfg.split_regions:
            continue
        sign = 1.0 if region.label == REMOVAL else -1.0
        against = [(k, c, px) for k, c, vote, px in entries if sign * vote < -cfg.split_vote]
        if sum(px for *_, px in against) >= cfg.split_share * sum(px for *_, px in entries) and against:
            for k, c, _ in against:
                splits[k][c] = r
    return splits


def weighted_median(values: list[float], weights: list[float]) -> float:
    """The lower weighted median of `values` (non-negative `weights`, same length, not all 0); with
    equal weights, `torch.median`'s lower median."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    half, total = sum(weights) / 2, 0.0
    for i in order:
        total += weights[i]
        if total >= half:
            return values[i]
    return values[order[-1]]


def _masks(results: list[ViewResult], masks: list[Tensor], components: list[tuple[Tensor, int]],
           shares: list[Tensor], regions: list[Region], cfg: DetectConfig,
           splits: list[dict[int, int]] | None = None) -> list[ChangeObject]:  # fmt: skip
    """Fill every view's addition/removal masks from the regions; returns the change objects.

    A region that owns pixels in fewer than `cfg.min_views` views (when the batch has that many) is
    dropped and the masks are filled again without it: a change is seen from several viewpoints,
    a render artefact from one. `splits` (per view {component number: region index},
    `_direction_by_votes`) gives those components to a second object of the region, of the other
    direction; one that fails the same test, or leaves its region failing it, gives them back."""
    n_regions = len(regions)
    active = list(range(n_regions))
    split_of = sorted({r for view in splits or [] for r in view.values()})
    first_id = max((r.id for r in regions), default=-1) + 1
    twins = {r: first_id + j for j, r in enumerate(split_of)}  # region index -> its second object's id
    cameras = {view.name: view.camera for view in results}
    while True:
        twins = {r: i for r, i in twins.items() if r in active}
        objects, seen = _fill_masks(results, masks, components, shares, regions, active, cfg, splits, twins)
        weak = [
            r for r in active if _too_few_views(_box_centre(regions[r]), seen[regions[r].id], cameras, cfg)
        ]
        weak_twins = [
            r for r, i in twins.items() if _too_few_views(_box_centre(regions[r]), seen[i], cameras, cfg)
        ]
        if not weak and not weak_twins:
            return objects
        if any(r in twins for r in weak):  # a region its second object left too thin: undo the split first
            twins = {r: i for r, i in twins.items() if r not in weak}
            continue
        active = [r for r in active if r not in weak]
        twins = {r: i for r, i in twins.items() if r not in weak_twins}


def _box_centre(region: Region | ChangeObject) -> Tensor:
    """The centre [3] of a region's (or a change object's) box."""
    return (
        torch.tensor(region.box_min, dtype=torch.float64) + torch.tensor(region.box_max, dtype=torch.float64)
    ) / 2


def viewpoints(centre: Tensor, cameras: list[Camera], min_angle_deg: float) -> int:
    """How many distinct viewpoints `cameras` give of a point [3]: a camera whose ray to the point
    is within `min_angle_deg` of an earlier counted one adds none (0: every camera counts)."""
    if min_angle_deg <= 0:
        return len(cameras)
    rays: list[Tensor] = []
    limit = math.cos(math.radians(min_angle_deg))
    for cam in cameras:
        ray = centre - cam.center.to(torch.float64)
        ray = ray / ray.norm().clamp_min(1e-12)
        if all(float(ray @ other) < limit for other in rays):
            rays.append(ray)
    return len(rays)


def _too_few_views(centre: Tensor, names: list[str], cameras: dict[str, Camera], cfg: DetectConfig) -> bool:
    """Whether a change object at `centre` seen in the views `names` is too thinly seen: in fewer
    than `min_views` views (or than the batch has), or from fewer than `min_views` distinct
    viewpoints (`min_view_angle`) when the batch gives that many of `centre` (`viewpoints_of`).
    Both must hold, so a batch from a narrow arc still needs two views, and one with spread views
    needs two places."""
    views = [cameras[n] for n in names]
    if len(views) < min(cfg.min_views, len(cameras)):
        return True
    if 0 < cfg.one_viewpoint_views <= len(views):
        return False
    looking = list(cameras.values())
    if cfg.viewpoints_of == "in-frame":  # the views that see the place and those that have it in frame
        looking = views + [c for n, c in cameras.items() if n not in names and _in_frame(c, centre)]
    need = min(cfg.min_views, viewpoints(centre, looking, cfg.min_view_angle))
    return viewpoints(centre, views, cfg.min_view_angle) < need


def _in_front(camera: Camera, point: Tensor, depth: Tensor, margin: float) -> bool:
    """Whether a point [3] is in `camera`'s frame and not behind its baseline depth [H, W] there
    (deeper by more than `margin` of it; no surface there counts as in front)."""
    if not _in_frame(camera, point):
        return False
    uv, z = camera.project(point.reshape(1, 3).to(torch.float64))
    surface = float(depth[int(uv[0, 1]), int(uv[0, 0])])
    return surface <= 0 or float(z[0]) <= surface * (1 + margin)


def _in_frame(camera: Camera, point: Tensor) -> bool:
    """Whether a point [3] projects in front of `camera` and inside its image."""
    uv, z = camera.project(point.reshape(1, 3).to(torch.float64))
    u, v = float(uv[0, 0]), float(uv[0, 1])
    return float(z[0]) > 0 and 0 <= u < camera.width and 0 <= v < camera.height


def _fill_masks(results: list[ViewResult], masks: list[Tensor], components: list[tuple[Tensor, int]],
                shares: list[Tensor], all_regions: list[Region], active: list[int], cfg: DetectConfig,
                splits: list[dict[int, int]] | None = None, twins: dict[int, int] | None = None
                ) -> tuple[list[ChangeObject], dict[int, list[str]]]:  # fmt: skip
    """One pass of `_masks` with the regions `active` (indices into `all_regions`) and the second
    objects `twins` (region index -> object id; active regions only)."""
    regions = [all_regions[r] for r in active]
    twins = twins or {}
    twin_slot = {r: len(regions) + j for j, r in enumerate(twins)}  # owner value of each second object
    twin_label = {r: ADDITION if all_regions[r].label == REMOVAL else REMOVAL for r in twins}
    # Channel r: region r's Gaussians (kept ones for removals, all selected for additions).
    n_regions = len(all_regions)
    channels = [n_regions + r if all_regions[r].label == REMOVAL else r for r in active]
    seen: dict[int, list[str]] = {r.id: [] for r in regions} | {i: [] for i in twins.values()}
    views = zip(results, masks, components, shares, splits or [{}] * len(results), strict=True)
    for view, mask, (labels, count), all_shares, split in views:
        share = all_shares[..., channels]  # [H, W, len(active)]
        view.regions = []
        addition, removal = torch.zeros_like(mask), torch.zeros_like(mask)
        owner = torch.full(mask.shape, -1, dtype=torch.int64)
        for c in range(1, count + 1 if regions else 1):  # a component of M is kept when a region supports it
            comp = labels == c
            support = share[comp].mean(0)
            best = int(torch.argmax(support))
            if float(support[best]) < cfg.component_support:
                continue
            if split.get(c) in twins:  # voted against its region: the region's second object
                r = split[c]
                (removal if twin_label[r] == REMOVAL else addition)[comp] = True
                owner[comp] = twin_slot[r]
            else:
                (removal if regions[best].label == REMOVAL else addition)[comp] = True
                owner[comp] = best
        # A second object's pixels keep its label: no footprint within `removal_margin` of them.
        twin_area = dilate(owner >= len(regions), cfg.removal_margin) if twins else None
        for r, region in enumerate(regions):  # removal footprints complete what M missed
            if region.label == REMOVAL:
                footprint = share[..., r] >= cfg.mask_share
                if twin_area is not None:
                    footprint &= ~twin_area
                if cfg.footprint_reach >= 0:
                    footprint &= dilate(owner == r, cfg.footprint_reach)
                removal |= footprint
                owner[footprint & (owner < 0)] = r
        view.removal = removal
        view.addition = addition & ~dilate(removal, cfg.removal_margin)
        ids = torch.tensor([region.id for region in regions] + list(twins.values()) + [-1], dtype=torch.int64)
        view.owner = torch.where(view.change, ids[owner], -1)
        entries = [(r, region.id, region.label) for r, region in enumerate(regions)]
        entries += [(twin_slot[r], i, twin_label[r]) for r, i in twins.items()]
        for slot, oid, kind in entries:
            px = int((owner == slot).sum())
            if px:
                seen[oid].append(view.name)
                view.regions.append({"object": oid, "label": kind, "pixels": px})
    objects = [ChangeObject(r.id, r.label, r.box_min, r.box_max, r.retention,
                            len(r.kept) if r.label == REMOVAL else len(r.members), seen[r.id])
               for r in regions if seen[r.id]]  # fmt: skip
    for r, i in twins.items():  # deletes no Gaussians (not among the regions): its pixels are refitted
        region = all_regions[r]
        if seen[i]:
            objects.append(ChangeObject(i, twin_label[r], region.box_min, region.box_max, region.retention, 0,
                                        seen[i]))  # fmt: skip
    return objects, seen


def _refine_masks(results: list[ViewResult], photos: list[Tensor], objects: list[ChangeObject],
                  cfg: RefineConfig) -> list[ChangeObject]:  # fmt: skip
    """Cut every view's masks down to the pixels where its photo ([H, W, 3]) and render differ
    (`refine.differing_pixels`); owners, per-view region counts and the objects' views follow. An
    object left with no pixel in any view is dropped."""
    views_of: dict[int, list[str]] = {obj.id: [] for obj in objects}
    for view, photo in zip(results, photos, strict=True):
        keep = differing_pixels(photo, view.render, cfg, outside=~view.change)
        before = (view.addition, view.removal, view.owner)
        view.addition = view.addition & keep
        view.removal = view.removal & keep
        if view.owner is None:
            continue
        view.owner = torch.where(view.change, view.owner, -1)
        if cfg.hull_fill:
            _fill_hulls(view, *before)
        ids, counts = torch.unique(view.owner[view.owner >= 0], return_counts=True)
        pixels = dict(zip(ids.tolist(), counts.tolist(), strict=True))
        kept: dict[int, dict[str, object]] = {}
        for entry in view.regions:  # one entry per object (the hull may list an object twice)
            oid = int(entry["object"])  # type: ignore[call-overload]
            if oid in pixels and oid not in kept:
                kept[oid] = {**entry, "pixels": pixels[oid]}
        view.regions = list(kept.values())
        for oid in pixels:
            views_of.setdefault(oid, []).append(view.name)
    for obj in objects:
        obj.views = views_of[obj.id]
    return [obj for obj in objects if obj.views]


def _drop_thinly_seen(
    results: list[ViewResult], objects: list[ChangeObject], cfg: DetectConfig
) -> list[ChangeObject]:
    """The objects that still pass `_too_few_views` on the views they own pixels in; the others'
    pixels leave every view's masks, owners and regions."""
    cameras = {view.name: view.camera for view in results}
    dropped = {obj.id for obj in objects if _too_few_views(_box_centre(obj), obj.views, cameras, cfg)}
    return _drop_objects(results, objects, dropped)


def piece_shares(owner: Tensor, ids: list[int]) -> dict[int, float]:
    """Per object id in `ids` that owns pixels of `owner` ([H, W] int64 object ids, -1: none): the
    share of its pixels in its largest 8-connected piece."""
    present = set(torch.unique(owner[owner >= 0]).tolist())
    out = {}
    for oid in (i for i in ids if i in present):
        mine = owner == oid
        labels, _ = label(mine)
        out[oid] = float(torch.bincount(labels[mine]).max()) / int(mine.sum())
    return out


def _drop_scattered(
    results: list[ViewResult], objects: list[ChangeObject], min_share: float
) -> list[ChangeObject]:
    """`objects` without those whose largest piece holds less than `min_share` of their pixels in
    the median of the views they own pixels in (`DetectConfig.min_piece_share`)."""
    ids = [obj.id for obj in objects]
    shares: dict[int, list[float]] = {oid: [] for oid in ids}
    for view in results:
        if view.owner is not None:
            for oid, share in piece_shares(view.owner, ids).items():
                shares[oid].append(share)
    dropped = {oid for oid, s in shares.items() if s and statistics.median(s) < min_share}
    return _drop_objects(results, objects, dropped)


def _complete_removals(
    model: GaussianModel, results: list[ViewResult], objects: list[ChangeObject], cfg: DetectConfig
) -> None:
    """Add to each compact removal's masks (`DetectConfig.complete_removals`) the pixels of the
    views it owns pixels in where the baseline Gaussians inside its box render at least
    `complete_removal_share`; those pixels leave the addition masks and become its own."""
    means = model.means.detach().double()
    cameras = {view.name: view.camera for view in results}
    chosen = []
    for obj in objects:
        if obj.label != REMOVAL or not obj.views:
            continue
        lo = torch.tensor(obj.box_min, dtype=torch.float64)
        hi = torch.tensor(obj.box_max, dtype=torch.float64)
        centre = _box_centre(obj)
        distance = statistics.median(float((centre - cameras[n].center.double()).norm()) for n in obj.views)
        if float((hi - lo).max()) <= cfg.complete_removals * distance:
            chosen.append((obj, ((means >= lo) & (means <= hi)).all(1)))
    if not chosen:
        return
    values = torch.zeros(len(model), len(chosen), dtype=model.dtype)
    for k, (_, inside) in enumerate(chosen):
        values[inside, k] = 1.0
    for view in results:
        if not any(view.name in obj.views for obj, _ in chosen):
            continue
        share = render_values(model, view.camera, values, cfg.raster)[0]
        for k, (obj, _) in enumerate(chosen):
            if view.name not in obj.views:
                continue
            grown = share[..., k] >= cfg.complete_removal_share
            view.removal = view.removal | grown
            view.addition = view.addition & ~grown
            if view.owner is not None:
                view.owner = torch.where(grown, obj.id, view.owner)


def _drop_objects(
    results: list[ViewResult], objects: list[ChangeObject], dropped: set[int]
) -> list[ChangeObject]:
    """`objects` without the ids in `dropped`, whose pixels leave every view's masks, owners and regions."""
    if not dropped:
        return objects
    gone = torch.tensor(sorted(dropped), dtype=torch.int64)
    for view in results:
        if view.owner is None:
            continue
        lost = torch.isin(view.owner, gone)
        view.addition, view.removal = view.addition & ~lost, view.removal & ~lost
        view.owner = torch.where(lost, -1, view.owner)
        view.regions = [e for e in view.regions if int(e["object"]) not in dropped]  # type: ignore[call-overload]
    return [obj for obj in objects if obj.id not in dropped]


def _fill_hulls(view: ViewResult, addition: Tensor, removal: Tensor, owner: Tensor | None) -> None:
    """Give each object back the pixels it held before the refinement (`addition`, `removal`,
    `owner`: the view's masks then, [H, W]) that lie in the convex hull of what it kept."""
    assert view.owner is not None and owner is not None
    for oid in torch.unique(view.owner[view.owner >= 0]).tolist():
        kept = view.owner == oid
        back = in_convex_hull(kept, owner == oid) & ~kept
        view.addition = view.addition | (back & addition)
        view.removal = view.removal | (back & removal)
        view.owner = torch.where(back, oid, view.owner)


def _hull_additions(
    results: list[ViewResult],
    masks: list[Tensor],
    components: list[tuple[Tensor, int]],
    depths: list[Tensor],
    photos: list[Tensor],
    novelties: list[tuple[Tensor, Tensor]] | None,
    objects: list[ChangeObject],
    cfg: DetectConfig,
    points_of: dict[int, Tensor] | None = None,
) -> list[ChangeObject]:
    """Additions found by multi-view consistency among the components of M no region took (photos:
    per view [H, W, 3], novelties: per view (photo, render) novelty maps [H, W] or None; the voted
    direction cues read them). `points_of` receives each found object's hull points [P, 3]."""
    accepted: list[tuple[int, Tensor, Tensor, bool]] = []  # (view, component mask, hull points, removal?)
    s = cfg.hull_stride
    grown = [dilate(m, cfg.hull.grow_px) for m in masks]
    for k, (view, (labels, count), depth) in enumerate(zip(results, components, depths, strict=True)):
        others = [(r.camera, m) for j, (r, m) in enumerate(zip(results, grown, strict=True)) if j != k]
        other_depths = [d for j, d in enumerate(depths) if j != k]
        if not others:
            break
        owner = view.owner if view.owner is not None else torch.full_like(labels, -1)
        unit_rays = backproject(view.camera, torch.ones_like(depth))  # [H, W, 3] at depth 1, once per view
        centre = view.camera.center.to(unit_rays.dtype)
        sample_grid = grid(labels, s)
        for c in range(1, count + 1):
            comp = labels == c
            if bool((owner[comp] >= 0).any()):
                continue
            around = ring(comp, cfg.ring_width) & (depth > 0)
            if not bool(around.any()):
                continue
            surface = float(depth[around].median())
            pick = comp & sample_grid
            if not bool(pick.any()):
                continue
            points = centre + surface * (unit_rays[pick] - centre)  # on the surface's depth
            best, score, seen = hull_search(view.camera, points, others, cfg.hull, other_depths)
            z = view.camera.project(best)[1]
            if (float(score.median()) >= cfg.hull_support and float(seen.median()) >= cfg.hull_min_seen
                    and float(z.median()) < surface * (1 - cfg.depth_step)):  # fmt: skip
                if cfg.direction in VOTED_DIRECTIONS:
                    novelty = novelties[k] if novelties is not None else None
                    vote = direction_vote(comp, masks[k], photos[k], view.render, depth, cfg, novelty)
                    gone = vote is not None and vote > 0
                else:
                    inside = depth[comp]
                    inside = inside[inside > 0]
                    # The depth cue: an object the baseline still renders stands in front of its
                    # surroundings (a removal); behind an added one it shows the background.
                    gone = len(inside) > 0 and (surface - float(inside.median())) / surface > cfg.depth_step
                accepted.append((k, comp, best, gone))
    if not accepted:
        return []
    points = torch.cat([p for _, _, p, _ in accepted])
    scale = float(torch.cat([results[k].camera.project(p)[1] for k, _, p, _ in accepted]).median())
    groups = cluster(points, cfg.regions.voxel_fraction * scale * cfg.hull_cluster_cells)
    sizes = torch.tensor([len(p) for _, _, p, _ in accepted])
    part_of = torch.repeat_interleave(torch.arange(len(accepted)), sizes)
    next_id = max([o.id for o in objects], default=-1) + 1
    cameras = {view.name: view.camera for view in results}
    found = []
    for g in torch.unique(groups).tolist():
        parts = sorted(set(part_of[groups == g].tolist()))
        views = sorted({accepted[i][0] for i in parts})
        member = points[groups == g]
        centre = (member.min(0).values + member.max(0).values).double() / 2
        if _too_few_views(centre, [results[k].name for k in views], cameras, cfg):
            continue
        removal_px = sum(int(accepted[i][1].sum()) for i in parts if accepted[i][3])
        total_px = sum(int(accepted[i][1].sum()) for i in parts)
        kind = REMOVAL if 2 * removal_px > total_px else ADDITION
        obj = ChangeObject(next_id, kind, member.min(0).values.tolist(), member.max(0).values.tolist(),
                           0.0, 0, [results[k].name for k in views])  # fmt: skip
        for i in parts:
            k, comp = accepted[i][0], accepted[i][1]
            view = results[k]
            if kind == REMOVAL:
                px = comp
                view.removal = view.removal | px
            else:
                px = comp & ~dilate(view.removal, cfg.removal_margin)
                view.addition = view.addition | px
            assert view.owner is not None
            view.owner = torch.where(px, next_id, view.owner)
            view.regions.append({"object": next_id, "label": kind, "pixels": int(px.sum())})
        found.append(obj)
        if points_of is not None:
            points_of[obj.id] = member
        next_id += 1
    return found


def _complete_additions(results: list[ViewResult], photos: list[Tensor], objects: list[ChangeObject],
                        points_of: dict[int, Tensor], cfg: DetectConfig, masks: list[Tensor] | None = None,
                        depths: list[Tensor] | None = None) -> None:  # fmt: skip
    """Grow each addition's mask in the views where it owns pixels over the pixels where the photo
    ([H, W, 3]) differs from the render (`refine.differing_pixels`) inside the image box of its
    hull points ([P, 3] in `points_of`, between the `complete_quantile` quantiles, grown by
    `complete_margin` px): the connected parts of that set that touch its mask. A view's mask
    holds the part of a new object that differs most (the lit side of a ball); the hull points of
    all views bound the rest. With `complete_unowned_views`, `masks` (M, per view [H, W] bool) and
    `depths` (the baseline's, per view [H, W]), a view where the object owns nothing but its box
    centre is in front of the baseline's surface starts from the free pixels of M in the box."""
    q = cfg.complete_quantile
    for k, (view, photo) in enumerate(zip(results, photos, strict=True)):
        if view.owner is None:
            continue
        differs = differing_pixels(photo, view.render, cfg.refine, outside=~view.change)
        for obj in objects:
            own = view.owner == obj.id
            unowned = not bool(own.any())
            if unowned and not (cfg.complete_unowned_views and masks is not None and depths is not None):
                continue
            pts = points_of[obj.id].double()
            lo, hi = torch.quantile(pts, q, dim=0), torch.quantile(pts, 1 - q, dim=0)
            corners = torch.stack([torch.where(torch.tensor(bits, dtype=torch.bool), hi, lo)
                                   for bits in itertools.product((False, True), repeat=3)])  # fmt: skip
            uv, z = view.camera.project(corners)
            if not bool((z > 0).all()):
                continue
            m = cfg.complete_margin
            u0, v0 = (uv.min(0).values - m).floor().long().tolist()
            u1, v1 = (uv.max(0).values + m).ceil().long().tolist()
            box = torch.zeros_like(own)
            box[max(v0, 0) : max(v1 + 1, 0), max(u0, 0) : max(u1 + 1, 0)] = True
            if unowned:
                assert masks is not None and depths is not None
                if not _in_front(view.camera, (lo + hi) / 2, depths[k], cfg.hull.occlusion_margin):
                    continue
                own = masks[k] & box & ~view.removal & (view.owner < 0)
                if not bool(own.any()):
                    continue
                view.regions.append({"object": obj.id, "label": ADDITION, "pixels": int(own.sum())})
                obj.views.append(view.name)
                view.addition = view.addition | own
                view.owner = torch.where(own, obj.id, view.owner)
            candidate = (box & differs & ~view.removal & (view.owner < 0)) | own
            labels, _ = label(candidate)
            touching = torch.unique(labels[own])
            grown = torch.isin(labels, touching[touching > 0]) & ~own
            view.addition = view.addition | grown
            view.owner = torch.where(grown, obj.id, view.owner)
