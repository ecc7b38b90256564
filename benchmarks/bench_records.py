"""Costs of the eval harness's bookkeeping, each against a baseline measured in the same run.

1. Scene checksum of a scene like the paper's experiments (100 JPEG images at 2016x1512):
   cold (every file hashed) against warm (hashes from ``OUT/.cache/file-hashes.json``).
2. Writing and reading one run record of 100 views with schema validation, against plain
   ``json.dumps``/``json.loads`` of the same record (and jsonschema's validator, which the
   tests use as the reference, for comparison).
3. ``plantbench report`` work on the paper's scale of records (11 scenes x 101 iterations of
   GS+Ours plus 11 GS records): reading + validating, the table, the curves.

    python benchmarks/bench_records.py [--views 100] [--rounds 3]

Times are the best of ``--rounds`` rounds, since the machine may be shared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def best(fn, rounds: int) -> float:
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def make_jpeg_scene(root: Path, n: int, size=(2016, 1512)) -> Path:
    import cv2

    from plantbench.core import Camera, Points3D, Pose, View
    from plantbench.io.colmap import write_model

    (root / "images").mkdir(parents=True)
    rng = np.random.default_rng(0)
    w, h = size
    cam = Camera("PINHOLE", w, h, (0.8 * w, 0.8 * w, w / 2, h / 2))
    views = []
    base = cv2.resize(rng.integers(0, 255, (h // 8, w // 8, 3), dtype=np.uint8), (w, h))
    for i in range(n):
        name = f"img_{i:03d}.jpg"
        img = np.roll(base, 7 * i, axis=1)
        cv2.imwrite(str(root / "images" / name), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        a = 2 * np.pi * i / n
        views.append(View(name, 1, Pose.look_at([np.cos(a), np.sin(a), 1.0], [0, 0, 0]), image_id=i + 1))
    write_model(root / "sparse" / "0", {1: cam}, views, Points3D.empty())
    return root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()

    from record_samples import sample_record

    from plantbench.bench import records
    from plantbench.bench.provenance import HashCache, scene_checksum
    from plantbench.data.layout import load_scene

    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scene = load_scene(make_jpeg_scene(tmp / "scene", args.views))
        size_mb = sum(p.stat().st_size for p in (tmp / "scene" / "images").iterdir()) / 1e6
        cache_file = tmp / "cache.json"

        def cold():
            cache_file.unlink(missing_ok=True)
            c = HashCache(cache_file)
            scene_checksum(scene, c)
            c.save()

        t_cold = best(cold, args.rounds)
        t_warm = best(lambda: scene_checksum(scene, HashCache(cache_file)), args.rounds)
        print(f"\n| scene checksum, {args.views} JPEGs 2016x1512 ({size_mb:.0f} MB) | seconds | ratio |")
        print("|---|---:|---:|")
        print(f"| cold: every file hashed (baseline) | {t_cold:.3f} | 1.00 |")
        print(f"| warm: hashes from the cache file | {t_warm:.4f} | {t_cold / t_warm:.0f}x faster |")

        views = [{f"{m}_{v}": 0.5 for m in ("psnr", "ssim", "lpips") for v in
                  ("direct", "warped", "warped_masked", "canonical")} | {"valid_fraction": 0.9}
                 for _ in range(args.views)]
        rec = sample_record(views=views)
        path = tmp / "rec.json"
        t_dump = best(lambda: path.write_text(json.dumps(rec, indent=1)), args.rounds * 10)
        t_load = best(lambda: json.loads(path.read_text()), args.rounds * 10)
        t_write = best(lambda: records.write_record(rec, path), args.rounds * 10)
        t_read = best(lambda: records.read_record(path), args.rounds * 10)
        from jsonschema import Draft7Validator

        reference = Draft7Validator(records.schema())
        t_ref = best(lambda: reference.validate(json.loads(path.read_text())), args.rounds * 3)
        print(f"\n| one record, {args.views} views ({path.stat().st_size / 1e3:.0f} kB) | ms | ratio |")
        print("|---|---:|---:|")
        print(f"| json.dumps + write (baseline) | {1e3 * t_dump:.2f} | 1.00 |")
        print(f"| write_record: validate + atomic write + fsync | {1e3 * t_write:.2f} | {t_write / t_dump:.1f} |")
        print(f"| read + json.loads (baseline) | {1e3 * t_load:.2f} | 1.00 |")
        print(f"| read_record: parse + validate (fastjsonschema) | {1e3 * t_read:.2f} | {t_read / t_load:.1f} |")
        print(f"| parse + validate with jsonschema (reference validator) | {1e3 * t_ref:.2f} | {t_ref / t_load:.1f} |")

        out = tmp / "runs"
        few = [{k: 0.5 for k in views[0]} for _ in range(10)]
        for s in range(11):
            sid = f"scene{s:02d}"
            records.write_record(sample_record("GS", sid, views=few), records.record_path(out, "GS", sid, 0))
            for it in range(101):
                records.write_record(sample_record("GS+Ours", sid, 0, it, views=few),
                                     records.record_path(out, "GS+Ours", sid, 0, it))
        n = len(records.find_record_files([out]))
        from plantbench.report import make_report
        from plantbench.report.collect import to_runs
        from plantbench.report.plots import plot_curves
        from plantbench.report.tables import build_table

        t_plain = best(lambda: [json.loads(p.read_text()) for p in out.rglob("*.json")], args.rounds)
        t_read_all = best(lambda: records.read_records([out]), args.rounds)
        recs = records.read_records([out])
        t_table = best(lambda: build_table(recs).to_markdown(), args.rounds)
        runs = to_runs(recs)
        t_plot = best(lambda: plot_curves(runs, tmp / "rep"), args.rounds)
        t_all = best(lambda: make_report([out], out=tmp / "rep2", formats=("md", "latex", "csv")), args.rounds)
        print(f"\n| report over {n} records (10 views each) | seconds | ratio |")
        print("|---|---:|---:|")
        print(f"| json.loads of every file (baseline) | {t_plain:.3f} | 1.00 |")
        print(f"| read_records: find + parse + validate | {t_read_all:.3f} | {t_read_all / t_plain:.1f} |")
        print(f"| table (md) from the records | {t_table:.3f} | {t_table / t_plain:.1f} |")
        print(f"| curves (PNG + SVG + CSV) | {t_plot:.3f} | {t_plot / t_plain:.1f} |")
        print(f"| make_report: all of it, 3 formats + curves | {t_all:.3f} | {t_all / t_plain:.1f} |")
    print(f"\nload average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
