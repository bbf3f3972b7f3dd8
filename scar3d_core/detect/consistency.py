"""Change objects the baseline's own photos explain: a render error, not a change.

Where the baseline renders a viewpoint badly (post views closer or lower than its photos: smears,
needle-like splats, ghosts of thin objects) the render differs from the photo as much as a real
change does, and such a difference can agree across a few nearby post views. The baseline's photos
tell the two apart where its geometry is right: a post pixel of an unchanged surface looks, through
the baseline's depth, like the baseline photos that saw that surface; the pixel of an added object
shows something the baseline photos do not show at that place (the surface behind it), and the
pixel of a removed one shows the background where the photos show the object.

`explained_pixels` warps the nearest baseline photos into a post view (`reference.warp`, with its
occlusion test; with `ConsistencyConfig.depths` at several depths along each ray) and marks the
pixels whose colour most of those photos show within a small search window; `object_evidence`
counts them per change object, and detection drops the objects most of whose judged pixels are
explained.
Where the baseline's depth is wrong the warped photos differ from the post photo, so nothing is
explained and nothing dropped: the test can only remove objects, and only where the photos agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch
import torch.nn.functional as F
from torch import Tensor

from scar3d_core.detect.reference import (
    BaselinePhotos,
    ReferenceConfig,
    backproject,
    photo_view,
    rank_references,
    surface_depth,
    warp,
)
from scar3d_core.render import rasterize
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel


@dataclass(frozen=True)
class ConsistencyConfig:
    """Dropping change objects that the baseline's photos explain (`detect/consistency.py`)."""

    enabled: bool = False
    """Off: every object the 3D stages found stays (the behaviour until the twenty-fifth session)."""
    reference: ReferenceConfig = field(default_factory=lambda: ReferenceConfig(views=4))
    """Which baseline photos are warped into each post view and the occlusion test of the warp."""
    depths: int = 1
    """Depths tried along each pixel's ray: 1, the baseline's surface there only; more, also
    evenly between `near` and 1 times it (the points in front of the surface, where an object the
    baseline renders as a faint ghost or a smear stands). A pixel is explained at any of them."""
    near: float = 0.5
    """The nearest candidate depth, as a fraction of the baseline's surface depth."""
    search_px: int = 2
    """A warped photo may be off by this many pixels (pose and depth error): each pixel takes the
    smallest difference over the shifts within this radius."""
    blur: int = 1
    """Photo and warped photos are averaged over a (2 r + 1) square first (noise, aliasing)."""
    tolerance: float = 0.06
    """A reference explains a pixel when their mean absolute colour difference (RGB in [0, 1],
    after the gain match) is below this."""
    min_references: int = 2
    """A pixel is judged where at least this many warped photos pass the occlusion test; it is
    explained when more than half of them explain it."""
    match_gain: bool = True
    """Scale each warped photo per channel by mean(post photo) / mean(warped) over the valid
    pixels outside every change mask (a change of light or exposure between baseline and batch)."""
    min_gain_pixels: int = 100
    """With fewer such pixels the warped photo is compared as it is."""
    max_explained: float = 0.5
    """An object is dropped when more than this share of its judged pixels is explained ..."""
    min_judged: float = 0.3
    """... and at least this share of its pixels (over every view) could be judged."""


def _shifted_min(diff_of: Tensor, photo: Tensor, radius: int) -> Tensor:
    """[H, W] the smallest mean absolute difference between `photo` and `diff_of` shifted by up
    to `radius` px (both [H, W, 3]; shifted-in borders repeat the edge)."""
    h, w, _ = photo.shape
    padded = F.pad(diff_of.permute(2, 0, 1)[None], (radius,) * 4, mode="replicate")[0].permute(1, 2, 0)
    best = torch.full((h, w), float("inf"), dtype=photo.dtype)
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            d = (padded[dy : dy + h, dx : dx + w] - photo).abs().mean(-1)
            best = torch.minimum(best, d)
    return best


def _box(image: Tensor, radius: int) -> Tensor:
    """[H, W, C] averaged over a (2 r + 1) square (edges: the mean of what is inside)."""
    if radius <= 0:
        return image
    chw = image.permute(2, 0, 1)[None]
    mean = F.avg_pool2d(chw, 2 * radius + 1, stride=1, padding=radius, count_include_pad=False)
    return mean[0].permute(1, 2, 0)


def _gain(photo: Tensor, warped: Tensor, use: Tensor, cfg: ConsistencyConfig) -> Tensor:
    """[3] per-channel mean(photo) / mean(warped) over `use` ([H, W] bool); ones when off or too few."""
    if not cfg.match_gain or int(use.sum()) < cfg.min_gain_pixels:
        return torch.ones(3, dtype=photo.dtype)
    return photo[use].mean(0) / warped[use].mean(0).clamp_min(1e-3)


def explained_pixels(photo: Tensor, references: list[list[tuple[Tensor, Tensor]]], outside: Tensor,
                     cfg: ConsistencyConfig) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Which pixels of a post photo the warped baseline photos explain.

    Args:
        photo: [H, W, 3] the post photo in [0, 1].
        references: per candidate depth, (warped [H, W, 3], ok [H, W] bool) per baseline photo
            (`reference.warp`), the same photos at every depth; the first depth's set the gains.
        outside: [H, W] bool, the pixels no change mask holds (they set each reference's gain).
    Returns:
        judged [H, W] bool (at some depth at least `min_references` references valid) and
        explained [H, W] bool (at some depth more than half of the valid ones within `tolerance`).
    """
    p = _box(photo.double(), cfg.blur)
    judged = torch.zeros(photo.shape[:2], dtype=torch.bool)
    explained = torch.zeros_like(judged)
    first = references[0] if references else []
    gains = [_gain(photo.double(), w.double(), ok & outside, cfg) for w, ok in first]
    for at_depth in references:
        valid = torch.zeros(photo.shape[:2], dtype=torch.int64)
        agree = torch.zeros_like(valid)
        for (warped, ok), gain in zip(at_depth, gains, strict=True):
            w = (warped.double() * gain).clamp(0, 1)
            close = _shifted_min(_box(w, cfg.blur), p, cfg.search_px) < cfg.tolerance
            valid += ok.long()
            agree += (ok & close).long()
        here = valid >= max(cfg.min_references, 1)
        judged |= here
        explained |= here & (2 * agree > valid)
    return judged, explained


def explained_pixels_reference(photo: Tensor, references: list[list[tuple[Tensor, Tensor]]], outside: Tensor,
                               cfg: ConsistencyConfig) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Pixel by pixel `explained_pixels` (the test's reference): gains, boxes and shifts in loops."""
    h, w, _ = photo.shape
    p = photo.double()

    def box(img: Tensor, y: int, x: int) -> Tensor:
        ys = range(max(0, y - cfg.blur), min(h, y + cfg.blur + 1))
        xs = range(max(0, x - cfg.blur), min(w, x + cfg.blur + 1))
        return torch.stack([img[yy, xx] for yy in ys for xx in xs]).mean(0)

    gains = []
    for warped, ok in references[0] if references else []:
        use = ok & outside
        gain = torch.ones(3, dtype=torch.float64)
        if cfg.match_gain and int(use.sum()) >= cfg.min_gain_pixels:
            for c in range(3):
                num = sum(float(p[y, x, c]) for y in range(h) for x in range(w) if use[y, x])
                den = sum(float(warped[y, x, c]) for y in range(h) for x in range(w) if use[y, x])
                gain[c] = num / max(den, 1e-3 * int(use.sum()))
        gains.append(gain)
    judged = torch.zeros(h, w, dtype=torch.bool)
    explained = torch.zeros(h, w, dtype=torch.bool)
    for at_depth in references:
        gained = [((wd.double() * g).clamp(0, 1), ok) for (wd, ok), g in zip(at_depth, gains, strict=True)]
        for y in range(h):
            for x in range(w):
                valid = agree = 0
                for wd, ok in gained:
                    if not ok[y, x]:
                        continue
                    valid += 1
                    target = box(p, y, x)
                    best = float("inf")
                    for dy in range(-cfg.search_px, cfg.search_px + 1):
                        for dx in range(-cfg.search_px, cfg.search_px + 1):
                            yy, xx = min(max(y + dy, 0), h - 1), min(max(x + dx, 0), w - 1)
                            best = min(best, float((box(wd, yy, xx) - target).abs().mean()))
                    agree += best < cfg.tolerance
                if valid >= max(cfg.min_references, 1):
                    judged[y, x] = True
                    explained[y, x] |= 2 * agree > valid
    return judged, explained


@dataclass(frozen=True)
class ObjectEvidence:
    """How much of one change object the baseline's photos explain, over every view it owns pixels in."""

    pixels: int
    judged: int
    explained: int

    @property
    def judged_share(self) -> float:
        return self.judged / self.pixels if self.pixels else 0.0

    @property
    def explained_share(self) -> float:
        return self.explained / self.judged if self.judged else 0.0

    def drops(self, cfg: ConsistencyConfig) -> bool:
        return self.judged_share >= cfg.min_judged and self.explained_share > cfg.max_explained


def object_evidence(model: GaussianModel, views: list[tuple[str, Camera, Tensor, Tensor, Tensor]],
                    baseline: BaselinePhotos, cfg: ConsistencyConfig,
                    raster: RasterConfig | None = None) -> dict[int, ObjectEvidence]:  # fmt: skip
    """Per change object id its `ObjectEvidence`.

    Args:
        views: per post view (name, camera, photo [H, W, 3], owner [H, W] int64 (the object id of
            each masked pixel, -1 elsewhere), change [H, W] bool (every change mask of the view)).
        baseline: the baseline's photos, warped into each view that holds an object.
    """
    counts: dict[int, list[int]] = {}
    renders: dict[int, tuple[Tensor, Tensor]] = {}  # each baseline photo rendered once per batch
    candidates = [(1.0, cfg.reference)]  # (fraction of the surface depth, how its warps are trusted)
    if cfg.depths > 1:
        swept = replace(cfg.reference, in_front=True)
        step = (1.0 - cfg.near) / (cfg.depths - 1)
        candidates += [(cfg.near + k * step, swept) for k in range(cfg.depths - 1)]
    for _, camera, photo, owner, change in views:
        ids = torch.unique(owner[owner >= 0])
        if len(ids) == 0:
            continue
        with torch.no_grad():
            out = rasterize(model, camera, config=raster)
        surface = surface_depth(out).double()
        valid = (out.alpha >= cfg.reference.min_alpha) & (surface > 0)
        points = backproject(camera, surface)
        chosen = rank_references(camera, points, valid, baseline.cameras, cfg.reference)
        looked = [photo_view(model, baseline, i, raster, renders) for i in chosen]
        refs = [[warp(backproject(camera, surface * f), valid, *seen, ref) for seen in looked]
                for f, ref in candidates]  # fmt: skip
        judged, explained = explained_pixels(photo, refs, ~change, cfg)
        for oid in ids.tolist():
            own = owner == oid
            c = counts.setdefault(oid, [0, 0, 0])
            c[0] += int(own.sum())
            c[1] += int((own & judged).sum())
            c[2] += int((own & explained).sum())
    return {oid: ObjectEvidence(*c) for oid, c in counts.items()}
