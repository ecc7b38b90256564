"""GS fit speed and quality on a ``small``-like synthetic scene (256x192, 100 views, wind 0).

1. Quality: one full fit with the fastest backend (preset ``small`` unless --steps/--preset),
   its steps/s, then PSNR on the training views and on the scene's canonical novel views
   (gt/novel, rest pose) against the ground truth the synthetic renderer wrote.
2. Speed: the same training steps (warm-started from that fitted model, densification off)
   with every available rasteriser backend, in this process; the torch reference is the
   baseline (few steps, because it is slow).

    .venv/bin/python benchmarks/bench_gs.py [--steps 3000] [--speed-steps 11] [--scene DIR]

The scene is rendered once with ``plantbench synth`` into benchmarks/out/gs-small-scene.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from baselines.gs.method import GaussianSplatting
from plantbench.bench.method import cameras_of
from plantbench.core.image import read_image
from plantbench.data.layout import load_scene

OUT = Path(__file__).resolve().parent / "out"


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(-10 * np.log10(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)))


def make_scene(dest: Path, size: str, views_per_circle: int, novel: int, spp: int) -> Path:
    if not (dest / "sparse").is_dir():
        subprocess.run([sys.executable, "-m", "plantbench", "synth", str(dest), "--crop", "sugar_beet",
                        "--wind", "0", "--size", size, "--views", str(views_per_circle), "--novel", str(novel),
                        "--spp", str(spp), "--seed", "0"], check=True)
    return dest


def backends() -> list[str]:
    out = ["torch"]
    try:
        import baselines.gs.rasterizer.numba_backend  # noqa: F401

        out.append("numba")
    except ImportError:
        pass
    from baselines.gs.rasterizer import gsplat_available

    if gsplat_available():
        out.append("gsplat")
    return out


def timed_fit(scene, model_dir: Path, config: dict, steps: int, warm_start: Path | None = None) -> dict:
    """Fit and time it; ``rate`` is steps/s between the end of step 1 and the last step
    (the first step, which includes numba's compilation, is left out)."""
    m = GaussianSplatting(config)
    ends: list[float] = []
    t = time.perf_counter()
    r = m.fit(scene, model_dir, steps=steps, seed=0, warm_start=warm_start,
              on_step=lambda step, info: ends.append(time.perf_counter()))
    rate = (len(ends) - 1) / (ends[-1] - ends[0]) if len(ends) > 1 else float("nan")
    return {"method": m, "fit": r, "wall_s": time.perf_counter() - t, "rate": rate}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", type=Path, help="scene folder (default: render benchmarks/out/gs-small-scene)")
    ap.add_argument("--preset", default="small")
    ap.add_argument("--steps", type=int, help="steps of the quality fit (default: the preset's)")
    ap.add_argument("--speed-steps", type=int, default=11, help="steps timed per backend on the fitted model")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    scene_dir = args.scene or make_scene(OUT / "gs-small-scene", "256x192", 25, 10, 64)
    scene = load_scene(scene_dir)
    work = OUT / "gs-bench"
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    avail = backends()
    fast = "gsplat" if "gsplat" in avail else ("numba" if "numba" in avail else "torch")
    # 1. quality: one full fit with the fastest backend
    res = timed_fit(scene, work / "quality", {"preset": args.preset, "backend": fast}, args.steps)
    m, f = res["method"], res["fit"]
    train = [psnr(x.color, read_image(scene.image_path(scene.view(x.name))))
             for x in m.render(f.model_dir, cameras_of(scene))]
    quality = {"backend": fast, "preset": args.preset, "steps": f.steps, "fit_s": f.seconds, "steps_per_s": res["rate"],
               "gaussians": f.stats["gaussians"], "train_psnr": float(np.mean(train)),
               "floaters_removed": f.stats["floaters"]}
    gt_dir = Path(scene_dir) / "gt"
    if gt_dir.is_dir():
        from plantbench.synth.groundtruth import load_ground_truth

        gt = load_ground_truth(scene_dir)
        novel = [psnr(x.color, gt.novel_images[x.name]) for x in m.render(f.model_dir, cameras_of(gt.novel))]
        quality["novel_psnr"] = float(np.mean(novel))
        quality["novel_views"] = len(novel)
    print(json.dumps(quality), flush=True)
    # 2. speed: the same training steps on the fitted model with every backend (no densification)
    rows = []
    for b in avail:
        cfg = {"preset": args.preset, "backend": b, "checkpoint_every": 0, "final_psnr": False,
               "densify_until": 0, "opacity_reset_interval": 0}
        r = timed_fit(scene, work / f"speed-{b}", cfg, args.speed_steps, warm_start=f.model_dir)
        rows.append({"backend": b, "steps_per_s": r["rate"], "gaussians": r["fit"].stats["gaussians"]})
        print(f"{b}: {r['rate']:.3f} steps/s ({rows[-1]['gaussians']} Gaussians)", flush=True)
    for r in rows:
        r["speedup"] = r["steps_per_s"] / rows[0]["steps_per_s"]
    print(json.dumps({"speed": rows, "quality": quality}, indent=1))
    cam = scene.cameras[scene.views[0].camera_id]
    print(f"\n| backend | steps/s on the fitted model ({rows[0]['gaussians']} Gaussians, {cam.width}x{cam.height}) "
          "| speed-up |")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['backend']} | {r['steps_per_s']:.3f} | {r['speedup']:.1f}x |")
    print("\n| preset | steps | backend | fit (s) | steps/s | Gaussians | train PSNR (dB) | novel PSNR (dB) |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {args.preset} | {f.steps} | {fast} | {f.seconds:.0f} | {quality['steps_per_s']:.2f} | "
          f"{quality['gaussians']} | {quality['train_psnr']:.2f} | {quality.get('novel_psnr', float('nan')):.2f} |")


if __name__ == "__main__":
    main()
