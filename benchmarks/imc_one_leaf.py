"""+Ours on the one-leaf synthetic scene: what the loop does to the training images.

Renders the tiny sugar beet with one leaf displaced in four views (as tests/test_imc_synthetic.py),
runs the loop around a canonical oracle and around GS, and prints per iteration the mean
|image - canonical| inside the moving region, the mean |warped - original| outside it, and the
GS training PSNR (agreement of the training set with one static model).

    .venv/bin/python benchmarks/imc_one_leaf.py [--steps 1000] [--iterations 3] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_imc_synthetic as one_leaf  # noqa: E402

from baselines.gs.method import GaussianSplatting  # noqa: E402
from baselines.imc.method import MotionCompensation  # noqa: E402
from plantbench.core.image import read_image  # noqa: E402
from plantbench.data.layout import load_scene  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--gaussians", type=int, default=20000)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp())
    from plantbench.synth.scene import write_scene
    from plantbench.synth.suites import load_suite

    suite = load_suite("tiny", overrides={"wind": {"amplitude": 1.5, "moving_leaves": [2],
                                                   "moving_views": [f"{v}.png" for v in one_leaf.MOVING_VIEWS]},
                                          "flight": {"novel_views": 0}})
    scene_dir = out / "scene"
    if not scene_dir.exists():
        write_scene(suite.scenes[0], scene_dir)
    scene = load_scene(scene_dir)
    names = [v.name for v in scene.views]
    reg = one_leaf.regions(scene_dir, names)
    print("| inner | iteration | moving region vs canonical | edit outside (mean) | training PSNR |")
    print("|---|---|---|---|---|")
    before = np.mean([np.abs(reg[n][2] - reg[n][1])[reg[n][0]].mean() for n in names if reg[n][0].any()])
    print(f"| originals | 0 | {before:.4f} | - | - |")
    for label, inner, cfg in (("oracle", one_leaf.CanonicalOracle, {}),
                              ("GS", GaussianSplatting, {"preset": "tiny", "max_gaussians": args.gaussians})):
        method = MotionCompensation.wrap(inner)({**cfg, "iterations": args.iterations})
        for k, _, fit in method.fit_iterations(scene, out / label, steps=args.steps):
            psnr = fit.stats.get("train_psnr")
            if k == 0:
                print(f"| {label} | 0 | {before:.4f} | - | {psnr if psnr is None else f'{psnr:.2f}'} |")
                continue
            wd = out / label / f"iter_{k:04d}" / "warped"
            warped = {n: read_image(wd / n) for n in names}
            after = np.mean([np.abs(warped[n] - reg[n][1])[reg[n][0]].mean() for n in names if reg[n][0].any()])
            edit = np.mean([np.abs(warped[n] - reg[n][2])[~reg[n][0]].mean() for n in names])
            print(f"| {label} | {k} | {after:.4f} | {edit:.4f} | {psnr if psnr is None else f'{psnr:.2f}'} |",
                  flush=True)


if __name__ == "__main__":
    main()
