"""Synthetic-scene rendering speed: seconds per frame per Mitsuba variant, and one `small` scene.

1. Per variant (llvm_ad_rgb and the scalar_rgb baseline, each in a fresh process) and image
   size (128x96, 256x192): median seconds per frame over ``--frames`` frames of the tiny
   suite's plant in wind, after two warm-up frames. A frame is one image (``--spp`` samples)
   plus its depth/label pass and the plant update; the parts are reported separately.
2. One scene of the ``small`` suite (100 views: observed + canonical + novel, depth, masks,
   points, models) written end to end with llvm_ad_rgb, with the time per stage.
3. ArUco detection rate (OpenCV, DICT_4X4_50) in the views of circles 1-2 at 256x192, 8
   waypoints per circle, wind ``low``, per crop and marker layout; corner error against the
   projected true corners.

    .venv/bin/python benchmarks/bench_synth.py [--frames 10] [--scene sugar_beet-high] [--skip-frames]
        [--skip-scene] [--skip-markers]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_CHILD = r"""
import json, sys, time
import numpy as np
from plantbench.synth.scene import plan_scene
from plantbench.synth.suites import load_suite
from plantbench.synth.render import MitsubaRenderer
variant, w, h, frames, spp = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
cfg = load_suite("tiny").scenes[0].with_overrides({"render": {"width": w, "height": h},
                                                  "flight": {"views_per_circle": 25, "novel_views": 0}})
plan = plan_scene(cfg)
t = time.perf_counter()
r = MitsubaRenderer(plan.assets, plan.camera, variant, spp=spp)
init = time.perf_counter() - t
rows, cpu = [], []
for i in range(frames + 2):
    c = plan.captures[i]
    p0 = time.process_time()
    t0 = time.perf_counter()
    r.set_frame(c.pose, plan.assets.plant.posed_vertices(plan.motion.angles[i]))
    t1 = time.perf_counter()
    r.render_rgb(i)
    t2 = time.perf_counter()
    r.render_aov()
    t3 = time.perf_counter()
    rows.append((t1 - t0, t2 - t1, t3 - t2))
    cpu.append(time.process_time() - p0)
warm = rows[2:]
med = [float(np.median([x[k] for x in warm])) for k in range(3)]
print(json.dumps({"init_s": init, "first_frame_s": sum(rows[0]), "update_s": med[0], "rgb_s": med[1],
                  "aov_s": med[2], "frame_s": float(np.median([sum(x) for x in warm])),
                  "cpu_s": float(np.median(cpu[2:]))}))
"""


def per_frame(variant: str, size: tuple[int, int], frames: int, spp: int) -> dict:
    proc = subprocess.run([sys.executable, "-c", _CHILD, variant, str(size[0]), str(size[1]), str(frames), str(spp)],
                          capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def small_scene(name: str) -> dict:
    from plantbench.synth.scene import write_scene
    from plantbench.synth.suites import load_suite

    cfg = next(c for c in load_suite("small").scenes if c.name == name)
    cfg = cfg.with_overrides({"render": {"variant": "llvm_ad_rgb"}})
    with tempfile.TemporaryDirectory() as tmp:
        t, p = time.perf_counter(), time.process_time()
        rec = write_scene(cfg, Path(tmp) / name)
        rec["wall_s"], rec["cpu_s"] = time.perf_counter() - t, time.process_time() - p
    return rec


def marker_rates(variant: str) -> list[tuple[str, str, float, int, float]]:
    """(crop, layout, views with >= 1 marker, markers per view, median corner error px) per case."""
    import numpy as np

    from plantbench.core.image import to_uint8
    from plantbench.synth.config import SceneConfig
    from plantbench.synth.markers import detect
    from plantbench.synth.render import MitsubaRenderer
    from plantbench.synth.scene import plan_scene
    from plantbench.synth.suites import WIND_LEVELS

    rows = []
    for layout in ("separate", "ring"):
        for crop in ("bean", "corn", "soybean_green", "soybean_yellow", "sugar_beet"):
            cfg = SceneConfig.from_dict({"seed": 1, "plant": {"crop": crop}, "markers": {"layout": layout},
                                         "wind": {"amplitude": WIND_LEVELS["low"]},
                                         "render": {"width": 256, "height": 192, "texture_px": 1024},
                                         "flight": {"views_per_circle": 8, "novel_views": 0}})
            plan = plan_scene(cfg)
            r = MitsubaRenderer(plan.assets, plan.camera, variant, spp=16)
            hit, count, err = [], [], []
            for i, c in enumerate(plan.captures):
                if c.circle not in (1, 2):
                    continue
                r.set_frame(c.pose, plan.assets.plant.posed_vertices(plan.motion.angles[i]))
                ids, corners = detect(to_uint8(r.render_rgb(i)))
                good = [(m, k) for m, k in zip(ids, corners, strict=True) if m < 4]
                hit.append(bool(good))
                count.append(len(good))
                for m, k in good:
                    truth = plan.camera.project(c.pose.apply(plan.assets.board.markers[m].corners))
                    err.append(float(np.abs(truth - (k + 0.5)).max()))
            rows.append((crop, layout, float(np.mean(hit)), len(hit), float(np.mean(count)),
                         float(np.median(err)) if err else float("nan")))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--scene", default="sugar_beet-high", help="scene of the small suite for part 2")
    ap.add_argument("--skip-frames", action="store_true")
    ap.add_argument("--skip-scene", action="store_true")
    ap.add_argument("--skip-markers", action="store_true")
    args = ap.parse_args()
    from plantbench.synth.variant import choose_variant

    variant, why = choose_variant("auto")
    print(f"# {platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start; "
          f"auto variant: {variant} ({why})")
    if not args.skip_markers:
        print("\n## ArUco detection, circles 1-2 at 256x192 (wind low)\n")
        print("| crop | layout | views with a marker | markers per view (of 4) | median corner error px |")
        print("|---|---|---|---|---|")
        for crop, layout, rate, n, per, err in marker_rates(variant):
            print(f"| {crop} | {layout} | {rate:.2f} ({n} views) | {per:.2f} | {err:.2f} |")
    if args.skip_frames:
        variants, sizes = [], ()
    else:
        print(f"\n## Seconds per frame (median of {args.frames}, {args.spp} spp, warm; scalar_rgb is the baseline)\n")
        print("| size | variant | frame s | image s | depth+mask s | plant update s | first frame s | CPU s/frame "
              "| speed-up |")
        print("|---|---|---|---|---|---|---|---|---|")
        variants = ["scalar_rgb"] + (["llvm_ad_rgb"] if variant == "llvm_ad_rgb" else [])
        sizes = ((128, 96), (256, 192))
    for size in sizes:
        res = {v: per_frame(v, size, args.frames, args.spp) for v in variants}
        for v in variants:
            r = res[v]
            speed = res["scalar_rgb"]["frame_s"] / r["frame_s"]
            print(f"| {size[0]}x{size[1]} | {v} | {r['frame_s']:.3f} | {r['rgb_s']:.3f} | {r['aov_s']:.3f} | "
                  f"{r['update_s']:.3f} | {r['first_frame_s']:.2f} | {r['cpu_s']:.3f} | {speed:.1f}x |")
    if args.skip_scene or variant != "llvm_ad_rgb":
        return
    rec = small_scene(args.scene)
    t, f = rec["timings"], rec["frames"]
    n = f["canonical"] + f["novel"] + f["observed"]
    print(f"\n## One `small` scene ({args.scene}: {f['observed']} observed + {f['canonical']} canonical + "
          f"{f['novel']} novel frames at 256x192, llvm_ad_rgb)\n")
    print("| stage | seconds |")
    print("|---|---|")
    for key, label in (("plan_s", "plant, textures, flight, motion, variant probe"),
                       ("renderer_init_s", "Mitsuba scene build"), ("geometry_s", "plant updates (traverse)"),
                       ("rgb_s", "images"), ("aov_s", "depth + mask passes"), ("encode_s", "PNG encoding"),
                       ("write_s", "points, COLMAP models, mesh, ground truth files")):
        print(f"| {label} | {t[key]:.1f} |")
    print(f"| **total** ({n} frames, {t['total_s'] / n:.3f} s/frame) | **{t['total_s']:.1f}** |")
    print(f"\nCPU time of the scene process: {rec['cpu_s']:.1f} s (both cores); load average at the end "
          f"{os.getloadavg()[0]:.1f}.")


if __name__ == "__main__":
    main()
