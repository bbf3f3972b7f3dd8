"""Load on a running service while a batch job runs: N concurrent clients poll the job and fetch
the latest version (half of them with If-None-Match) for a fixed time.

    .venv/bin/python benchmarks/bench_service_load.py [--work /work/cache/bench_load] [--clients 50]
        [--seconds 60] [--write docs/benchmarks.md]

Starts `scar3d serve` (embedded defaults: SQLite, local folder, one worker process), builds a site's
baseline through the API (the `scar3d demo` scene and settings), then runs the same post-change
batch twice: once alone and once under the load, and reports request latencies (p50/p95/p99, max),
errors, and both jobs' times and outcomes. Run it alone on the machine.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import secrets
import shutil
import sys
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_render import machine, write_section  # noqa: E402

from service.client import Client, WaitPolicy  # noqa: E402
from service.demo import DemoConfig, ServerProcess  # noqa: E402

MARK = "bench_service_load"


async def _load(
    url: str, key: str, job_id: str, site: str, clients: int, seconds: float
) -> dict[str, object]:
    latencies: list[float] = []
    errors: list[str] = []
    statuses: dict[int, int] = {}
    stop = time.monotonic() + seconds
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)

    async def one(index: int, http: httpx.AsyncClient) -> None:
        etag = None
        while time.monotonic() < stop:
            for path in (f"/v1/jobs/{job_id}", f"/v1/sites/{site}/versions/latest"):
                headers = {"If-None-Match": etag} if (etag and index % 2) else {}
                start = time.perf_counter()
                try:
                    answer = await http.get(path, headers=headers)
                except httpx.HTTPError as exc:
                    errors.append(type(exc).__name__)
                    continue
                latencies.append(time.perf_counter() - start)
                statuses[answer.status_code] = statuses.get(answer.status_code, 0) + 1
                if answer.status_code >= 400:
                    errors.append(str(answer.status_code))
                if "versions" in path and answer.status_code == 200:
                    etag = answer.headers.get("ETag")

    headers = {"Authorization": f"Bearer {key}"}
    async with httpx.AsyncClient(base_url=url, headers=headers, limits=limits, timeout=30) as http:
        await asyncio.gather(*(one(i, http) for i in range(clients)))
    ms = np.array(latencies) * 1000
    return {
        "requests": len(latencies),
        "errors": len(errors),
        "error_kinds": sorted(set(errors)),
        "statuses": statuses,
        "rps": len(latencies) / seconds,
        "p50_ms": float(np.percentile(ms, 50)),
        "p95_ms": float(np.percentile(ms, 95)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def _copy_baseline(client: Client, site: str, folder: Path) -> dict[str, object]:
    """Version 1 of a site as the files of an import (PLY, COLMAP model, images)."""
    import zipfile

    shutil.rmtree(folder, ignore_errors=True)
    client.download(site, 1, "bundle.zip", folder / "bundle.zip")
    zipfile.ZipFile(folder / "bundle.zip").extractall(folder)
    root = folder / f"{site}-v1"
    return {
        "images": sorted((root / "images").iterdir()),
        "ply": root / "scene.ply",
        "colmap": sorted((root / "sfm").glob("*.bin")),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--work", type=Path, default=Path("/work/cache/bench_load"))
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    from dataclasses import replace

    from scar3d_core.synthetic import ScenarioConfig, generate_scenario
    from scar3d_core.synthetic.cameras import CameraConfig

    demo = DemoConfig()
    scene = args.work / "scene"
    if not (scene / "changes.json").is_file():
        cams = CameraConfig(pre_views=demo.pre_views, post_views=demo.post_views, test_views=0)
        change = ScenarioConfig(
            layout_seed=demo.layout_seed, change=demo.change, objects=demo.objects, seed=demo.seed
        )
        generate_scenario(scene, replace(change, cameras=cams))
    shutil.rmtree(args.work / "service", ignore_errors=True)
    pipeline = args.work / "pipeline.json"
    pipeline.write_text(json.dumps({"baseline": {"train": {"iterations": demo.train_iterations}},
                                    "update": {"iterations": demo.update_iterations}}))  # fmt: skip
    key = f"s3d_admin_{secrets.token_urlsafe(24)}"
    env = {"SCAR3D_DATA_DIR": str(args.work / "service" / "data"), "SCAR3D_ADMIN_KEY": key,
           "SCAR3D_PIPELINE_CONFIG": str(pipeline)}  # fmt: skip
    server = ServerProcess(args.work / "service", env)
    server.start()
    try:
        with Client(server.url, key) as client:
            # Two sites on the same baseline: the batch runs against version 1 of each, alone and
            # under load (a second batch on one site would compare against the updated version).
            client.create_site("alone")
            build = client.upload_baseline("alone", sorted((scene / "pre" / "images").iterdir()))
            client.wait(build["id"], WaitPolicy(timeout_s=3600))
            client.create_site("load")
            copy = _copy_baseline(client, "alone", args.work / "v1")
            client.wait(client.upload_baseline("load", **copy)["id"], WaitPolicy(timeout_s=600))
            post = sorted((scene / "post" / "images").iterdir())
            jobs = {}
            for label, site in (("alone", "alone"), ("under load", "load")):
                t0 = time.perf_counter()
                job = client.upload_batch(site, post)
                load = None
                if label == "under load":
                    load = asyncio.run(_load(server.url, key, job["id"], site, args.clients, args.seconds))
                done = client.wait(job["id"], WaitPolicy(timeout_s=3600))
                jobs[label] = {
                    "seconds": time.perf_counter() - t0,
                    "state": done["state"],
                    "objects": client.result(job["id"])["objects"],
                    "stages": done["stage_seconds"],
                }
    finally:
        server.stop()
    assert load is not None
    alone, loaded = jobs["alone"], jobs["under load"]
    same = [o["label"] for o in alone["objects"]] == [o["label"] for o in loaded["objects"]]  # type: ignore[index]
    summary = {k: {**v, "objects": len(v["objects"])} for k, v in jobs.items()}  # type: ignore[arg-type]
    print(json.dumps({"load": load, "jobs": summary}, indent=1))
    cells = [str(load["requests"]), str(load["errors"]), f"{load['rps']:.0f}"]
    cells += [f"{load[k]:.1f} ms" for k in ("p50_ms", "p95_ms", "p99_ms")] + [f"{load['max_ms']:.0f} ms"]
    row = "| " + " | ".join(cells) + " |"
    ok = same and alone["state"] == loaded["state"] == "succeeded"
    verdict = "its outcome is unaffected" if ok else "its OUTCOME DIFFERS under load"
    section = f"""<!-- {MARK}:start -->
## Service under load (`benchmarks/bench_service_load.py`)

{args.clients} concurrent clients (one asyncio httpx client, keep-alive) alternately poll
`GET /v1/jobs/{{id}}` and `GET /v1/sites/{{site}}/versions/latest` (half of them with `If-None-Match`,
answered 304) for {args.seconds:.0f} s against `scar3d serve` on the embedded defaults (SQLite, one
worker process) while a batch job (4 photos, the `scar3d demo` scene) runs on the same 2 cores.

| requests | errors | requests/s | p50 | p95 | p99 | max |
|---|---|---|---|---|---|---|
{row}

Status codes: {load["statuses"]}. The same batch alone: {alone["state"]} in {alone["seconds"]:.1f} s
({len(alone["objects"])} change objects); under the load: {loaded["state"]} in {loaded["seconds"]:.1f} s
({len(loaded["objects"])} change objects, {"the same" if same else "different"} labels). The job shares
the two cores with the API and the load generator, so it takes longer; {verdict}.

Machine: {machine()}
<!-- {MARK}:end -->
"""
    if args.write:
        write_section(args.write, section, MARK)
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
