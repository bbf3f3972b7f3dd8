"""A batch job as a rerun recording: the baseline's cameras and Gaussians, each new photo with its
registered camera, the baseline render there, the change masks as segmentation images (addition,
removal), the change objects as 3D boxes and, when the batch asked for them, the extra target
cameras with their baseline render and masks (`world/targets/`). Open it with `rerun
recording.rrd` or the web viewer."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from scar3d_core.detect.detect import DetectionResult
from scar3d_core.detect.targets import TargetMasks
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.gaussians import GaussianModel

SH_C0 = 0.28209479177387814
UNCHANGED, ADDITION, REMOVAL, BOTH = 0, 1, 2, 3
CLASSES = [
    (UNCHANGED, "unchanged", (0, 0, 0, 0)),
    (ADDITION, "addition", (40, 200, 60, 255)),
    (REMOVAL, "removal", (230, 40, 40, 255)),
    (BOTH, "addition and removal", (230, 200, 40, 255)),
]


@dataclass(frozen=True)
class RecordingConfig:
    """What a job's recording holds."""

    enabled: bool = True
    """Write `recording.rrd` with each change result."""
    max_gaussians: int = 200_000
    """Gaussians logged as points (a random subset beyond this, the same for every run)."""
    point_radius_scale: float = 1.0
    """Point radius = this x the Gaussian's largest standard deviation."""
    baseline_cameras: bool = True
    """Log the baseline's cameras (frusta without images)."""
    seed: int = 0
    """Seed of the subset of Gaussians."""


def _label_map(addition: Tensor, removal: Tensor) -> np.ndarray:  # [H, W] uint8
    return (addition.to(torch.uint8) * ADDITION + removal.to(torch.uint8) * REMOVAL).cpu().numpy()


def _rgb8(image: Tensor) -> np.ndarray:  # [H, W, 3] uint8
    return (image.detach().clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()


def _log_camera(rec, path: str, camera: Camera) -> None:  # type: ignore[no-untyped-def]
    import rerun as rr

    pose = camera.cam_from_world.double().cpu().numpy()
    rec.log(path, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3],
                                 relation=rr.TransformRelation.ChildFromParent), static=True)  # fmt: skip
    intrinsics = np.array([[camera.fx, 0, camera.cx], [0, camera.fy, camera.cy], [0, 0, 1]])
    rec.log(path, rr.Pinhole(image_from_camera=intrinsics, resolution=[camera.width, camera.height],
                             camera_xyz=rr.ViewCoordinates.RDF), static=True)  # fmt: skip


def _log_masks(rec, path: str, camera: Camera, render: Tensor, addition: Tensor,  # type: ignore[no-untyped-def]
               removal: Tensor) -> None:  # fmt: skip
    """A camera at `path` with the baseline render there [H, W, 3] and its change masks [H, W]."""
    import rerun as rr

    _log_camera(rec, path, camera)
    rec.log(f"{path}/render", rr.Image(_rgb8(render)), static=True)
    rec.log(f"{path}/changes", rr.SegmentationImage(_label_map(addition, removal)), static=True)


def write_recording(
    path: str | Path,
    model: GaussianModel,
    cameras: list[Camera],
    detection: DetectionResult,
    photos: dict[str, Tensor],  # name -> [H, W, 3]
    recording_id: str,
    config: RecordingConfig | None = None,
    targets: list[TargetMasks] | None = None,
) -> Path:
    """Write the recording of one batch to `path` (entities under `world/`; the target cameras'
    masks under `world/targets/<name>`)."""
    import rerun as rr

    cfg = config or RecordingConfig()
    out = Path(path)
    rec = rr.RecordingStream("scar3d", recording_id=recording_id)
    rec.save(str(out))
    rec.log("world", rr.AnnotationContext(CLASSES), static=True)
    means = model.means.detach().cpu()
    keep = torch.arange(len(means))
    if len(keep) > cfg.max_gaussians:
        generator = torch.Generator().manual_seed(cfg.seed)
        keep = torch.randperm(len(means), generator=generator)[: cfg.max_gaussians]
    colors = (SH_C0 * model.sh[keep, 0].detach().cpu() + 0.5).clamp(0, 1)
    radii = cfg.point_radius_scale * model.log_scales[keep].detach().cpu().exp().amax(dim=1)
    rec.log("world/gaussians", rr.Points3D(means[keep].numpy(), colors=_rgb8(colors), radii=radii.numpy()),
            static=True)  # fmt: skip
    if cfg.baseline_cameras:
        for camera in cameras:
            _log_camera(rec, f"world/baseline/{Path(camera.name).stem}", camera)
    for view in detection.views:
        base = f"world/post/{Path(view.name).stem}"
        if view.name in photos:
            rec.log(f"{base}/photo", rr.Image(_rgb8(photos[view.name])), static=True)
        _log_masks(rec, base, view.camera, view.render, view.addition, view.removal)
    for target in targets or []:
        _log_masks(rec, f"world/targets/{Path(target.name).stem}", target.camera, target.render,
                   target.addition, target.removal)  # fmt: skip
    if detection.objects:
        mins = np.array([o.box_min for o in detection.objects])
        sizes = np.array([o.box_max for o in detection.objects]) - mins
        rec.log("world/objects", rr.Boxes3D(
            mins=mins, sizes=sizes, labels=[f"{o.label} {o.id}" for o in detection.objects],
            class_ids=[ADDITION if o.label == "addition" else REMOVAL for o in detection.objects],
        ), static=True)  # fmt: skip
    rec.flush()
    rec.disconnect()
    return out
