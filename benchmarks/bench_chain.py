"""A site that lives for months: 20 successive batches on one synthetic room, each with one change
(some undone later, an object moved twice), each committed as the next version in the service's
content-addressed storage. Per step: detection F1 against the ground truth, registration success
and error, PSNR of the regions no change touched (the updated scene against the first version,
on fixed test views), storage used. Then the chain's probes (`ChainConfig.probes`): the same
change, photographed from the same cameras, detected on version 1 and on the last version.

    python benchmarks/bench_chain.py --work /tmp/chain [--steps 20] [--iterations 1500]
        [--write docs/benchmarks.md] [--keep] [--probes-only] [--config pipeline.json]
        [--also pipeline.json]

The pipeline runs as a batch job runs it (scar3d_core.pipeline.detect_batch, update_bundle) with
the default configuration, or the PipelineConfig JSON of `--config` (the service's
`pipeline_config` file: e.g. {"detect": {"min_view_angle": 0}}); versions are stored with
service.versionstore as the service stores them. `--also` detects every step's batch a second time,
with another PipelineConfig's detection settings, on the same version and at the same registered
poses (it does not register again), and scores it beside the first (the chain goes on
from the first configuration's update): two detection configurations compared on one chain, where
two runs would differ by their baselines alone (training is not bit-for-bit repeatable).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_render import machine, publish  # noqa: E402

import scar3d_core.colmap_import  # noqa: E402, F401 - cv2 before pycolmap
from scar3d_core.configio import load_config  # noqa: E402
from scar3d_core.detect.detect import DetectionResult  # noqa: E402
from scar3d_core.errors import Scar3dError  # noqa: E402
from scar3d_core.eval.detection import BatchScores, batch_scores  # noqa: E402
from scar3d_core.eval.metrics import psnr  # noqa: E402
from scar3d_core.pipeline import (  # noqa: E402
    BaselineConfig,
    PipelineConfig,
    build_baseline,
    cameras_into_bundle_frame,
    detect_batch,
    detect_registered,
    register_batch,
    registration_errors,
    update_bundle,
)
from scar3d_core.render import rasterize  # noqa: E402
from scar3d_core.scene.bundle import Bundle, load_bundle  # noqa: E402
from scar3d_core.scene.camera import Camera  # noqa: E402
from scar3d_core.scene.imageio import load_image  # noqa: E402
from scar3d_core.sfm.localize import Registration  # noqa: E402
from scar3d_core.synthetic.chain import ChainConfig, generate_chain  # noqa: E402
from scar3d_core.train import TrainConfig  # noqa: E402
from service.storage import Storage  # noqa: E402
from service.versionstore import read_files, store_version  # noqa: E402

MARK = "bench_chain"
GAUSSIAN_BYTES = 62 * 4
"""Bytes of one Gaussian in the reference PLY layout (degree-3 SH)."""


def _mask(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path)) > 127


def _unchanged_psnr(
    bundle_dir: Path, tests: Path, names: list[str], cams: dict[str, Camera]
) -> tuple[float, float]:
    """(PSNR against the test photos, PSNR against version 1's renders) over the untouched pixels,
    at the test cameras `cams` (in the chain's frame: updates never move it)."""
    bundle = load_bundle(bundle_dir)
    photo_scores, first_scores = [], []
    for name in names:
        truth = load_image(tests / f"{name}.png")
        keep = torch.from_numpy(_mask(tests / f"{name}_unchanged.png"))
        with torch.no_grad():
            image = rasterize(bundle.model, cams[name]).color.clamp(0, 1).float()
        photo_scores.append(psnr(image, truth.float(), keep))
        first = tests.parent / "v1" / f"{name}.pt"
        if not first.exists():
            torch.save(image, first)
        first_scores.append(psnr(image, torch.load(first), keep))
    return float(np.mean(photo_scores)), float(np.mean(first_scores))


def test_cameras(first: Bundle, chain: Path, names: list[str], gt: dict[str, Camera],
                  cfg: PipelineConfig) -> dict[str, Camera]:  # fmt: skip
    """The held-out test views' cameras in version 1's frame: registered as a batch would be, or
    (where registration fails) the ground truth mapped into the frame."""
    mapped = cameras_into_bundle_frame(first, gt)
    photos = [chain / "tests" / "0" / f"{n}.png" for n in names]
    cams = {}
    for reg in register_batch(first, photos, cfg.localize):
        stem = Path(reg.name).stem
        if reg.registered and reg.camera is not None:
            cams[stem] = reg.camera
        else:
            print(f"test view {stem} did not register ({reg.reason}); using its mapped ground truth")
            cams[stem] = mapped[stem]
    return cams


def _scored_detection(
    bundle: Path, images: Path, masks: Path, result: Path, cfg: PipelineConfig
) -> tuple[list[Registration], DetectionResult, BatchScores]:
    """Detection of the batch `images` against `bundle` into `result`, scored against the ground
    truth `masks` (<cam>_addition.png, <cam>_removal.png): (registrations, detection, scores)."""
    regs, detection, _ = detect_batch(bundle, images, result, cfg.localize, cfg.detect)
    return regs, detection, _scores(regs, detection, masks)


def _redetected(bundle: Path, images: Path, masks: Path, regs: list[Registration],
                cfg: PipelineConfig) -> tuple[DetectionResult, BatchScores]:  # fmt: skip
    """The batch detected once more, with `cfg.detect`, at the poses of its first registration
    `regs` (as detect_batch detects, without registering again), and scored."""
    detection, _ = detect_registered(load_bundle(bundle), regs, images, cfg.detect)
    return detection, _scores(regs, detection, masks)


def _scores(regs: list[Registration], detection: DetectionResult, masks: Path) -> BatchScores:
    """The detection's masks scored against the ground truth `masks` of every photo (an
    unregistered photo counts as an empty prediction)."""
    names = [Path(r.name).stem for r in regs]
    views = {Path(v.name).stem: v for v in detection.views}
    empty = np.zeros_like(_mask(masks / f"{names[0]}_addition.png"))
    pred_a = [views[n].addition.numpy() if n in views else empty for n in names]
    pred_r = [views[n].removal.numpy() if n in views else empty for n in names]
    gt_a = [_mask(masks / f"{n}_addition.png") for n in names]
    gt_r = [_mask(masks / f"{n}_removal.png") for n in names]
    return batch_scores(pred_a, pred_r, gt_a, gt_r)


def _probe_rows(work: Path, chain: Path, doc: dict, last: Path, cfg: PipelineConfig) -> list[dict]:
    """Each probe of the chain detected on version 1 (photos of the first state with the probe's
    change) and on the last version `last` (photos of the last state with the same change)."""
    rows = []
    for probe in doc.get("probes", []):
        row: dict[str, object] = {"probe": probe["probe"], "change": probe["kind"], "name": probe["name"]}
        for tag, bundle in (("first", work / "v1"), ("last", last)):
            folder = chain / "probes" / str(probe["probe"]) / tag
            result = work / f"probe{probe['probe']}_{tag}"
            shutil.rmtree(result, ignore_errors=True)
            try:
                regs, detection, scores = _scored_detection(
                    bundle, folder / "images", folder / "masks", result, cfg
                )
            except Scar3dError as exc:
                print(f"probe {probe['probe']} on {bundle.name}: {exc}", flush=True)
                row[tag] = {"f1": 0.0, "iou": 0.0, "registered": "0", "objects": 0, "failed": True}
                continue
            row[tag] = {"f1": scores.f1, "iou": scores.iou,
                        "registered": f"{sum(r.registered for r in regs)}/{len(regs)}",
                        "objects": len(detection.objects)}  # fmt: skip
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def _stored_bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file())


def _run_steps(work: Path, chain: Path, doc: dict, gt: dict[str, Camera], cfg: PipelineConfig, steps: int,
               keep: bool, also: PipelineConfig | None = None) -> tuple[list[dict], float, Path]:  # fmt: skip
    """Detect, update and store every step's batch, from version 1 (`work`/v1) on: the table's
    rows, version 1's unchanged-region PSNR, and the last version's folder. With `also`, each
    batch is detected and scored once more with that configuration (not used for the update)."""
    tests = doc["tests"]
    bundle = work / "v1"
    first_bundle = load_bundle(bundle)
    test_cams = test_cameras(first_bundle, chain, tests, gt, cfg)
    store_root = work / "store"
    shutil.rmtree(store_root, ignore_errors=True)
    storage = Storage(str(store_root))
    store_version(storage, bundle, "sites/1/versions/1", None)
    first_bytes = _stored_bytes(store_root)
    (chain / "tests" / "v1").mkdir(exist_ok=True)
    for old in (chain / "tests" / "v1").glob("*.pt"):
        old.unlink()
    base_photo, _ = _unchanged_psnr(bundle, chain / "tests" / "0", tests, test_cams)
    rows: list[dict] = []
    photos_bytes, changed_gaussians = 0, 0
    version = 1
    for step in doc["steps"][:steps]:
        k = step["step"]
        images = chain / "steps" / str(k) / "images"
        photos_bytes += sum(p.stat().st_size for p in images.iterdir())
        result = work / f"result{k}"
        shutil.rmtree(result, ignore_errors=True)
        t = time.perf_counter()
        try:
            masks = chain / "steps" / str(k) / "masks"
            regs, detection, scores = _scored_detection(bundle, images, masks, result, cfg)
        except Scar3dError as exc:  # the service fails such a job; the site stays at its version
            print(f"step {k}: {exc}", flush=True)
            first = {"unchanged_psnr": base_photo, "psnr_vs_v1": float("inf"), "stored_bytes": first_bytes,
                     "bound_bytes": 1.5 * first_bytes}  # fmt: skip
            last = rows[-1] if rows else first
            rows.append({**last, "step": k, "change": step["kind"], "f1": 0.0, "iou": 0.0,
                         "registered": f"0/{len(list(images.iterdir()))}", "rotation_deg": float("nan"),
                         "center_px": float("nan"), "new_bytes": 0, "objects": 0, "failed": True,
                         "detect_s": round(time.perf_counter() - t, 1), "update_s": 0.0})  # fmt: skip
            continue
        detect_s = time.perf_counter() - t
        also_row: dict[str, float] = {}
        if also is not None:
            try:
                also_detection, also_scores = _redetected(bundle, images, masks, regs, also)
                also_row = {"also_f1": also_scores.f1, "also_iou": also_scores.iou,
                            "also_objects": len(also_detection.objects)}  # fmt: skip
            except Scar3dError as exc:
                print(f"step {k}, second configuration: {exc}", flush=True)
                also_row = {"also_f1": 0.0, "also_iou": 0.0, "also_objects": 0}
        reg = registration_errors(load_bundle(bundle), regs, gt)
        # The same photos against version 1: what the chain (and its folds) changed about registration.
        on_v1 = sum(r.registered for r in register_batch(first_bundle, images, cfg.localize))
        nxt = work / f"v{k + 1}"
        shutil.rmtree(nxt, ignore_errors=True)
        t = time.perf_counter()
        update, _ = update_bundle(bundle, result, nxt, cfg.update, fold=cfg.fold, index=cfg.localize.index)
        update_s = time.perf_counter() - t
        changed_gaussians += update.removed + update.added
        base = read_files(storage, f"sites/1/versions/{version}")
        version += 1
        stored = store_version(storage, nxt, f"sites/1/versions/{version}", base)
        photo_db, first_db = _unchanged_psnr(nxt, chain / "tests" / str(k), tests, test_cams)
        total = _stored_bytes(store_root)
        bound = 1.5 * (first_bytes + photos_bytes + changed_gaussians * GAUSSIAN_BYTES)
        row = {"step": k, "change": step["kind"], "f1": scores.f1, "iou": scores.iou,
               "registered": f"{reg['registered']}/{reg['photos']}", "registered_on_v1": on_v1,
               "rotation_deg": reg["median_refined_rotation_deg"],
               "center_px": reg["median_refined_center_px"],
               "unchanged_psnr": photo_db, "psnr_vs_v1": first_db, "new_bytes": stored.new_bytes,
               "stored_bytes": total, "bound_bytes": bound, "objects": len(detection.objects),
               "detect_s": round(detect_s, 1), "update_s": round(update_s, 1)}  # fmt: skip
        rows.append({**row, **also_row})
        print(json.dumps(rows[-1]), flush=True)
        if not keep:
            if bundle.name != "v1":
                shutil.rmtree(bundle, ignore_errors=True)
            shutil.rmtree(result, ignore_errors=True)
        bundle = nxt
    return rows, base_photo, bundle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--iterations", type=int, default=1500)
    parser.add_argument("--write", type=Path, default=None)
    parser.add_argument(
        "--keep",
        action="store_true",
        help="keep every version's bundle and change result under --work (to replay a step)",
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="PipelineConfig JSON for every step and probe (default: the default configuration)",
    )
    parser.add_argument(
        "--also",
        type=Path,
        default=None,
        help="a second PipelineConfig JSON: each step's batch is also detected with it and scored",
    )
    parser.add_argument(
        "--probes-only",
        action="store_true",
        help="only detect the chain's probes, on version 1 and on the last version a --keep run left",
    )
    args = parser.parse_args()
    work = args.work
    chain = work / "chain"
    t0 = time.perf_counter()
    if not (chain / "chain.json").exists():
        shutil.rmtree(chain, ignore_errors=True)
        generate_chain(chain, ChainConfig(steps=args.steps))
    doc = json.loads((chain / "chain.json").read_text())
    gen_s = time.perf_counter() - t0
    gt = {
        name: Camera.from_dict(entry, name)
        for name, entry in json.loads((chain / "cameras.json").read_text()).items()
    }
    cfg = load_config(PipelineConfig, args.config)
    also = load_config(PipelineConfig, args.also) if args.also else None
    tests = doc["tests"]
    bundle = work / "v1"
    if not (bundle / "manifest.json").exists():
        shutil.rmtree(bundle, ignore_errors=True)
        # The test views are held out of the baseline: an update that only preserved the renders of
        # the baseline's own photos would otherwise score as if it preserved the scene.
        train_photos = work / "pre_train"
        shutil.rmtree(train_photos, ignore_errors=True)
        train_photos.mkdir(parents=True)
        for photo in sorted((chain / "pre" / "images").iterdir()):
            if photo.stem not in tests:
                shutil.copy(photo, train_photos / photo.name)
        train = TrainConfig(iterations=args.iterations)
        build_baseline(train_photos, bundle, BaselineConfig(train=train))
    first_bundle = load_bundle(bundle)
    if args.probes_only:
        saved = json.loads((work / "chain_results.json").read_text())
        rows, base_photo = saved["rows"], saved["base_unchanged_psnr"]
        last = work / f"v{rows[-1]['step'] + 1}"
        if not (last / "manifest.json").exists():
            sys.exit(f"{last} is missing: --probes-only needs the kept versions of a --keep run")
    else:
        rows, base_photo, last = _run_steps(work, chain, doc, gt, cfg, args.steps, args.keep, also)
    probes = _probe_rows(work, chain, doc, last, cfg)
    (work / "chain_results.json").write_text(
        json.dumps({"base_unchanged_psnr": base_photo, "rows": rows, "probes": probes}, indent=1)
    )
    lines = [
        f"<!-- {MARK}:start -->",
        "## Version chain (`benchmarks/bench_chain.py`)",
        "",
        f"{time.strftime('%Y-%m-%d')}, {machine()}. One generated room (`scar3d_core.synthetic.chain`), "
        f"baseline from {len(first_bundle.cameras)} photos ({args.iterations} iterations), "
        f"{len(rows)} batches of 4 photos, one change "
        "each (remove, insert, translate, undo, rotate, move again, repeated), "
        + (
            f"configuration `{args.config.name}` ({json.dumps(json.loads(args.config.read_text()))}; "
            if args.config
            else "default configuration ("
        )
        + "each batch's views folded into the registration model, `scar3d_core/sfm/fold.py`), every "
        "version stored content-addressed (`service/versionstore.py`). Registered (on v1): the batch's "
        "photos registered against the chain's latest version (against version 1). Unchanged-region PSNR: "
        "the version's render against the test photo on the pixels no change so far touched or shaded "
        f"({len(tests)} views of the pre-change walk held out of the baseline's photos; version 1: "
        f"{base_photo:.2f} dB); vs v1: against version 1's render on the same pixels. Storage bound: 1.5 x "
        "(first bundle + the batches' photos + 248 B per removed or added Gaussian)."
        + ("" if args.probes_only else f" Generating the room: {gen_s:.0f} s."),
        "",
        "| step | change | F1 | IoU | registered (on v1) | rot. err (deg) | centre err (px) | unchanged PSNR "
        "| vs v1 | new bytes | stored | bound | s detect / update |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['step']} | {r['change']} | {r['f1']:.2f} | {r['iou']:.2f} | {r['registered']} "
            f"({r.get('registered_on_v1', '-')}) | "
            f"{r['rotation_deg']:.2f} | {r['center_px']:.1f} | {r['unchanged_psnr']:.2f} | "
            f"{r['psnr_vs_v1']:.1f} | {r['new_bytes'] / 1e6:.2f} MB | {r['stored_bytes'] / 1e6:.1f} MB | "
            f"{r['bound_bytes'] / 1e6:.1f} MB | "
            f"{r['detect_s']} / {r['update_s']} |"
        )
    if any("also_f1" in r for r in rows):
        lines += [
            "",
            f"Each batch detected once more with `{args.also.name if args.also else '--also'}` "
            + (f"({json.dumps(json.loads(args.also.read_text()))}) " if args.also else "")
            + "on the same version (not used for the update):",
            "",
            "| step | change | F1 / IoU | objects | F1 / IoU, second configuration | objects |",
            "|---|---|---|---|---|---|",
        ]
        for r in rows:
            if "also_f1" in r:
                lines.append(
                    f"| {r['step']} | {r['change']} | {r['f1']:.2f} / {r['iou']:.2f} | {r['objects']} | "
                    f"{r['also_f1']:.2f} / {r['also_iou']:.2f} | {r['also_objects']} |"
                )
        means = [float(np.mean([r[k] for r in rows if "also_f1" in r])) for k in ("f1", "also_f1")]
        lines += ["", f"Mean step F1: {means[0]:.3f}, second configuration {means[1]:.3f}."]
    if probes:
        lines += [
            "",
            "Probes (`ChainConfig.probes`): one more change of an object no step touched, made to the "
            "first state and to the last, photographed from the same cameras; detected on version 1 and "
            f"on the last version ({last.name}). The same change and views on both: what the chain did "
            "to detection.",
            "",
            f"| probe | change | F1 / IoU on v1 | F1 / IoU on {last.name} | registered (v1 / {last.name}) |",
            "|---|---|---|---|---|",
        ]
        for p in probes:
            first, final = p["first"], p["last"]
            lines.append(
                f"| {p['probe']} | {p['change']} ({p['name']}) | {first['f1']:.2f} / {first['iou']:.2f} | "
                f"{final['f1']:.2f} / {final['iou']:.2f} | {first['registered']} / {final['registered']} |"
            )
        f1 = [float(np.mean([p[t]["f1"] for p in probes])) for t in ("first", "last")]
        lines += ["", f"Mean probe F1: {f1[0]:.2f} on v1, {f1[1]:.2f} on {last.name}."]
    publish(lines, MARK, args.write)


if __name__ == "__main__":
    main()
