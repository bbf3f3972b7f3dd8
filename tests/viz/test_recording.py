"""A job's rerun recording opens with the rerun CLI and holds the entities the viewer needs."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import torch

from scar3d_core.detect.detect import ChangeObject, DetectionResult, ViewResult
from scar3d_core.detect.targets import TargetMasks
from scar3d_core.scene.camera import Camera
from scar3d_core.scene.random_scene import default_camera, surface_scene
from scar3d_core.viz import RecordingConfig, write_recording


def _rerun() -> str:
    cli = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    assert Path(cli).exists(), "the rerun CLI comes with rerun-sdk"
    return cli


def _entities(path: Path) -> tuple[set[str], set[str]]:
    verified = subprocess.run([_rerun(), "rrd", "verify", str(path)], capture_output=True, text=True)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    printed = subprocess.run(
        [_rerun(), "rrd", "print", "-v", str(path)], capture_output=True, text=True
    ).stdout
    return set(re.findall(r"/world[/A-Za-z0-9_.-]*", printed)), set(
        re.findall(r"\b([A-Z][A-Za-z0-9]+):[a-z_]+", printed)
    )


def test_a_recording_holds_cameras_gaussians_photos_masks_and_boxes(tmp_path: Path) -> None:
    camera: Camera = default_camera(64, 48)
    model = surface_scene(500, camera, seed=0)
    h, w = 48, 64
    addition = torch.zeros(h, w, dtype=torch.bool)
    addition[10:20, 10:20] = True
    removal = torch.zeros(h, w, dtype=torch.bool)
    removal[30:40, 40:50] = True
    view = ViewResult("post_0000.png", camera, addition, removal, addition, removal, torch.rand(h, w, 3))
    objects = [ChangeObject(0, "addition", [0, 0, 0], [1, 1, 1], 0.1, 10, ["post_0000.png"]),
               ChangeObject(1, "removal", [1, 1, 1], [2, 3, 2], 0.9, 20, ["post_0000.png"])]  # fmt: skip
    detection = DetectionResult([view], objects, [], {})
    baseline = [camera.with_pose(camera.cam_from_world)]
    baseline[0] = Camera(
        w, h, camera.fx, camera.fy, camera.cx, camera.cy, camera.cam_from_world, "pre_0000.png"
    )
    photos = {"post_0000.png": torch.rand(h, w, 3)}
    config = RecordingConfig(max_gaussians=200)
    target = TargetMasks(
        "dash.png", camera, addition, removal, torch.full((h, w), -1), torch.rand(h, w, 3), []
    )
    path = write_recording(tmp_path / "recording.rrd", model, baseline, detection, photos, "job-1", config,
                           targets=[target])  # fmt: skip
    entities, archetypes = _entities(path)
    assert {"/world", "/world/gaussians", "/world/baseline/pre_0000", "/world/post/post_0000",
            "/world/post/post_0000/photo", "/world/post/post_0000/render", "/world/post/post_0000/changes",
            "/world/objects", "/world/targets/dash", "/world/targets/dash/render",
            "/world/targets/dash/changes"} <= entities, entities  # fmt: skip
    without = _entities(
        write_recording(tmp_path / "plain.rrd", model, baseline, detection, photos, "job-2", config)
    )[0]
    assert not any(e.startswith("/world/targets") for e in without)
    assert {
        "AnnotationContext",
        "SegmentationImage",
        "Boxes3D",
        "Points3D",
        "Pinhole",
        "Transform3D",
        "Image",
    } <= archetypes
