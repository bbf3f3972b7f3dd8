"""Chunk sizes of the version store, replayed on a stored chain of versions.

`bench_chain.py` leaves its versions in `WORK/store` (service/versionstore.py, one site). This
replays them in order into fresh stores, one per chunk configuration, and reports what each
stores: per kind of file the bytes the versions after the first wrote, the total, the chunks
of the last version's `scene.ply` (more chunks, a longer file list per version), and the store's
size on disk at the end (the chunks and every version's file list).

    python benchmarks/bench_chunking.py --store /tmp/chain/store [--site 1] [--records 512,256,128]
        [--write docs/benchmarks.md]

No training or detection runs: the versions are read back as they were stored.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_render import machine, publish  # noqa: E402

from service.storage import Storage  # noqa: E402
from service.versionstore import CHUNKS, ChunkConfig, materialize, read_files, store_version  # noqa: E402

MARK = "bench_chunking"


def _kind(rel: str) -> str:
    """The table's column of a bundle file."""
    if rel.startswith("sfm/folds/"):
        return "folds"
    return rel.split("/")[0] if "/" in rel else rel


def versions(storage: Storage, site: int) -> list[int]:
    """The site's stored version numbers, in order."""
    keys = storage.list(f"sites/{site}/versions")
    return sorted({int(key.split("/")[0]) for key in keys if key.split("/")[0].isdigit()})


def replay(source: Storage, site: int, numbers: list[int], config: ChunkConfig, scratch: Path) -> dict:
    """Store the versions `numbers` of `site` again, in order, each on its predecessor, with chunk
    configuration `config`: {kind: bytes written after the first version}, first version's bytes,
    the last version's `scene.ply` chunk count and the store's bytes at the end."""
    target = Storage(str(scratch / "store"))
    written: dict[str, int] = defaultdict(int)
    first_bytes, base, ply_chunks = 0, None, 0
    seen: set[str] = set()
    for i, number in enumerate(numbers):
        location = f"sites/{site}/versions/{number}"
        folder = materialize(source, location, scratch / f"v{number}")
        store_version(target, folder, location, base, config)
        base = read_files(target, location)
        assert base is not None
        for rel, entry in base.items():
            for digest, size in entry["chunks"]:
                if digest in seen:
                    continue
                seen.add(digest)
                if i == 0:
                    first_bytes += size
                else:
                    written[_kind(rel)] += size
        ply_chunks = len(base.get("scene.ply", {}).get("chunks", []))
        shutil.rmtree(folder)
    stored = sum(p.stat().st_size for p in (scratch / "store").rglob("*") if p.is_file())
    return {"first": first_bytes, "written": dict(written), "ply_chunks": ply_chunks, "stored": stored}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", type=Path, required=True, help="a bench_chain.py run's WORK/store")
    parser.add_argument("--site", type=int, default=1)
    parser.add_argument("--records", default="512,256,128", help="ChunkConfig.records_per_chunk values")
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    source = Storage(str(args.store))
    numbers = versions(source, args.site)
    if len(numbers) < 2:
        raise SystemExit(
            f"{args.store}: site {args.site} holds {len(numbers)} version(s); run bench_chain.py first"
        )
    rows = []
    scale = CHUNKS.max_records_per_chunk // CHUNKS.records_per_chunk  # the cap keeps the default's ratio
    for records in [int(r) for r in args.records.split(",")]:
        config = replace(CHUNKS, records_per_chunk=records, max_records_per_chunk=scale * records)
        t = time.perf_counter()
        with tempfile.TemporaryDirectory() as scratch:
            result = replay(source, args.site, numbers, config, Path(scratch))
        result["records"] = records
        result["seconds"] = time.perf_counter() - t
        rows.append(result)
        total = sum(result["written"].values()) / 1e6
        kinds_mb = {k: round(v / 1e6, 2) for k, v in sorted(result["written"].items())}
        print(f"records_per_chunk {records}: first {result['first'] / 1e6:.1f} MB, later versions "
              f"{total:.1f} MB ({kinds_mb}), {result['ply_chunks']} PLY chunks "
              f"({result['seconds']:.0f} s)", flush=True)  # fmt: skip
    kinds = sorted({k for r in rows for k in r["written"]})
    lines = [
        f"<!-- {MARK}:start -->",
        "## Chunk sizes of the version store (`benchmarks/bench_chunking.py`)",
        "",
        f"{machine()}. The {len(numbers)} versions of a `bench_chain.py` run's store, read back and stored "
        f"again in order into a fresh store per `ChunkConfig.records_per_chunk` (the cap at {scale}x it). "
        "Bytes the versions after the first wrote, per kind of file (MB); PLY chunks: the last version's "
        "`scene.ply`; stored: the whole store at the end, file lists included.",
        "",
        "| records per chunk | first version | "
        + " | ".join(kinds)
        + " | later versions | PLY chunks | stored |",
        "|---" * (len(kinds) + 5) + "|",
    ]
    for r in rows:
        cells = [f"{r['written'].get(k, 0) / 1e6:.2f}" for k in kinds]
        later = sum(r["written"].values()) / 1e6
        lines.append(f"| {r['records']} | {r['first'] / 1e6:.1f} | " + " | ".join(cells)
                     + f" | {later:.1f} | {r['ply_chunks']} | {r['stored'] / 1e6:.1f} MB |")  # fmt: skip
    publish(lines, MARK, args.write)


if __name__ == "__main__":
    main()
