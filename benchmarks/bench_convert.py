"""Convert throughput on 8064x6048 JPEGs at R=4, and `plantbench --help` latency.

Baseline and ours run in the same process on the same files: the full `convert_scene` pipeline
(PINHOLE camera, so no undistortion), once with plain full decode + INTER_AREA resize on one
worker, once with libjpeg's reduced decode on two workers, plus the two mixed settings.

    .venv/bin/python benchmarks/bench_convert.py [--images 6]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from colmap_scenes import make_scene  # noqa: E402
from plantbench.data.convert import ConvertOptions, convert_scene  # noqa: E402


def big_scene(root: Path, n: int) -> Path:
    """A PINHOLE scene of n textured 8064x6048 JPEGs (quality 90)."""
    src = make_scene(root / "src", model="PINHOLE", n_views=n, size=(8064, 6048), n_points=50)
    rng = np.random.default_rng(0)
    for p in sorted((src / "images").iterdir()):
        base = rng.uniform(0, 255, (189, 252, 3)).astype(np.uint8)
        img = cv2.resize(base, (8064, 6048), interpolation=cv2.INTER_LINEAR)
        noise = rng.normal(0, 6, img.shape)
        cv2.imwrite(str(p), np.clip(img + noise, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90])
    return src


def time_convert(src: Path, work: Path, decode: str, workers: int, repeats: int) -> tuple[float, dict]:
    times, rec = [], {}
    for _ in range(repeats):
        dst = work / f"dst-{decode}-{workers}"
        shutil.rmtree(dst, ignore_errors=True)
        t = time.perf_counter()
        rec = convert_scene(src, dst, ConvertOptions(factor=4, decode=decode, workers=workers, nerfstudio=False))
        times.append(time.perf_counter() - t)
    return statistics.median(times), rec


def help_latency(repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "plantbench", "--help"], check=True, capture_output=True)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        src = big_scene(work, args.images)
        rows = []
        for decode, workers, label in (("area", 1, "plain decode + area resize, 1 worker (baseline)"),
                                       ("area", 2, "plain decode + area resize, 2 workers"),
                                       ("reduced", 1, "reduced decode, 1 worker"),
                                       ("reduced", 2, "reduced decode, 2 workers (default)")):
            sec, rec = time_convert(src, work, decode, workers, args.repeats)
            rows.append((label, args.images / sec, rec.get("reduced_decode_psnr_db")))
        base = rows[0][1]
        print(f"convert, {args.images} JPEGs 8064x6048 -> 2016x1512 (R=4), median of {args.repeats}\n")
        print("| setting | images/s | speed-up |")
        print("|---|---|---|")
        for label, ips, _ in rows:
            print(f"| {label} | {ips:.2f} | {ips / base:.1f}x |")
        psnr = rows[-1][2]
        print(f"\nreduced decode vs area resize on the first image: {psnr:.1f} dB PSNR")
    print(f"\n`plantbench --help`: {help_latency():.3f} s (median of 5, new process each)")


if __name__ == "__main__":
    main()
