"""+Ours on a tiny synthetic scene where one leaf moves in four of 24 views.

The loop's mechanics are checked with a stand-in method that renders the canonical
(motion-free) truth, the best any reconstruction can do: warping the originals into those
renderings must bring the moving leaf back towards its rest pose (measured against the
canonical images) and must not edit pixels outside the moving region by more than noise.
A wrong flow direction or warping the wrong image fails both.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from baselines.imc.method import MotionCompensation
from plantbench.bench.method import CameraSpec, FitResult, Method, Rendering
from plantbench.core.image import read_image
from plantbench.core.scene import Scene
from plantbench.data.layout import load_scene

MOVING_VIEWS = ("c1_01", "c2_02", "c3_03", "c4_04")


@pytest.fixture(scope="module")
def one_leaf_scene(tmp_path_factory):
    from plantbench.synth.scene import write_scene
    from plantbench.synth.suites import load_suite

    suite = load_suite("tiny", overrides={"wind": {"amplitude": 1.5, "moving_leaves": [2],
                                                   "moving_views": [f"{v}.png" for v in MOVING_VIEWS]},
                                          "flight": {"novel_views": 0}})
    out = tmp_path_factory.mktemp("imc") / "scene"
    write_scene(suite.scenes[0], out)
    return out


def regions(scene_dir: Path, names: Sequence[str]) -> dict:
    """Per view: (moving-region mask, canonical image, original image); the region is where
    the observed and canonical renders differ, grown by 2 px (the leaf's shadow included)."""
    from plantbench.synth.groundtruth import load_ground_truth, moving_region

    gt = load_ground_truth(scene_dir)
    out = {}
    for name in names:
        original = read_image(scene_dir / "images" / name)
        canonical = gt.canonical_images[name]
        out[name] = (moving_region(original, canonical), canonical, original)
    return out


class CanonicalOracle(Method):
    """Stand-in whose 'reconstruction' renders the scene's canonical ground truth."""

    name: ClassVar[str] = "oracle"

    def fit(self, scene: Scene, model_dir: Path, *, images: Mapping[str, Path] | None = None,
            warm_start: Path | None = None, steps: int | None = None, seed: int = 0) -> FitResult:
        model_dir.mkdir(parents=True, exist_ok=True)
        (model_dir / "scene").write_text(str(scene.root))
        return FitResult(model_dir, 0, 0.0)

    def render(self, model_dir: Path, cameras: Sequence[CameraSpec]) -> Iterator[Rendering]:
        from plantbench.synth.groundtruth import load_ground_truth

        gt = load_ground_truth(Path((Path(model_dir) / "scene").read_text()))
        for c in cameras:
            yield Rendering(c.name, gt.canonical_images[c.name])


def test_one_moving_leaf_is_warped_back_to_rest(one_leaf_scene, tmp_path):
    scene = load_scene(one_leaf_scene)
    names = [v.name for v in scene.views]
    moving = [n for n in names if n.split(".")[0] in MOVING_VIEWS]
    reg = regions(one_leaf_scene, names)
    assert all(reg[n][0].sum() > 100 for n in moving), "the leaf must visibly move"
    assert all(reg[n][0].sum() == 0 for n in names if n not in moving)

    method = MotionCompensation.wrap(CanonicalOracle)({"iterations": 2, "imc_flow": "dis-medium"})
    assert [k for k, _, _ in method.fit_iterations(scene, tmp_path / "imc")] == [0, 1, 2]
    for k in (1, 2):
        warped = {n: read_image(tmp_path / "imc" / f"iter_{k:04d}" / "warped" / n) for n in names}
        before = np.mean([np.abs(reg[n][2] - reg[n][1])[reg[n][0]].mean() for n in moving])
        after = np.mean([np.abs(warped[n] - reg[n][1])[reg[n][0]].mean() for n in moving])
        outside = max(np.abs(warped[n] - reg[n][2])[~reg[n][0]].max() for n in names)
        print(f"iteration {k}: moving region |image - canonical| {before:.4f} -> {after:.4f}; "
              f"largest edit outside {outside:.4f}")
        assert after < 0.8 * before
        assert outside < 0.01  # static pixels: below 1 % of the range (flow ~0 there)
