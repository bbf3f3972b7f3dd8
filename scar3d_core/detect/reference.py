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
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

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
    ok = valid & inside & agrees & (seen_alpha >= config.min_alpha)
    return sample(photo, "bilinear"), ok


def reference_images(model: GaussianModel, post: Camera, depth: Tensor, alpha: Tensor,
                     baseline: BaselinePhotos | None, config: ReferenceConfig,
                     raster: RasterConfig | None = None) -> list[tuple[Tensor, Tensor]]:  # fmt: skip
    """Warped baseline photos for one post view.

    Args:
        depth, alpha: [H, W] the baseline's surface depth (`surface_depth`) and alpha at `post`.
        baseline: the baseline's photos and cameras, in the bundle's frame (None: no references).
    Returns:
        up to `config.views` pairs (warped [H, W, 3], ok [H, W] bool).
    """
    if config.views <= 0 or baseline is None or not baseline.cameras:
        return []
    valid = (alpha >= config.min_alpha) & (depth > 0)
    points = backproject(post, depth.double())
    chosen = rank_references(post, points, valid, baseline.cameras, config)
    out = []
    for i in chosen:
        cam, photo = baseline.cameras[i], baseline.photo(i)
        if photo.shape[:2] != (cam.height, cam.width):
            cam = cam.scaled(photo.shape[1], photo.shape[0])
        with torch.no_grad():
            ren = rasterize(model, cam, config=raster)
        out.append(warp(points, valid, cam, photo, surface_depth(ren).double(), ren.alpha, config))
    return out
