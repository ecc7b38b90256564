"""Flow backends and flow-warped metrics at 1008x756 on the CPU.

Prints three markdown tables:
1. each flow backend's cost per image pair and its end-point error on a known smooth warp;
2. flow-warped PSNR + SSIM throughput end to end (flow gt->pred, remap, PSNR, SSIM) per DIS
   preset, against a baseline measured in the same run (the same pipeline with torchmetrics'
   PSNR/SSIM in place of plantbench's OpenCV ones);
3. ``score_views`` (direct + warped + masked PSNR/SSIM, two flows per view) throughput.

RAFT runs with random weights when its checkpoint is absent (timing only; its EPE is then
meaningless and printed as such).

    python benchmarks/bench_flow.py [--threads 2] [--images 20] [--rounds 3] [--raft-repeats 1] [--no-raft]

Times are the best of ``--rounds`` rounds, since the machine may be shared; the load
average at start and end is printed. CPU seconds (all threads of this process) are printed
beside wall seconds: other processes inflate wall time far more than CPU time, and on a
dedicated machine a compute-bound run takes at most its CPU time, so 1 / (CPU s per image)
is a conservative estimate of the throughput there.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

W, H = 1008, 756


def textured(h: int, w: int, seed: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float32)
    for s in (2, 4, 8, 16, 32, 64):
        noise = rng.random((h // s + 2, w // s + 2, 3)).astype(np.float32)
        img += cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)[:h, :w] / 6
    return np.clip(img, 0, 1)


def smooth_flow(h: int, w: int, seed: int, amplitude: float = 6.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    p = rng.uniform(0, 2 * np.pi, 4)
    fx = amplitude * np.sin(2 * np.pi * ys / h + p[0]) + 0.5 * amplitude * np.cos(2 * np.pi * xs / w + p[1])
    fy = 0.7 * amplitude * np.cos(3 * np.pi * xs / w + p[2]) + 0.3 * amplitude * np.sin(2 * np.pi * ys / h + p[3])
    return np.stack([fx, fy], -1).astype(np.float32)


def make_pair(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(gt, pred, truth): gt(x) = pred(x + truth(x)), i.e. truth is the flow gt -> pred."""
    import cv2

    pred = textured(H, W, seed)
    truth = smooth_flow(H, W, seed)
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    gt = cv2.remap(pred, xs + truth[..., 0], ys + truth[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return gt, pred, truth


class Timing(float):
    """A wall time in seconds that also carries ``cpu``: the process CPU seconds (all threads)."""

    cpu: float

    def __new__(cls, wall: float, cpu: float):
        obj = super().__new__(cls, wall)
        obj.cpu = cpu
        return obj

    def __truediv__(self, n):
        return Timing(float(self) / n, self.cpu / n)


def best_of(fn, repeats: int, warmup=None) -> Timing:
    """Smallest wall time (and smallest CPU time) of ``repeats`` calls after one warm-up call
    (``warmup``, default ``fn``), since the machine may be shared."""
    (warmup or fn)()
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return Timing(wall, cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--raft-repeats", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3, help="best of this many rounds for throughput figures")
    ap.add_argument("--no-raft", action="store_true")
    args = ap.parse_args()

    import cv2
    import torch

    cv2.setNumThreads(args.threads)
    torch.set_num_threads(args.threads)

    from plantbench.flow import BACKENDS, estimate_flow, make_estimator, warp
    from plantbench.metrics import psnr, score_views, ssim
    from plantbench.metrics.weights import MissingWeightsError

    print(f"# bench_flow: {W}x{H}, {args.threads} threads, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cpus, opencv {cv2.__version__}, torch {torch.__version__}, "
          f"load average at start {os.getloadavg()[0]:.2f}\n")
    pairs = [make_pair(s) for s in range(args.images)]
    inner = (slice(24, -24), slice(24, -24))

    # 1. flow backends
    print("| backend | flow downsample | s per pair (wall) | CPU s per pair | EPE mean px (inner, 3 pairs) | weights |")
    print("|---|---|---|---|---|---|")
    for name, r in [(b, 1) for b in BACKENDS] + [("dis-medium", 2)]:
        note = "none needed"
        gt, pred, truth = pairs[0]
        warmup = None
        if name == "raft-large":
            if args.no_raft:
                continue
            try:
                est = make_estimator(name)
                note = "raft_large_C_T_V1"
            except MissingWeightsError:
                est = make_estimator(name, random_weights=True)
                note = "absent: RANDOM weights (timing only)"
            repeats = args.raft_repeats
            small = (np.ascontiguousarray(gt[:192, :256]), np.ascontiguousarray(pred[:192, :256]))
            warmup = lambda est=est, small=small: est(*small)  # noqa: E731
        else:
            est = make_estimator(name)
            repeats = 5
        sec = best_of(lambda est=est, gt=gt, pred=pred, r=r: estimate_flow(est, gt, pred, r), repeats, warmup)
        if "RANDOM" in note:
            epe_s = "n/a (random weights)"
        else:
            epe = np.mean([np.linalg.norm(estimate_flow(est, g, p, r) - t, axis=-1)[inner].mean()
                           for g, p, t in pairs[:3]])
            epe_s = f"{epe:.3f}"
        print(f"| {name} | {r} | {sec:.3f} | {sec.cpu:.3f} | {epe_s} | {note} |")

    # 2. warped PSNR + SSIM, end to end
    def torchmetrics_scores(a, b):
        from torchmetrics.functional.image import peak_signal_noise_ratio, structural_similarity_index_measure

        ta, tb = (torch.from_numpy(x).permute(2, 0, 1)[None] for x in (a, b))
        return float(peak_signal_noise_ratio(ta, tb, data_range=1.0)), float(
            structural_similarity_index_measure(ta, tb, data_range=1.0))

    def run(est, scorer, r=1):
        for gt, pred, _ in pairs:
            warped = warp(pred, estimate_flow(est, gt, pred, r))
            scorer(warped, gt)

    ours = lambda a, b: (psnr(a, b), ssim(a, b))  # noqa: E731
    print(f"\n| pipeline (flow + warp + PSNR + SSIM), {args.images} images | images/s (wall) | s/image | "
          "CPU s/image | 1 / CPU s | vs baseline (wall) |")
    print("|---|---|---|---|---|---|")
    rows = []
    for name, r in (("dis-ultrafast", 1), ("dis-fast", 1), ("dis-medium", 1), ("dis-medium", 2)):
        est = make_estimator(name)
        base = best_of(lambda est=est, r=r: run(est, torchmetrics_scores, r), 1) / len(pairs)
        fast = best_of(lambda est=est, r=r: run(est, ours, r), args.rounds) / len(pairs)
        rows.append((name, base, fast))
        label = name if r == 1 else f"{name}, flow at 1/{r}"
        for what, t in (("torchmetrics PSNR/SSIM (baseline)", base), ("plantbench PSNR/SSIM", fast)):
            print(f"| {label}, {what} | {1 / t:.1f} | {t:.3f} | {t.cpu:.3f} | {1 / t.cpu:.1f} | {base / t:.2f}x |")
    # parts of the dis-medium pipeline
    gt, pred, _ = pairs[0]
    est = make_estimator("dis-medium")
    flow = estimate_flow(est, gt, pred)
    warped = warp(pred, flow)
    parts = {"flow dis-medium": lambda: estimate_flow(est, gt, pred), "warp": lambda: warp(pred, flow),
             "psnr": lambda: psnr(warped, gt), "ssim (OpenCV)": lambda: ssim(warped, gt),
             "ssim (torchmetrics)": lambda: torchmetrics_scores(warped, gt)}
    print("\n| step (one 1008x756 image) | ms (wall) | CPU ms |")
    print("|---|---|---|")
    for k, fn in parts.items():
        t = best_of(fn, 5)
        print(f"| {k} | {t * 1000:.1f} | {t.cpu * 1000:.1f} |")

    # 3. score_views, psnr + ssim, all variants
    gts = [p[0] for p in pairs]
    preds = [p[1] for p in pairs]
    print(f"\n| score_views psnr+ssim (direct, warped, warped_masked; 2 flows/view), {args.images} images "
          "| images/s (wall) | CPU s/image |")
    print("|---|---|---|")
    for name in ("dis-fast", "dis-medium"):
        box = {}
        sec = best_of(lambda name=name, box=box: box.setdefault("r", score_views(
            preds, gts, flow=name, metrics=("psnr", "ssim"))), args.rounds) / len(pairs)
        res = box["r"]
        print(f"| {name} (mean psnr_warped {res.mean['psnr_warped']:.2f} dB, direct "
              f"{res.mean['psnr_direct']:.2f} dB) | {1 / sec:.1f} | {sec.cpu:.3f} |")
    print(f"\nload average at end {os.getloadavg()[0]:.2f}; times are the best of {args.rounds} rounds "
          "(torchmetrics baseline: one round)")


if __name__ == "__main__":
    main()
