"""Change masks at cameras that took no photo: the batch's change objects seen from anywhere.

Detection labels the pixels of the photos it was given. A user may want the same changes at
another camera: a baseline photo's, a dashboard's fixed viewpoint, a held-out view. The change
objects hold what is needed:

- **Removals** with baseline Gaussians (the voted, pruned region): the share of each pixel those
  Gaussians render in the baseline, occlusion included, at least `DetectConfig.mask_share` -- the
  same rule as a removal's footprint in the batch's own views.
- **Everything else** (additions, which have no baseline Gaussians, and removals found by the
  hull search): the object's visual hull. A target pixel belongs to object j when some point
  along its ray, in front of the baseline surface at that pixel, falls inside object j's pixels
  in at least `support` of the batch views that see the point (and in at least `min_seen` of
  them). "See" includes occlusion: the point must not lie behind the baseline surface that view
  renders there.

The hull of a few views is wider than the object where those views look from one side; the
depth limit (in front of the target's surface) bounds it from behind.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from scar3d_core.detect.reference import backproject, surface_depth
from scar3d_core.detect.regions import REMOVAL
from scar3d_core.render import rasterize, render_values
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel

if TYPE_CHECKING:
    from scar3d_core.detect.detect import DetectConfig, DetectionResult, ViewResult


@dataclass(frozen=True)
class TargetConfig:
    """Masks at extra target cameras (`target_masks`)."""

    depths: int = 48
    """Candidate points per target ray, evenly between `near` and 1 - `front` times the surface depth."""
    near: float = 0.2
    """Nearest candidate, as a fraction of the baseline's surface depth at the target pixel."""
    front: float = 0.03
    """Candidates stand at least this fraction of the surface depth in front of the surface (a
    point on the surface behind an added object falls inside its masks in the views it hides it from)."""
    support: float = 0.6
    """A candidate belongs to an object when at least this share of the batch views that see it
    have it among the object's pixels (a view that sees it elsewhere votes against) ..."""
    min_seen: int = 3
    """... and at least this many batch views see it, or all that observed the object when fewer
    did, but never under 2 (one view gives no depth; two give a wide hull)."""
    occlusion: float = 0.05
    """A batch view sees a candidate when its depth there is at most 1 + this times the depth the
    baseline renders at that pixel."""
    chunk: int = 16384
    """Target rays processed at once (memory: chunk x depths x objects)."""


@dataclass
class TargetMasks:
    """Masks of one target camera."""

    name: str
    camera: Camera
    addition: Tensor  # [H, W] bool
    removal: Tensor  # [H, W] bool
    owner: Tensor  # [H, W] int64: the change object id of each masked pixel, -1 elsewhere
    render: Tensor  # [H, W, 3] the baseline rendered at the camera
    regions: list[dict[str, object]]  # per object seen here: {'object', 'label', 'pixels'}

    @property
    def change(self) -> Tensor:
        return self.addition | self.removal


def target_masks(
    model: GaussianModel,
    detection: DetectionResult,
    cameras: list[Camera],
    config: DetectConfig | None = None,
) -> list[TargetMasks]:
    """Addition and removal masks of `detection`'s change objects at each of `cameras`.

    Args:
        model: the baseline the detection ran on (N Gaussians; removal regions index into it).
        detection: a full-method result whose batch views carry `owner` and `depth` [H, W] maps.
        cameras: the target cameras, in the baseline's frame; any size.
        config: the detection's settings: `targets`, `mask_share` (removal footprints), `raster`.
    Returns:
        one TargetMasks per camera, in order.
    """
    from scar3d_core.detect.detect import DetectConfig

    det_cfg = config or DetectConfig()
    cfg, raster = det_cfg.targets, det_cfg.raster
    regions = {r.id: r for r in detection.regions}
    footprint = [o for o in detection.objects
                 if o.label == REMOVAL and o.id in regions and len(regions[o.id].kept)]  # fmt: skip
    hulls = [o for o in detection.objects if o not in footprint]
    batch = [v for v in detection.views if v.owner is not None and v.depth is not None]
    labels = {o.id: o.label for o in detection.objects}
    removal_ids = torch.tensor([o.id for o in detection.objects if o.label == REMOVAL], dtype=torch.int64)
    out = []
    for cam in cameras:
        with torch.no_grad():
            rendered = rasterize(model, cam, config=raster)
        depth = surface_depth(rendered).double()
        owner = torch.full((cam.height, cam.width), -1, dtype=torch.int64)
        if footprint:
            values = torch.zeros(len(model), len(footprint), dtype=model.dtype)
            for j, obj in enumerate(footprint):
                values[regions[obj.id].kept, j] = 1.0
            share = render_values(model, cam, values, raster)[0]  # [H, W, F]
            best, top = share.argmax(-1), share.max(-1).values
            ids = torch.tensor([o.id for o in footprint], dtype=torch.int64)
            owner = torch.where(top >= det_cfg.mask_share, ids[best], owner)
        if hulls and batch:
            hull_owner = _hull_owner(cam, depth, batch, [o.id for o in hulls], cfg)
            owner = torch.where(owner < 0, hull_owner, owner)
        masked = owner >= 0
        is_removal = torch.isin(owner, removal_ids) & masked
        ids, counts = torch.unique(owner[masked], return_counts=True)
        seen_here = [{"object": int(i), "label": labels[int(i)], "pixels": int(c)}
                     for i, c in zip(ids.tolist(), counts.tolist(), strict=True)]  # fmt: skip
        out.append(TargetMasks(cam.name, cam, masked & ~is_removal, is_removal, owner,
                               rendered.color.clamp(0, 1).float(), seen_here))  # fmt: skip
    return out


def _hull_owner(camera: Camera, depth: Tensor, batch: list[ViewResult], ids: list[int],
                cfg: TargetConfig) -> Tensor:  # fmt: skip
    """[H, W] int64: per target pixel the hull object (of `ids`) its ray meets first, -1 for none.

    `depth` [H, W] is the baseline's surface depth at the target (0 where it renders nothing: the
    farthest surface depth of the view is used there)."""
    h, w = depth.shape
    far = float(depth.max()) if bool((depth > 0).any()) else 1.0
    reach = torch.where(depth > 0, depth, torch.full_like(depth, far)).reshape(-1)
    rays = backproject(camera, torch.ones_like(depth)).reshape(-1, 3)  # points at depth 1
    centre = camera.center.to(rays.dtype)
    scales = torch.linspace(cfg.near, 1.0 - cfg.front, cfg.depths, dtype=rays.dtype)
    id_list = torch.tensor(ids, dtype=torch.int64)
    observed = [torch.tensor([bool((view.owner == i).any()) for i in ids]) for view in batch]  # type: ignore[union-attr]
    need = torch.stack(observed).sum(0).clamp(max=cfg.min_seen).clamp(min=2).float()  # [J]
    owner = torch.full((h * w,), -1, dtype=torch.int64)
    for start in range(0, h * w, cfg.chunk):
        stop = min(start + cfg.chunk, h * w)
        lengths = reach[start:stop, None, None] * scales[None, :, None]  # [R, D, 1]
        points = (centre + (rays[start:stop] - centre)[:, None, :] * lengths).reshape(-1, 3)  # [R * D, 3]
        hits = torch.zeros(len(points), len(ids), dtype=torch.float32)
        seen = torch.zeros(len(points), dtype=torch.float32)
        for view in batch:
            assert view.owner is not None and view.depth is not None
            vh, vw = view.owner.shape
            uv, z = view.camera.project(points)
            u, v = uv[:, 0].floor().long(), uv[:, 1].floor().long()
            inside = (z > 0) & (u >= 0) & (u < vw) & (v >= 0) & (v < vh)
            flat = v.clamp(0, vh - 1) * vw + u.clamp(0, vw - 1)
            surface = view.depth.reshape(-1)[flat]
            visible = inside & ((surface <= 0) | (z <= (1 + cfg.occlusion) * surface))
            seen += visible.float()  # a view that sees the point and did not mask it votes against it
            object_at = view.owner.reshape(-1)[flat]
            hits += (visible[:, None] & (object_at[:, None] == id_list[None, :])).float()
        share = hits / seen.clamp_min(1)[:, None]
        ok = (share >= cfg.support) & (seen[:, None] >= need[None, :])  # [P * D, J]
        ok = ok.reshape(stop - start, cfg.depths, len(ids))
        # The first candidate (nearest the camera) that belongs to some object decides the pixel.
        any_obj = ok.any(-1)  # [R, D]
        first = torch.where(any_obj, torch.arange(cfg.depths)[None, :], cfg.depths).min(1).values
        has = first < cfg.depths
        rows = torch.nonzero(has).squeeze(1)
        which = ok[rows, first[rows]].float().argmax(-1)
        owner[start + rows] = id_list[which]
    return owner.reshape(h, w)
