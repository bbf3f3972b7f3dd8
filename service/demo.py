"""`scar3d demo`: the main job end to end over HTTP on the embedded defaults.

Generates a synthetic site, starts `scar3d serve` (SQLite, a local artifact folder, the embedded
worker pool), creates the site, uploads the dense baseline photos and waits for the build, uploads
a post-change batch and polls its job, downloads the masks and the new version, and writes an HTML
report (photos with the masks overlaid beside the ground truth, renders, timings)."""

from __future__ import annotations

import html
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from PIL import Image

from service.client import Client, WaitPolicy
from service.images import ADDITION_RGB, REMOVAL_RGB, overlay

READY_TIMEOUT_S = 180.0


@dataclass(frozen=True)
class DemoConfig:
    """The demo's scene and the pipeline settings it runs the service with."""

    layout_seed: int = 1
    """Room of the synthetic generator."""
    change: str = "remove"
    """What changes between the baseline and the batch: insert, remove, translate, rotate, mixed."""
    objects: int = 1
    """Changed objects."""
    seed: int = 0
    """Seed of the change and of the post-change cameras."""
    pre_views: int = 30
    """Dense baseline photos."""
    post_views: int = 4
    """Photos in the post-change batch."""
    train_iterations: int = 400
    """3DGS training iterations of the baseline build (the CLI's default is 3000: `--full`)."""
    update_iterations: int = 150
    """Optimisation steps of the scene update."""
    extra_pipeline: dict[str, Any] = field(default_factory=dict)
    """Further PipelineConfig fields (JSON object), merged over the above."""


FULL = DemoConfig(pre_views=60, post_views=8, train_iterations=3000, update_iterations=300)
"""The full-size run (`scar3d demo --full`)."""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class ServerProcess:
    """`scar3d serve` in its own process group; killable (a crash) and restartable on the same state."""

    def __init__(self, root: Path, env: dict[str, str], port: int | None = None) -> None:
        self.root, self.port = root, port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, **env}
        self.process: subprocess.Popen[bytes] | None = None
        self.starts = 0

    @property
    def log(self) -> str:
        return "".join((self.root / f"server{i}.log").read_text(errors="replace") for i in range(self.starts))

    def start(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        log = open(self.root / f"server{self.starts}.log", "wb")  # noqa: SIM115 - the process keeps it
        self.starts += 1
        entry = "from service.cli import main; main()"
        command = [sys.executable, "-c", entry, "serve", "--port", str(self.port)]
        self.process = subprocess.Popen(
            command, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"scar3d serve exited:\n{self.log[-3000:]}")
            try:
                if httpx.get(f"{self.url}/v1/readyz", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        raise RuntimeError(f"scar3d serve did not get ready in {timeout_s} s:\n{self.log[-3000:]}")

    def kill(self) -> None:
        """SIGKILL the server and its job processes."""
        assert self.process is not None
        os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait()

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()


def run_demo(out: Path, config: DemoConfig, say=print) -> Path:  # type: ignore[no-untyped-def]
    """Run the demo into `out` (created); returns the report's path."""
    from scar3d_core.synthetic import ScenarioConfig, generate_scenario, load_scene
    from scar3d_core.synthetic.cameras import CameraConfig

    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    start = time.perf_counter()
    say(
        f"1/7 generating a synthetic site ({config.pre_views} baseline photos, "
        f"{config.post_views} after a change)"
    )
    scenario = replace(
        ScenarioConfig(
            layout_seed=config.layout_seed, change=config.change, objects=config.objects, seed=config.seed
        ),
        cameras=CameraConfig(pre_views=config.pre_views, post_views=config.post_views, test_views=0),
    )
    scene_dir = out / "scene"
    if not (scene_dir / "changes.json").is_file():
        generate_scenario(scene_dir, scenario)
    scene = load_scene(scene_dir)
    timings["generate"] = time.perf_counter() - start

    pipeline = {"baseline": {"train": {"iterations": config.train_iterations}},
                "update": {"iterations": config.update_iterations}}  # fmt: skip
    pipeline.update(config.extra_pipeline)
    (out / "pipeline.json").write_text(json.dumps(pipeline, indent=1))
    shutil.rmtree(out / "service", ignore_errors=True)  # a fresh service each run (the scene is reused)
    admin_key = f"s3d_admin_{secrets.token_urlsafe(24)}"
    env = {
        "SCAR3D_DATA_DIR": str(out / "service" / "data"),
        "SCAR3D_ADMIN_KEY": admin_key,
        "SCAR3D_PIPELINE_CONFIG": str(out / "pipeline.json"),
    }
    server = ServerProcess(out / "service", env)
    say(f"2/7 starting scar3d serve at {server.url} (log: {server.root}/server0.log)")
    server.start()
    try:
        return _drive(out, server, admin_key, scene, timings, start, say)
    finally:
        server.stop()


def _progress(say, label: str):  # type: ignore[no-untyped-def]
    last = {"stage": ""}

    def show(job: dict[str, Any]) -> None:
        stage = str(job["stage"]).split(":")[0]
        if stage != last["stage"]:
            last["stage"] = stage
            say(f"    {label}: {job['state']} {100 * job['progress']:5.1f}% {stage}")

    return show


def _drive(out: Path, server: ServerProcess, admin_key: str, scene: Any, timings: dict[str, float],
           start: float, say) -> Path:  # type: ignore[no-untyped-def]  # fmt: skip
    site = "demo-room"
    with Client(server.url, admin_key) as admin:
        say(f"3/7 creating site {site!r} and a write key for it")
        admin.create_site(site, "synthetic room of `scar3d demo`", exist_ok=True)
        key = admin.create_key(site, "write", "demo robot")["key"]
    wait = WaitPolicy(timeout_s=3600)
    with Client(server.url, key) as robot:
        say("4/7 uploading the baseline photos; the build job runs SfM and 3DGS training")
        t = time.perf_counter()
        pre = sorted((scene.root / "pre" / "images").iterdir())
        build = robot.upload_baseline(site, pre)
        build = robot.wait(build["id"], wait, _progress(say, "build"))
        timings["baseline build (job)"] = time.perf_counter() - t
        say(f"5/7 uploading {len(list((scene.root / 'post' / 'images').iterdir()))} post-change photos")
        t = time.perf_counter()
        post = sorted((scene.root / "post" / "images").iterdir())
        batch = robot.upload_batch(site, post)
        batch = robot.wait(batch["id"], wait, _progress(say, "batch"))
        timings["batch: register, detect, update, commit (job)"] = time.perf_counter() - t
        say("6/7 downloading the masks and the new version")
        result = robot.result(batch["id"])
        masks = robot.download_masks(batch["id"], out / "masks")
        robot.download(site, "latest", "bundle.zip", out / f"{site}-latest.zip")
        latest = robot.version(site)
        assert latest is not None
        cameras = json.loads(robot.http.get(f"/v1/sites/{site}/versions/latest/cameras.json").content)
        names = [c["name"] for c in cameras] if isinstance(cameras, list) else list(cameras)
        renders = {}
        for number in (1, latest["number"]):
            png = robot.render(site, number, names[0])
            path = out / "renders" / f"v{number}.png"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(png)
            renders[number] = path
    timings["total"] = time.perf_counter() - start
    say("7/7 writing the report")
    report = _report(out, scene, site, build, batch, result, masks, renders, timings)
    return report


def _report(out: Path, scene: Any, site: str, build: dict[str, Any], batch: dict[str, Any],
            result: dict[str, Any], masks: list[Path], renders: dict[int, Path],
            timings: dict[str, float]) -> Path:  # fmt: skip
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    rows = []
    for view in result["views"]:
        if "masks" not in view or not view["masks"]:
            rows.append(f"<tr><td>{html.escape(view['name'])}</td><td colspan=3>not registered: "
                        f"{html.escape(str(view.get('reason')))}</td></tr>")  # fmt: skip
            continue
        folder = out / "masks" / Path(view["masks"]["change"]).parent.name
        photo = np.array(Image.open(folder / "photo.png").convert("RGB"))
        addition, removal = (np.array(Image.open(folder / f"{k}.png")) for k in ("addition", "removal"))
        ours = overlay(photo, addition, removal)
        stem = Path(view["name"]).stem
        truth_add, truth_rem = scene.masks(stem)
        truth = overlay(photo, truth_add.numpy() * 255, truth_rem.numpy() * 255)
        ours.save(figures / f"{stem}_detected.png")
        truth.save(figures / f"{stem}_truth.png")
        Image.fromarray(photo).save(figures / f"{stem}_photo.png")
        share = 100 * float(view.get("changed_fraction", 0.0))
        rows.append(
            f"<tr><td>{html.escape(view['name'])}<br>{share:.1f}% changed</td>"
            f"<td><img src='figures/{stem}_photo.png'></td><td><img src='figures/{stem}_detected.png'></td>"
            f"<td><img src='figures/{stem}_truth.png'></td></tr>"
        )
    objects = (
        "".join(
            f"<li>object {o['id']}: <b>{html.escape(str(o['label']))}</b>, "
            f"seen in {len(o.get('views', []))} views</li>"
            for o in result["objects"]
        )
        or "<li>none</li>"
    )
    timing_rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.1f} s</td></tr>" for k, v in timings.items())
    stage_rows = "".join(f"<tr><td>batch stage: {html.escape(k)}</td><td>{v:.1f} s</td></tr>"
                         for k, v in batch.get("stage_seconds", {}).items())  # fmt: skip
    render_cells = "".join(
        f"<td><img src='{p.relative_to(out)}'><br>version {n}</td>" for n, p in renders.items()
    )
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>scar3d demo: {site}</title>
<style>body{{font-family:sans-serif;margin:2em}}img{{width:320px}}td{{vertical-align:top;padding:4px}}</style>
</head><body><h1>scar3d demo: site {html.escape(site)}</h1>
<p>Baseline: version 1 from {build["summary"].get("registered")} registered photos,
{build["summary"].get("gaussians")} Gaussians.
Batch job {html.escape(batch["id"])}: {len(result["views"])} photos,
{batch["summary"].get("registered")} registered, {len(result["objects"])} change objects; new version
{result["new_version"]} (parent {result["base_version"]}).
Overlays: <span style="color:rgb{ADDITION_RGB}">addition</span>,
<span style="color:rgb{REMOVAL_RGB}">removal</span>.</p>
<h2>Change objects</h2><ul>{objects}</ul>
<h2>Views</h2><table><tr><th>view</th><th>photo</th><th>detected</th><th>ground truth</th></tr>
{"".join(rows)}</table>
<h2>Renders from the first baseline camera</h2><table><tr>{render_cells}</tr></table>
<h2>Timings</h2><table>{timing_rows}{stage_rows}</table>
<p>{len(masks)} mask and photo files downloaded to masks/;
the new version's bundle to {html.escape(site)}-latest.zip.</p>
</body></html>"""
    path = out / "report.html"
    path.write_text(page)
    (out / "report.json").write_text(json.dumps({"build": build, "batch": batch, "result": result,
                                                 "timings": timings}, indent=1, default=str))  # fmt: skip
    return path
