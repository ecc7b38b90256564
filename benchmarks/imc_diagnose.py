"""Why +Ours helps or not on a synthetic scene: the loop's warped training sets against the truth.

For one finished +Ours run folder (the ``model`` folder holding ``iter_XXXX/``) and its
synthetic scene, prints per training set (the originals, the warped set of each iteration,
and an oracle warped set made with the same flow from the CANONICAL image instead of a
rendering):

- PSNR against the canonical images (dB), over all pixels;
- mean |set - canonical| inside the moving region (pixels where the original and canonical
  renders differ, grown by 2 px), i.e. how much motion is left;
- mean |set - original| outside it, i.e. how much the loop edited static pixels.

The oracle row bounds what the flow and warp can do with a perfect rendering; the gap between
it and an iteration's row is the rendering's share (a blurred or wrong rendering pulls the
originals towards its own errors). ``--quality-sweep`` measures where the line lies: it warps
the originals into targets ``canonical + a * (rendering_0 - canonical)`` for a in 0 .. 1,
i.e. renderings whose error has the shape of the iteration-0 GS error at a fraction ``a`` of
its size, and prints each target's PSNR next to that of its warped set.

    .venv/bin/python benchmarks/imc_diagnose.py --scene data/small/sugar_beet-high \\
        --run runs/imc/models/gs-ours/sugar_beet-high/seed0/model [--flow dis-medium] [--quality-sweep]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from baselines.imc.method import auto_upsample
from plantbench.bench.method import cameras_of
from plantbench.bench.registry import get_method
from plantbench.core.image import read_image
from plantbench.data.layout import load_scene
from plantbench.flow import estimate_flow, make_estimator, warp
from plantbench.metrics import psnr
from plantbench.synth.groundtruth import load_ground_truth, moving_region


def cells(images: dict[str, np.ndarray], originals: dict, canonical: dict, moving: dict) -> str:
    """'PSNR | moving-region error | static edit |' of one training set (markdown cells)."""
    p, inside, outside = [], [], []
    for v, img in images.items():
        p.append(psnr(img, canonical[v]))
        m = moving[v]
        if m.any():
            inside.append(float(np.abs(img - canonical[v])[m].mean()))
        if (~m).any():
            outside.append(float(np.abs(img - originals[v])[~m].mean()))
    fin = [x for x in p if np.isfinite(x)]
    ps = f"{np.mean(fin):.2f}" if fin else "inf"
    ins = f"{np.mean(inside):.4f}" if inside else "- (no motion)"
    return f"{ps} | {ins} | {np.mean(outside):.4f} |"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", required=True, type=Path)
    ap.add_argument("--run", required=True, type=Path, help="the +Ours loop folder with iter_XXXX/")
    ap.add_argument("--flow", default="dis-medium", help="flow backend of the oracle row (the loop's own)")
    ap.add_argument("--quality-sweep", nargs="*", type=float, metavar="A",
                    help="warp into canonical + A * (iteration-0 rendering - canonical); default A = 0 .25 .5 .75 1")
    ap.add_argument("--method", default="gs", help="inner method of the run (renders iteration 0)")
    args = ap.parse_args()

    scene = load_scene(args.scene)
    gt = load_ground_truth(args.scene)
    names = [v.name for v in scene.views]
    originals = {n: read_image(scene.image_path(scene.view(n))) for n in names}
    canonical = {n: gt.canonical_images[n] for n in names}
    moving = {n: moving_region(originals[n], canonical[n]) for n in names}

    print(f"scene {args.scene.name}: {len(names)} training views, moving region "
          f"{100 * np.mean([m.mean() for m in moving.values()]):.1f} % of the pixels\n")
    print("| training set | PSNR vs canonical (dB) | moving region: mean abs vs canonical |"
          " static pixels: mean abs edit |")
    print("|---|---|---|---|")
    print(f"| originals | {cells(originals, originals, canonical, moving)}")

    width = scene.cameras[scene.views[0].camera_id].width
    estimator, up = make_estimator(args.flow), auto_upsample(width)

    def warped_into(targets: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {n: warp(originals[n], estimate_flow(estimator, targets[n], originals[n], upsample=up)) for n in names}

    print(f"| oracle: originals warped into the canonical images ({args.flow}, x{up}) | "
          f"{cells(warped_into(canonical), originals, canonical, moving)}")

    for it_dir in sorted(args.run.glob("iter_*")):
        if not (it_dir / "warped.json").is_file():
            continue
        info = json.loads((it_dir / "warped.json").read_text())
        flow = np.mean([v["mean_flow_px"] for v in info["views"]])
        warped = {n: read_image(it_dir / "warped" / Path(n).with_suffix(".png").name) for n in names}
        print(f"| {it_dir.name}: originals warped into the renderings (mean flow {flow:.2f} px) | "
              f"{cells(warped, originals, canonical, moving)}")

    if args.quality_sweep is not None:
        quality_sweep(args, scene, names, originals, canonical, moving, warped_into)


def quality_sweep(args, scene, names, originals, canonical, moving, warped_into) -> None:
    """Rows for targets between the canonical images (a = 0) and the iteration-0 renderings (a = 1)."""
    method = get_method(args.method)()
    render0 = {r.name: r.color for r in method.render(args.run / "iter_0000" / "model", cameras_of(scene))}
    alphas = args.quality_sweep or [0.0, 0.25, 0.5, 0.75, 1.0]
    print("\n| target a | target PSNR vs canonical (dB) | warped set PSNR vs canonical (dB) |"
          " moving region: mean abs vs canonical | static pixels: mean abs edit |")
    print("|---|---|---|---|---|")
    for a in alphas:
        target = {n: np.clip(canonical[n] + a * (render0[n] - canonical[n]), 0, 1).astype(np.float32) for n in names}
        tp = np.mean([psnr(target[n], canonical[n]) for n in names])
        print(f"| {a:.2f} | {tp:.2f} | {cells(warped_into(target), originals, canonical, moving)}")


if __name__ == "__main__":
    main()
