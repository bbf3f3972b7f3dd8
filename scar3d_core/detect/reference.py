"""Baseline photos warped into a post view: a sharper stand-in for the render where nothing changed.

A CPU-trained 3DGS renders textured surfaces softly (needle-like splats, lost detail), so the
render differs from a photo in unchanged textured areas almost as much as at a small changed
object. The baseline's own photos carry that detail. For a post view with the baseline's
rendered depth, each pixel is back-projected and looked up in a nearby baseline photo; the
lookup is valid where the point is in that photo, in front of nothing else there (its depth
agrees with the baseline's depth rendered at the photo's camera) and both depths are of opaque
surfaces. Where the scene changed, the warped photo still shows the old content -- the baseline
geometry places the removed object, or the background behind the added one -- so the change
stays visible, while texture the render blurred now matches.

The difference (`detect.py`) compares the post photo with the render and with each warped
photo (the render filling invalid pixels) and keeps, per pixel, the smallest signed distance:
a pixel is unchanged when any reference explains it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import torch
import torch.nn.functional as F
from torch import Tensor

from scar3d_core.detect.components import dilate
from scar3d_core.render import RenderOutput, rasterize
from scar3d_core.render.config import RasterConfig
from scar3d_core.scene.bundle import Bundle
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel
from scar3d_core.scene.imageio import load_image


@dataclass(frozen=True)
class ReferenceConfig:
    """Which baseline photos are warped into a post view, and where a warp is trusted."""

    views: int = 0
    """Baseline photos warped into each post view (0: compare with the render only, the paper)."""
    depth_tolerance: float = 0.05
    """A warped pixel is valid where its depth in the photo's camera agrees with the baseline depth
    rendered there within this fraction (occlusion test)."""
    min_alpha: float = 0.5
    """... and where the render is this opaque in both views (expected depth is meaningful)."""
    max_angle_deg: float = 45.0
    """Photos whose viewing direction differs from the post view's by more than this are not used."""
    score_stride: int = 8
    """Photos are ranked on every this-many-th pixel of the post view."""
    in_front: bool = False
    """A warped pixel is also valid where its point stands in front of the photo's baseline
    surface, not only on it (the candidate depths of `ConsistencyConfig.depths`, which look for a
    surface the baseline lacks)."""


@dataclass
class BaselinePhotos:
    """The baseline's photos with their cameras (bundle frame), read on first use."""

    cameras: list[Camera]
    load: Callable[[Camera], Tensor]
    """Reads the photo [h, w, 3] in [0, 1] of a camera."""
    _cache: dict[int, Tensor] = field(default_factory=dict, repr=False)

    def photo(self, index: int) -> Tensor:
        if index not in self._cache:
            self._cache[index] = self.load(self.cameras[index])
        return self._cache[index]

    @classmethod
    def from_pairs(cls, pairs: list[tuple[Camera, Tensor]]) -> BaselinePhotos:
        photos = {cam.name: photo for cam, photo in pairs}
        return cls([cam for cam, _ in pairs], lambda cam: photos[cam.name])

    @classmethod
    def of_bundle(cls, bundle: Bundle) -> BaselinePhotos:
        return cls(list(bundle.cameras), lambda cam: load_image(bundle.image_path(cam.name)))


def surface_depth(render: RenderOutput) -> Tensor:
    """[H, W] the depth where transmittance crosses 0.5 when the backend gives it, else the expected
    depth. Faint splats in front of a surface (floaters, which training puts near its own
    cameras) pull the expected depth forward by ~15% on CPU-trained rooms; the median is not."""
    return render.median_depth if render.median_depth is not None else render.depth


def backproject(camera: Camera, depth: Tensor) -> Tensor:
    """World points [H, W, 3] of the pixels of `camera` at camera-space depth [H, W]."""
    h, w = depth.shape
    dtype = depth.dtype
    v, u = torch.meshgrid(torch.arange(h, dtype=dtype), torch.arange(w, dtype=dtype), indexing="ij")
    x = (u + 0.5 - camera.cx) / camera.fx * depth  # pixel centres, COLMAP convention
    y = (v + 0.5 - camera.cy) / camera.fy * depth
    p_cam = torch.stack([x, y, depth], dim=-1)
    pose = camera.world_from_cam.to(dtype)
    return p_cam @ pose[:3, :3].T + pose[:3, 3]


def rank_references(post: Camera, points: Tensor, valid: Tensor, candidates: list[Camera],
                    config: ReferenceConfig) -> list[int]:  # fmt: skip
    """Indices of the `config.views` candidate cameras that see most of the post view's surface.

    Args:
        points: [H, W, 3] world points of the post view's pixels; valid: [H, W] bool.
    """
    s = config.score_stride
    pts = points[::s, ::s][valid[::s, ::s]]
    if len(pts) == 0 or config.views <= 0:
        return []
    forward = post.rotation[2].to(pts.dtype)
    min_cos = torch.cos(torch.deg2rad(torch.tensor(config.max_angle_deg, dtype=pts.dtype)))
    scores = []
    for cam in candidates:
        if float(cam.rotation[2].to(pts.dtype) @ forward) < min_cos:
            scores.append(-1.0)
            continue
        uv, z = cam.project(pts)
        u, v = uv[:, 0], uv[:, 1]
        inside = (z > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        scores.append(float(inside.double().mean()))
    order = sorted(range(len(candidates)), key=lambda i: -scores[i])
    return [i for i in order[: config.views] if scores[i] > 0]


def warp(points: Tensor, valid: Tensor, camera: Camera, photo: Tensor, depth: Tensor, alpha: Tensor,
         config: ReferenceConfig) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Look the post view's points up in a baseline photo.

    Args:
        points: [H, W, 3] world points of the post pixels; valid: [H, W] bool where they are opaque.
        camera, photo [h, w, 3]: the baseline photo; depth, alpha [h, w]: the baseline rendered there.
    Returns:
        warped [H, W, 3] (bilinear samples of the photo) and ok [H, W] bool (the occlusion test passed).
    """
    hh, ww = points.shape[:2]
    uv, z = camera.project(points.reshape(-1, 3))
    grid = torch.stack([uv[:, 0] / camera.width * 2 - 1, uv[:, 1] / camera.height * 2 - 1], dim=-1)
    grid = grid.reshape(1, hh, ww, 2).float()

    def sample(image: Tensor, mode: str) -> Tensor:  # image [h, w, C] -> [H, W, C]
        chw = image.permute(2, 0, 1)[None].float()
        out = F.grid_sample(chw, grid, mode=mode, padding_mode="border", align_corners=False)
        return out[0].permute(1, 2, 0)

    inside = (grid[0, ..., 0].abs() < 1) & (grid[0, ..., 1].abs() < 1) & (z.reshape(hh, ww) > 0)
    seen_depth = sample(depth[..., None], "nearest")[..., 0].to(z.dtype)
    seen_alpha = sample(alpha[..., None], "nearest")[..., 0]
    zz = z.reshape(hh, ww)
    agrees = (zz - seen_depth).abs() <= config.depth_tolerance * zz
    if config.in_front:
        agrees |= zz <= seen_depth * (1 + config.depth_tolerance)
    ok = valid & inside & agrees & (seen_alpha >= config.min_alpha)
    return sample(photo, "bilinear"), ok


def reference_images(
    model: GaussianModel,
    post: Camera,
    depth: Tensor,
    alpha: Tensor,
    baseline: BaselinePhotos | None,
    config: ReferenceConfig,
    raster: RasterConfig | None = None,
    renders: dict[int, tuple[Tensor, Tensor]] | None = None,
) -> list[tuple[Tensor, Tensor]]:
    """Warped baseline photos for one post view.

    Args:
        depth, alpha: [H, W] the baseline's surface depth (`surface_depth`) and alpha at `post`.
        baseline: the baseline's photos and cameras, in the bundle's frame (None: no references).
        renders: a cache of the baseline's (surface depth, alpha) [h, w] at each photo index,
            filled here; pass one dict to the calls of one batch so each photo renders once.
    Returns:
        up to `config.views` pairs (warped [H, W, 3], ok [H, W] bool).
    """
    if config.views <= 0 or baseline is None or not baseline.cameras:
        return []
    valid = (alpha >= config.min_alpha) & (depth > 0)
    points = backproject(post, depth.double())
    chosen = rank_references(post, points, valid, baseline.cameras, config)
    return [warp(points, valid, *photo_view(model, baseline, i, raster, renders), config) for i in chosen]


def photo_view(
    model: GaussianModel,
    baseline: BaselinePhotos,
    index: int,
    raster: RasterConfig | None = None,
    renders: dict[int, tuple[Tensor, Tensor]] | None = None,
) -> tuple[Camera, Tensor, Tensor, Tensor]:
    """One baseline photo as `warp` reads it: (camera at the photo's size, photo [h, w, 3], the
    baseline's surface depth and alpha [h, w] rendered there; kept in `renders` by index)."""
    cam, photo = baseline.cameras[index], baseline.photo(index)
    if photo.shape[:2] != (cam.height, cam.width):
        cam = cam.scaled(photo.shape[1], photo.shape[0])
    if renders is None or index not in renders:
        with torch.no_grad():
            ren = rasterize(model, cam, config=raster)
        seen = (surface_depth(ren).double(), ren.alpha)
        if renders is not None:
            renders[index] = seen
    else:
        seen = renders[index]
    return cam, photo, seen[0], seen[1]


@dataclass(frozen=True)
class SupportConfig:
    """Change masks only where the baseline's photos saw the surface (`SupportCounter`).

    A CPU-trained 3DGS is soft and often wrong where its photos barely saw the scene (under a
    table, the floor at a camera's feet): a post photo differs from the render there without
    any change. Measured on room0_rotate1 (1500-iteration baseline, twentieth session): 95-100% of
    the false pixels of the 2D masks M lay where fewer than two of the four baseline photos
    nearest each post view see the surface, against 0-1 pixels of the changed objects.
    """

    enabled: bool = False
    """True: M is kept only where supported. Off by default: on room0's mixed4 (twentieth session)
    it cut 71-83% of the true pixels of M (an inserted ball on the floor: the points behind it, at
    the post view's baseline depth, stand behind the baseline's surface in all 21 photos that have
    them in frame, at 0.42-0.86 of their depth: the soft geometry fails the depth test); F1 0.350
    -> 0.039 (room0_rotate1 0.292 -> 0.265, room0_insert1 0.000 both)."""
    views: int = 4
    """Baseline photos looked at per post view (those that see most of its surface, `rank_references`)."""
    min_views: int = 2
    """A pixel of M is kept where at least this many of them see its surface: it projects into
    the photo, in front of the baseline's depth there (`ReferenceConfig.depth_tolerance`), on
    opaque splats (`ReferenceConfig.min_alpha`)."""
    grow_px: int = 2
    """The supported area is grown by this many pixels (a changed object's own outline, whose
    depth jumps, must not be cut)."""


class SupportCounter:
    """Per post view, how many nearby baseline photos see each pixel's surface. The baseline is
    rendered once per baseline photo used (kept for the batch)."""

    def __init__(self, model: GaussianModel, baseline: BaselinePhotos, reference: ReferenceConfig,
                 config: SupportConfig, raster: RasterConfig | None = None) -> None:  # fmt: skip
        self.model, self.baseline, self.reference, self.config, self.raster = (
            model, baseline, reference, config, raster,
        )  # fmt: skip
        self._renders: dict[int, tuple[Camera, Tensor, Tensor]] = {}

    def _render(self, index: int) -> tuple[Camera, Tensor, Tensor]:
        """(camera, surface depth [h, w] float64, alpha [h, w]) of the baseline at photo `index`."""
        if index not in self._renders:
            cam = self.baseline.cameras[index]
            with torch.no_grad():
                out = rasterize(self.model, cam, config=self.raster)
            self._renders[index] = (cam, surface_depth(out).double(), out.alpha)
        return self._renders[index]

    def counts(self, post: Camera, depth: Tensor, alpha: Tensor) -> Tensor:
        """[H, W] int64: the baseline photos (of the `config.views` ranked) that see each pixel's
        surface; depth, alpha: [H, W] the baseline's surface depth and alpha at `post`."""
        valid = (alpha >= self.reference.min_alpha) & (depth > 0)
        points = backproject(post, depth.double())
        ranking = replace(self.reference, views=self.config.views)
        count = torch.zeros(depth.shape, dtype=torch.int64)
        for i in rank_references(post, points, valid, self.baseline.cameras, ranking):
            cam, seen_depth, seen_alpha = self._render(i)
            count += seen_by(points, valid, cam, seen_depth, seen_alpha, self.reference).to(torch.int64)
        return count

    def supported(self, post: Camera, depth: Tensor, alpha: Tensor) -> Tensor:
        """[H, W] bool: where at least `min_views` photos see the surface, grown by `grow_px`."""
        ok = self.counts(post, depth, alpha) >= self.config.min_views
        return dilate(ok, self.config.grow_px)


def seen_by(points: Tensor, valid: Tensor, camera: Camera, depth: Tensor, alpha: Tensor,
            config: ReferenceConfig) -> Tensor:  # fmt: skip
    """[H, W] bool: the points [H, W, 3] (where `valid`) that `camera` sees: inside its frame, not
    behind its rendered depth [h, w] (within `depth_tolerance`), where its alpha [h, w] is opaque.
    The occlusion test of `warp`, without sampling a photo."""
    hh, ww = points.shape[:2]
    uv, z = camera.project(points.reshape(-1, 3))
    u, v = uv[:, 0].reshape(hh, ww), uv[:, 1].reshape(hh, ww)
    z = z.reshape(hh, ww)
    inside = (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height) & (z > 0)
    ui = u.clamp(0, camera.width - 1).floor().to(torch.int64)  # the nearest pixel, as warp's lookup
    vi = v.clamp(0, camera.height - 1).floor().to(torch.int64)
    there, opaque = depth[vi, ui].to(z.dtype), alpha[vi, ui]
    agrees = (z - there).abs() <= config.depth_tolerance * z
    return valid & inside & agrees & (opaque >= config.min_alpha)
