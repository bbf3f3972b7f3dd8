"""The `scar3d` command line."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import torch
import typer

from scar3d_core import __version__
from scar3d_core.errors import Scar3dError
from scar3d_core.render import RasterConfig, rasterize
from scar3d_core.scene import Camera, read_ply, write_ply
from scar3d_core.scene.imageio import depth_to_image, save_image
from scar3d_core.scene.random_scene import default_camera, surface_scene

if TYPE_CHECKING:
    from scar3d_core.sfm.localize import LocalizeConfig

app = typer.Typer(
    help="scar3d: keep 3D Gaussian Splatting models of real places up to date.",
    no_args_is_help=True,
)
render_app = typer.Typer(help="Render Gaussian scenes to images.", no_args_is_help=True)
app.add_typer(render_app, name="render")
baseline_app = typer.Typer(help="Build, import and evaluate a site's baseline bundle.", no_args_is_help=True)
app.add_typer(baseline_app, name="baseline")


def _fail(exc: Exception) -> typer.Exit:
    typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
    return typer.Exit(code=2)


@app.command()
def version() -> None:
    """Print the scar3d version."""
    typer.echo(__version__)


def _parse_background(text: str) -> torch.Tensor:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as exc:
        raise typer.BadParameter("background must be three numbers in [0, 1], e.g. 1,1,1") from exc
    if len(values) != 3:
        raise typer.BadParameter("background must be three numbers in [0, 1], e.g. 1,1,1")
    return torch.tensor(values)


def _render_to(out_dir: Path, model, camera: Camera, background: torch.Tensor) -> dict[str, float]:
    start = time.perf_counter()
    with torch.no_grad():
        result = rasterize(model, camera, background=background, config=RasterConfig())
    elapsed = time.perf_counter() - start
    save_image(out_dir / "render.png", result.color)
    save_image(out_dir / "depth.png", depth_to_image(result.depth, result.alpha))
    return {"seconds": elapsed, "coverage": float(result.alpha.mean())}


@render_app.command("random")
def render_random(
    out: Annotated[
        Path, typer.Option(help="Output folder for scene.ply, cameras.json, render.png, depth.png.")
    ] = Path("demo_out"),
    gaussians: Annotated[int, typer.Option(min=1, help="Number of Gaussians.")] = 50_000,
    width: Annotated[int, typer.Option(min=16, help="Image width in pixels.")] = 320,
    height: Annotated[int, typer.Option(min=16, help="Image height in pixels.")] = 240,
    seed: Annotated[int, typer.Option(help="Random seed: the same seed gives the same scene.")] = 0,
    background: Annotated[str, typer.Option(help="Background colour r,g,b in [0, 1].")] = "0,0,0",
) -> None:
    """Make a random room-shaped Gaussian scene, save it as a 3DGS PLY and render it."""
    bg = _parse_background(background)
    camera = default_camera(width, height)
    model = surface_scene(gaussians, camera, seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    write_ply(model, out / "scene.ply")
    (out / "cameras.json").write_text(json.dumps([camera.to_dict()], indent=1))
    stats = _render_to(out, model, camera, bg)
    typer.echo(
        f"rendered {gaussians} Gaussians at {width}x{height} in {stats['seconds'] * 1000:.0f} ms "
        f"(coverage {stats['coverage']:.2f})"
    )
    typer.echo(f"wrote {out / 'render.png'} (depth: {out / 'depth.png'}, scene: {out / 'scene.ply'})")


@render_app.command("ply")
def render_ply(
    scene: Annotated[Path, typer.Argument(help="A 3DGS PLY file (reference layout).")],
    cameras: Annotated[Path, typer.Option(help="cameras.json: a list of cameras or a {name: camera} map.")],
    out: Annotated[Path, typer.Option(help="Output folder for render.png and depth.png.")] = Path(
        "render_out"
    ),
    view: Annotated[
        str | None, typer.Option(help="Name of the camera to render (default: the first).")
    ] = None,
    background: Annotated[str, typer.Option(help="Background colour r,g,b in [0, 1].")] = "0,0,0",
) -> None:
    """Render a PLY scene from one of the cameras in a cameras.json."""
    bg = _parse_background(background)
    try:
        model = read_ply(scene)
        camera = _pick_camera(cameras, view)
        stats = _render_to(out, model, camera, bg)
    except Scar3dError as exc:
        raise _fail(exc) from exc
    typer.echo(f"rendered {len(model)} Gaussians from {camera.name!r} in {stats['seconds'] * 1000:.0f} ms")
    typer.echo(f"wrote {out / 'render.png'} (depth: {out / 'depth.png'})")


def _pick_camera(path: Path, view: str | None) -> Camera:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise Scar3dError(f"{path}: cannot read cameras ({exc}); expected a JSON list or object") from exc
    if isinstance(data, dict):
        entries = [(name, entry) for name, entry in data.items()]
    elif isinstance(data, list):
        entries = [(str(entry.get("name", i)), entry) for i, entry in enumerate(data)]
    else:
        raise Scar3dError(f"{path}: expected a list of cameras or a {{name: camera}} object")
    if not entries:
        raise Scar3dError(f"{path}: holds no cameras")
    if view is None:
        name, entry = entries[0]
        return Camera.from_dict(entry, name)
    for name, entry in entries:
        if name == view:
            return Camera.from_dict(entry, name)
    names = ", ".join(name for name, _ in entries[:10])
    raise Scar3dError(
        f"{path}: no camera named {view!r} (have: {names}{', ...' if len(entries) > 10 else ''})"
    )


@app.command()
def synth(
    out: Annotated[
        Path, typer.Argument(help="Output folder (a scenario, or one folder per scenario with --suite).")
    ],
    suite: Annotated[
        str | None,
        typer.Option(
            help="A named suite: 'standard' (15 scenarios), 'nochange' (3 control batches) or 'smoke'."
        ),
    ] = None,
    layout_seed: Annotated[
        int, typer.Option(help="Room: the same seed gives the same room and pre-change walk.")
    ] = 0,
    change: Annotated[
        str, typer.Option(help="insert, remove, translate, rotate, mixed, or none (nothing changed).")
    ] = "insert",
    objects: Annotated[int, typer.Option(min=1, help="Number of changed objects.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the changes and of the post/test cameras.")] = 0,
    pre_views: Annotated[int, typer.Option(min=2, help="Views of the dense pre-change walk.")] = 60,
    post_views: Annotated[int, typer.Option(min=1, help="Sparse post-change views.")] = 8,
    test_views: Annotated[int, typer.Option(min=0, help="Held-out post-change views.")] = 4,
    width: Annotated[int, typer.Option(min=16, help="Image width.")] = 320,
    height: Annotated[int, typer.Option(min=16, help="Image height.")] = 240,
    fov: Annotated[float, typer.Option(help="Horizontal field of view in degrees.")] = 70.0,
    supersample: Annotated[
        int, typer.Option(min=1, max=4, help="Colour rays per pixel along each axis.")
    ] = 2,
    shadows: Annotated[bool, typer.Option(help="Cast shadows from the point lights.")] = True,
    preview: Annotated[
        bool, typer.Option(help="Also write preview.png: pre views, post views, masks.")
    ] = False,
) -> None:
    """Generate synthetic change scenarios with exact ground truth (layout: docs/datasets.md)."""
    from dataclasses import replace

    from scar3d_core.synthetic import ScenarioConfig, generate_scenario, get_suite, load_scene
    from scar3d_core.synthetic.cameras import CameraConfig
    from scar3d_core.synthetic.preview import contact_sheet

    cams = CameraConfig(width=width, height=height, fov_x_deg=fov, pre_views=pre_views, post_views=post_views,
                        test_views=test_views)  # fmt: skip
    base = ScenarioConfig(layout_seed=layout_seed, change=change, objects=objects, seed=seed,
                          supersample=supersample, shadows=shadows, cameras=cams)  # fmt: skip
    try:
        scenarios = (
            {n: replace(c, cameras=cams) for n, c in get_suite(suite, base).items()} if suite else {"": base}
        )
        cache: dict[tuple[object, ...], list] = {}  # type: ignore[type-arg]
        for name, config in scenarios.items():
            folder = out / name if name else out
            start = time.perf_counter()

            def report(done: int, total: int, message: str, name: str = name) -> None:
                if done == total:
                    typer.echo(f"{name or 'scenario'}: {message} done ({total})")

            generate_scenario(folder, config, progress=report, pre_images=cache)
            line = f"wrote {folder} in {time.perf_counter() - start:.1f} s"
            if preview:
                line += f"; preview: {contact_sheet(load_scene(folder), folder / 'preview.png')}"
            typer.echo(line)
    except Scar3dError as exc:
        raise _fail(exc) from exc


class _Bar:
    """Progress on stderr fed with (stage, fraction) callbacks: a bar on a terminal; otherwise (logs,
    pipes) one line per tenth of the work or change of major stage, not one per update."""

    def __init__(self, label: str) -> None:
        self.tty = sys.stderr.isatty()
        self.done = 0
        self.last_line: tuple[str, int] = ("", -1)
        self.bar = typer.progressbar(length=1000, label=label, file=None) if self.tty else None
        if self.bar is not None:
            self.bar.__enter__()

    def __call__(self, stage: str, fraction: float) -> None:
        target = int(1000 * min(max(fraction, 0.0), 1.0))
        if self.bar is None:
            key = (stage.split(":")[0], target // 100)
            if key != self.last_line:
                self.last_line = key
                typer.echo(f"[{target / 10:5.1f}%] {stage}", err=True)
            return
        self.bar.label = stage[:48].ljust(48)
        if target > self.done:
            self.bar.update(target - self.done)
            self.done = target

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)


@baseline_app.command("build")
def baseline_build(
    images: Annotated[
        Path, typer.Argument(help="Folder of dense photos of the site (PNG/JPEG, one camera).")
    ],
    out: Annotated[Path, typer.Option(help="Bundle folder to create.")],
    site: Annotated[str, typer.Option(help="Site name recorded in the manifest.")] = "site",
    config: Annotated[
        Path | None,
        typer.Option(
            help="JSON file of BaselineConfig fields (sfm, train, index, holdout_every: the baseline part of "
            "SCAR3D_PIPELINE_CONFIG); the options below override it when given."
        ),
    ] = None,
    iterations: Annotated[
        int | None, typer.Option(min=1, help="3DGS training iterations (default: TrainConfig's, 3000).")
    ] = None,
    max_minutes: Annotated[float | None, typer.Option(help="Stop training after this long.")] = None,
    max_gaussians: Annotated[
        int | None, typer.Option(min=1000, help="Cap on the number of Gaussians (default 120000).")
    ] = None,
    resolution_scale: Annotated[
        float | None, typer.Option(help="Train on images resized by this factor (default 1).")
    ] = None,
    holdout_every: Annotated[
        int | None,
        typer.Option(min=0, help="Hold every n-th view out of training for PSNR (default 0: none)."),
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed (default 0).")] = None,
) -> None:
    """SfM (pycolmap) and 3DGS training on the CPU; writes the site's version-1 bundle."""
    from dataclasses import replace

    from scar3d_core.configio import load_config
    from scar3d_core.pipeline import BaselineConfig, build_baseline

    given: dict[str, Any] = {"iterations": iterations, "max_gaussians": max_gaussians, "seed": seed,
             "resolution_scale": resolution_scale,
             "max_seconds": None if max_minutes is None else 60 * max_minutes}  # fmt: skip
    bar = _Bar("baseline")
    try:
        base = load_config(BaselineConfig, config)
        train = replace(base.train, **{k: v for k, v in given.items() if v is not None})
        cfg = replace(
            base, train=train, holdout_every=base.holdout_every if holdout_every is None else holdout_every
        )
        bundle, report = build_baseline(images, out, cfg, site=site, progress=bar)
    except (Scar3dError, ValueError) as exc:
        bar.close()
        raise _fail(exc) from exc
    bar.close()
    typer.echo(
        f"registered {report['registered']}/{report['images']} images ({report['sfm_attempt']}, "
        f"{report['sfm_seconds']} s); trained {report['iterations']} iterations "
        f"in {report['train_seconds']} s; "
        f"{report['gaussians']} Gaussians"
    )
    for name, why in dict(report["unregistered"]).items():  # type: ignore[call-overload]
        typer.echo(f"  not registered: {name}: {why}")
    if "holdout" in report:
        h = report["holdout"]
        typer.echo(f"held-out views: {h['views']}, PSNR {h['psnr']:.2f} dB, SSIM {h['ssim']:.3f}")  # type: ignore[index]
    typer.echo(f"wrote {bundle.root}")


@baseline_app.command("import")
def baseline_import(
    ply: Annotated[Path, typer.Option(help="3DGS PLY trained elsewhere (reference layout).")],
    colmap: Annotated[Path, typer.Option(help="COLMAP model folder (binary or text) of the same frame.")],
    images: Annotated[Path, typer.Option(help="Folder the model's image names refer to.")],
    out: Annotated[Path, typer.Option(help="Bundle folder to create.")],
    site: Annotated[str, typer.Option(help="Site name recorded in the manifest.")] = "site",
) -> None:
    """Make a bundle from a scene trained elsewhere (e.g. gsplat or the reference 3DGS on a GPU)."""
    from scar3d_core.pipeline import import_baseline

    try:
        bundle = import_baseline(ply, colmap, images, out, site=site)
    except Scar3dError as exc:
        raise _fail(exc) from exc
    typer.echo(f"imported {len(bundle.model)} Gaussians and {len(bundle.cameras)} cameras into {bundle.root}")


@baseline_app.command("eval")
def baseline_eval(
    bundle: Annotated[Path, typer.Argument(help="A bundle folder.")],
    test_images: Annotated[Path, typer.Option(help="Folder of held-out images.")],
    test_cameras: Annotated[
        Path, typer.Option(help="cameras.json with their cameras (and the baseline's, to align frames).")
    ],
) -> None:
    """PSNR/SSIM of the bundle's renders on held-out views."""
    from scar3d_core.pipeline import evaluate_bundle

    try:
        result = evaluate_bundle(bundle, test_images, test_cameras)
    except Scar3dError as exc:
        raise _fail(exc) from exc
    typer.echo(f"{result['views']} views: PSNR {result['psnr']:.2f} dB, SSIM {result['ssim']:.3f}")


IntrinsicsOption = Annotated[
    Path | None, typer.Option(help="cameras.json with the photos' intrinsics (poses are ignored).")
]
PriorsOption = Annotated[
    Path | None, typer.Option(help="cameras.json with approximate poses in the baseline's frame.")
]
CacheDirOption = Annotated[
    Path | None, typer.Option(help="Cache of feature indexes for bundles that carry none.")
]


def _camera_inputs(
    intrinsics: Path | None, priors: Path | None
) -> tuple[dict[str, Camera] | None, dict[str, torch.Tensor] | None]:
    """The photos' intrinsics and pose priors (by file stem) from the optional cameras.json files."""
    from scar3d_core.pipeline import read_cameras_json

    given = read_cameras_json(intrinsics) if intrinsics else None
    poses = {k: c.cam_from_world for k, c in read_cameras_json(priors).items()} if priors else None
    return given, poses


def _localize_config(path: Path | None, cache_dir: Path | None) -> LocalizeConfig:
    """LocalizeConfig from a JSON file of the fields that differ (None: the defaults), with
    `--cache-dir` over the file's."""
    from dataclasses import replace

    from scar3d_core.configio import load_config
    from scar3d_core.sfm.localize import LocalizeConfig

    cfg = load_config(LocalizeConfig, path)
    return cfg if cache_dir is None else replace(cfg, cache_dir=str(cache_dir))


@app.command()
def register(
    bundle: Annotated[Path, typer.Argument(help="The site's baseline bundle (a version folder).")],
    images: Annotated[Path, typer.Argument(help="Folder of new photos (PNG/JPEG).")],
    out: Annotated[Path, typer.Option(help="JSON file to write the registrations to.")],
    intrinsics: IntrinsicsOption = None,
    priors: PriorsOption = None,
    refine: Annotated[
        bool | None,
        typer.Option(help="Refine poses photometrically against the render (default: the config's, on)."),
    ] = None,
    cache_dir: CacheDirOption = None,
    ground_truth: Annotated[
        Path | None,
        typer.Option(help="cameras.json of true poses (any frame; lists baseline views): print errors."),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            help="JSON file of the LocalizeConfig fields that differ from the defaults (the 'localize' "
            'part of the service\'s SCAR3D_PIPELINE_CONFIG), e.g. {"max_refined_inlier_error_px": 2}; '
            "--refine and --cache-dir override it."
        ),
    ] = None,
) -> None:
    """Localize new photos against a baseline; failures are listed with the reason."""
    from dataclasses import replace

    from scar3d_core.pipeline import read_cameras_json, register_batch, registration_errors
    from scar3d_core.scene.bundle import load_bundle

    bar = _Bar("register")
    try:
        cfg = _localize_config(config, cache_dir)
        if refine is not None:
            cfg = replace(cfg, refine=replace(cfg.refine, enabled=refine))
        given, prior_poses = _camera_inputs(intrinsics, priors)
        regs = register_batch(bundle, images, cfg, given, prior_poses, progress=bar)
        bar.close()
        result: dict[str, object] = {"bundle": str(bundle), "registrations": [r.to_dict() for r in regs]}
        if ground_truth is not None:
            result["errors"] = registration_errors(load_bundle(bundle), regs, read_cameras_json(ground_truth))
    except Scar3dError as exc:
        bar.close()
        raise _fail(exc) from exc
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    for reg in regs:
        line = f"{reg.name}: {reg.status} ({reg.num_inliers} inliers / {reg.num_matches} matches)"
        if reg.refinement is not None:
            line += " refined" if reg.refinement.accepted else f" [{reg.refinement.reason}]"
        typer.echo(line + (f": {reg.reason}" if reg.reason else ""))
    ok = sum(r.registered for r in regs)
    typer.echo(f"registered {ok}/{len(regs)} photos; wrote {out}")
    if ground_truth is not None:
        e = result["errors"]
        assert isinstance(e, dict)
        typer.echo(
            f"median rotation error {e['median_pnp_rotation_deg']:.3f} deg (PnP) -> "
            f"{e['median_refined_rotation_deg']:.3f} deg (refined); centre displacement "
            f"{e['median_pnp_center_px']:.2f} -> {e['median_refined_center_px']:.2f} px at 320 wide"
        )


@app.command()
def detect(
    bundle: Annotated[Path, typer.Argument(help="The site's baseline bundle (a version folder).")],
    images: Annotated[Path, typer.Argument(help="Folder of new photos (PNG/JPEG) of the site.")],
    out: Annotated[Path, typer.Option(help="Result folder to create (result.json, views/<name>/*.png).")],
    intrinsics: IntrinsicsOption = None,
    priors: PriorsOption = None,
    encoder: Annotated[
        str | None,
        typer.Option(help="Feature encoder: local-stats (default), efficientnet-lite0, efficientsam-onnx."),
    ] = None,
    encoder_model: Annotated[Path | None, typer.Option(help="EfficientSAM encoder ONNX file.")] = None,
    stage: Annotated[
        str | None, typer.Option(help="full (default), or an ablation: 3d (no pruning), 2d (masks only).")
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            help="JSON file of the DetectConfig fields that differ from the defaults (the 'detect' "
            'part of the service\'s SCAR3D_PIPELINE_CONFIG), e.g. {"residual": {"enabled": true}}; '
            "the options above override it."
        ),
    ] = None,
    localize_config: Annotated[
        Path | None,
        typer.Option(
            help="JSON file of the LocalizeConfig fields for registering the photos (as `scar3d register "
            "--config`, the 'localize' part of SCAR3D_PIPELINE_CONFIG); --cache-dir overrides it."
        ),
    ] = None,
    cache_dir: CacheDirOption = None,
    targets: Annotated[
        Path | None,
        typer.Option(
            help="cameras.json of extra cameras (no photo) in the baseline's frame: the change masks "
            "at each are written to targets/<name>/."
        ),
    ] = None,
    align_targets: Annotated[
        bool,
        typer.Option(
            help="--targets is in another frame and lists 3+ baseline images to align it by; its "
            "other entries are the targets."
        ),
    ] = False,
) -> None:
    """Register new photos, find added and removed objects, write per-view masks and change objects."""
    from dataclasses import replace

    from scar3d_core.configio import load_config
    from scar3d_core.detect import DetectConfig
    from scar3d_core.pipeline import detect_batch, read_target_cameras
    from scar3d_core.scene.bundle import load_bundle

    bar = _Bar("detect")
    try:
        loc = _localize_config(localize_config, cache_dir)
        det = load_config(DetectConfig, config)
        model = det.encoder_model if encoder_model is None else str(encoder_model)
        det = replace(det, encoder=encoder or det.encoder, stage=stage or det.stage, encoder_model=model)
        given, prior_poses = _camera_inputs(intrinsics, priors)
        target_cams = None
        if targets is not None:
            target_cams = read_target_cameras(load_bundle(bundle), targets, align_targets)
        regs, result, path = detect_batch(bundle, images, out, loc, det, given, prior_poses, progress=bar,
                                          targets=target_cams)  # fmt: skip
    except (Scar3dError, ValueError) as exc:
        bar.close()
        raise _fail(exc) from exc
    bar.close()
    for reg in regs:
        if not reg.registered:
            typer.echo(f"  not registered: {reg.name}: {reg.reason}")
    for view in result.views:
        typer.echo(f"{view.name}: addition {float(view.addition.float().mean()):.2%}, "
                   f"removal {float(view.removal.float().mean()):.2%} of the image")  # fmt: skip
    for obj in result.objects:
        typer.echo(f"object {obj.id}: {obj.label}, {obj.gaussians} Gaussians, seen in {len(obj.views)} views")
    if target_cams:
        typer.echo(f"masks at {len(target_cams)} target cameras in {path / 'targets'}")
    timing = ", ".join(f"{k} {v:.1f} s" for k, v in result.seconds.items())
    typer.echo(f"{len(result.objects)} change objects; {timing}; wrote {path}")


@app.command()
def update(
    bundle: Annotated[Path, typer.Argument(help="The scene version the result was computed against.")],
    result: Annotated[Path, typer.Argument(help="Result folder of `scar3d detect` on that version.")],
    out: Annotated[Path, typer.Option(help="Folder of the new scene version to create.")],
    iterations: Annotated[
        int | None,
        typer.Option(
            min=0, help="Optimisation steps of the new Gaussians (default: UpdateConfig.iterations)."
        ),
    ] = None,
    max_seconds: Annotated[float | None, typer.Option(help="Stop fitting after this many seconds.")] = None,
    fold: Annotated[
        bool,
        typer.Option(help="Fold the batch's views into the registration model (FoldConfig.enabled)."),
    ] = True,
    config: Annotated[
        Path | None,
        typer.Option(
            help="JSON file of the UpdateConfig fields that differ from the defaults (the 'update' "
            'part of the service\'s SCAR3D_PIPELINE_CONFIG), e.g. {"verify": {"enabled": false}}; '
            "--iterations and --max-seconds override it when given."
        ),
    ] = None,
) -> None:
    """Update the scene only where it changed and write it as the next version (parent: BUNDLE)."""
    from dataclasses import replace

    from scar3d_core.configio import load_config
    from scar3d_core.pipeline import update_bundle
    from scar3d_core.sfm.fold import FoldConfig
    from scar3d_core.update import UpdateConfig

    bar = _Bar("update")
    try:
        cfg = load_config(UpdateConfig, config)
        cfg = replace(cfg, iterations=cfg.iterations if iterations is None else iterations,
                      max_seconds=cfg.max_seconds if max_seconds is None else max_seconds)  # fmt: skip
        done, new = update_bundle(bundle, result, out, cfg, progress=bar, fold=FoldConfig(enabled=fold))
    except (Scar3dError, ValueError) as exc:
        bar.close()
        raise _fail(exc) from exc
    bar.close()
    timing = ", ".join(f"{k} {v:.1f} s" for k, v in done.seconds.items())
    typer.echo(f"removed {done.removed} Gaussians, added {done.added} (of {done.seeded} seeded) in "
               f"{done.iterations} steps; {timing}; wrote version {new.version} to {out}")  # fmt: skip
    checked = done.verified
    if checked.get("masked_pixels"):
        typer.echo(f"verified against the photos: {checked['kept_pixels']} of {checked['masked_pixels']} "
                   f"change pixels updated, {checked['removals_kept']} removal Gaussians kept")  # fmt: skip
    folded = new.manifest.get("update", {}).get("fold")
    if folded:
        typer.echo(f"folded {folded['views']} views into the registration model: {folded['new_points']} new "
                   f"points, {folded['dropped_points']} dropped")  # fmt: skip


@app.command()
def refit(
    bundle: Annotated[Path, typer.Argument(help="The scene version to re-fit (a site's latest).")],
    out: Annotated[Path, typer.Option(help="Folder of the new scene version to create.")],
    iterations: Annotated[
        int | None, typer.Option(min=1, help="Optimisation steps (default: RefitConfig.train.iterations).")
    ] = None,
    max_seconds: Annotated[float | None, typer.Option(help="Stop training after this many seconds.")] = None,
) -> None:
    """Re-fit the whole 3DGS from all the site's current photos (baseline and folded batches, each
    without the regions later changes made stale) and write it as the next version."""
    from dataclasses import replace

    from scar3d_core.pipeline import refit_bundle
    from scar3d_core.train.refit import RefitConfig

    base = RefitConfig()
    train = replace(base.train, iterations=iterations or base.train.iterations, max_seconds=max_seconds)
    cfg = replace(base, train=train)
    bar = _Bar("refit")
    try:
        new, rep = refit_bundle(bundle, out, cfg, progress=bar)
    except (Scar3dError, ValueError) as exc:
        bar.close()
        raise _fail(exc) from exc
    bar.close()
    stale = rep["stale_fraction"]
    assert isinstance(stale, float)
    typer.echo(f"re-fitted from {rep['photos']} photos ({rep['folded_photos']} from batches; {stale:.1%} of "
               f"their pixels stale, left out) in {rep['train_seconds']} s: {rep['gaussians']} Gaussians; "
               f"wrote version {new.version} to {out}")  # fmt: skip


@app.command("eval")
def eval_suite(
    suite: Annotated[
        str, typer.Option(help="Synthetic suite: standard, nochange (control batches) or smoke.")
    ] = "standard",
    work: Annotated[
        Path, typer.Option(help="Work folder: suite/, bundles/<room>/ (reused when present).")
    ] = Path("eval_work"),
    rows: Annotated[
        str, typer.Option(help="Comma-separated rows: pixel, ssim, 2d, 3d, full.")
    ] = "pixel,ssim,2d,3d,full",
    scenarios: Annotated[str | None, typer.Option(help="Only these scenarios (comma-separated).")] = None,
    minutes: Annotated[
        float, typer.Option(min=0, help="Training time cap of baselines built here (0: none).")
    ] = 10.0,
    iterations: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Training steps of baselines built here (default: the baseline default); with "
            "--minutes 0 a baseline is trained as far on any machine.",
        ),
    ] = None,
    builds: Annotated[
        int,
        typer.Option(
            min=1,
            help="Baselines per room (build k trained with seed k, bundles/<room>.build<k>); with more "
            "than one, the results give each figure's mean and spread over the builds.",
        ),
    ] = 1,
    out: Annotated[
        Path | None, typer.Option(help="Markdown results file to write (e.g. docs/results.md).")
    ] = None,
    update: Annotated[
        bool,
        typer.Option("--update", help="Also update each scene and score it against Post-on-Pre and Mixed."),
    ] = False,
    update_iterations: Annotated[
        int, typer.Option(min=0, help="Steps of our update and of each fine-tuned comparison row.")
    ] = 300,
    config: Annotated[
        Path | None,
        typer.Option(help="JSON file of DetectConfig fields for every row (as `scar3d detect --config`)."),
    ] = None,
    update_config: Annotated[
        Path | None,
        typer.Option(
            help="JSON file of UpdateConfig fields for our update row (as `scar3d update --config`); "
            "--update-iterations overrides its iterations."
        ),
    ] = None,
    lpips_model: Annotated[
        Path | None,
        typer.Option(
            help="ONNX file of an LPIPS network to score the --update rows with (two float32 inputs "
            "[1, 3, H, W] in [-1, 1], one output: the distance); without it LPIPS is not computed."
        ),
    ] = None,
) -> None:
    """Run registration and detection on a synthetic suite and score every method row."""
    from dataclasses import replace

    from scar3d_core.configio import load_config
    from scar3d_core.detect import DetectConfig
    from scar3d_core.eval.lpips import LpipsOnnx
    from scar3d_core.eval.suite import evaluate_builds, markdown, write_results
    from scar3d_core.eval.update_eval import UpdateEvalConfig
    from scar3d_core.update import UpdateConfig

    upd = None
    try:
        if update:
            base = UpdateEvalConfig(lpips_model=None if lpips_model is None else str(lpips_model))
            ours = load_config(UpdateConfig, update_config)
            upd = replace(base, update=replace(ours, iterations=update_iterations),
                          finetune=replace(base.finetune, iterations=update_iterations))  # fmt: skip
            if lpips_model is not None:
                LpipsOnnx(lpips_model)  # a wrong file fails here, before the baselines are built
        elif update_config is not None:
            raise ValueError("--update-config needs --update")
        elif lpips_model is not None:
            raise ValueError("--lpips-model needs --update (LPIPS scores the scene update)")
        det = load_config(DetectConfig, config)
        names = scenarios.split(",") if scenarios else None
        picked = tuple(r.strip() for r in rows.split(",") if r.strip())
        result = evaluate_builds(builds, suite, work, rows=picked, minutes=minutes or None,
                                 scenarios=names, config=det, progress=typer.echo, update=upd,
                                 iterations=iterations)  # fmt: skip
    except (Scar3dError, ValueError) as exc:
        raise _fail(exc) from exc
    write_results(result, work / "results.json", out)
    typer.echo(markdown(result))


if __name__ == "__main__":
    app()
