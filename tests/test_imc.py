"""The +Ours loop: resume after interruptions, any Method inside (stand-ins, external command)."""

from __future__ import annotations

import json
import sys
import textwrap
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import pytest

from baselines.imc.method import MotionCompensation
from colmap_scenes import make_scene
from plantbench.bench.method import CameraSpec, FitResult, Method, Rendering
from plantbench.bench.records import read_records
from plantbench.bench.runner import EvalOptions, run_eval
from plantbench.core.image import read_image
from plantbench.core.scene import Scene
from plantbench.errors import UserError

OPTS = EvalOptions(metrics=("psnr", "ssim"))


class BlurMethod(Method):
    """Stand-in: the 'model' of a view is its (blurred) training image; a warm start blends it
    with the previous model. Deterministic, fast, and its output depends on the training set."""

    name: ClassVar[str] = "blur"
    label: ClassVar[str] = "BLUR"
    supports_warm_start: ClassVar[bool] = True
    fail_on_call: ClassVar[int | None] = None
    calls: ClassVar[int] = 0

    def fit(self, scene: Scene, model_dir: Path, *, images: Mapping[str, Path] | None = None,
            warm_start: Path | None = None, steps: int | None = None, seed: int = 0) -> FitResult:
        type(self).calls += 1
        if type(self).fail_on_call == type(self).calls:
            raise RuntimeError("injected failure inside an iteration")
        model_dir.mkdir(parents=True, exist_ok=True)
        for v in scene.views:
            img = read_image(images[v.name] if images else scene.image_path(v))
            out = cv2.GaussianBlur(img, (5, 5), 1.0)
            if warm_start is not None:
                out = 0.5 * out + 0.5 * np.load(Path(warm_start) / f"{Path(v.name).stem}.npy")
            np.save(model_dir / f"{Path(v.name).stem}.npy", out.astype(np.float32))
        return FitResult(model_dir, steps or 10, 0.01)

    def render(self, model_dir: Path, cameras: Sequence[CameraSpec]) -> Iterator[Rendering]:
        for c in cameras:
            yield Rendering(c.name, np.load(Path(model_dir) / f"{Path(c.name).stem}.npy"))


@pytest.fixture()
def scene_dir(tmp_path):
    return make_scene(tmp_path / "scene", model="PINHOLE", n_views=4, size=(96, 64), ext=".png")


def _run(scene_dir, out, iterations=3):
    cls = MotionCompensation.wrap(BlurMethod)
    return run_eval(cls, [scene_dir], out, config={"iterations": iterations, "imc_flow": "dis-fast"},
                    options=OPTS)


def _final(out) -> dict[int, float]:
    recs = read_records([out / "records"])
    return {r["iteration"]: r["splits"]["input"]["mean"]["psnr_direct"] for r in recs}


def test_loop_writes_one_record_per_iteration_and_named_like_the_paper(scene_dir, tmp_path):
    BlurMethod.calls, BlurMethod.fail_on_call = 0, None
    _run(scene_dir, tmp_path / "out")
    recs = read_records([tmp_path / "out" / "records"])
    assert sorted(r["iteration"] for r in recs) == [0, 1, 2, 3]
    assert {r["label"] for r in recs} == {"BLUR+Ours"}
    base = tmp_path / "out" / "models"
    it1 = next(base.rglob("iter_0001"))
    assert len(list((it1 / "warped").glob("*.png"))) == 4 and (it1 / "warped.json").is_file()
    assert {p.name.split("_", 2)[-1] for p in (it1 / "viz").iterdir()} >= {"render.png", "warped.png", "flow.png"}
    # warm start from the previous iteration, with the reduced budget
    fit = json.loads((it1 / "fit.json").read_text())
    assert fit["stats"]["warm_start"] is True


def test_a_moved_run_folder_resumes_from_its_iterations(scene_dir, tmp_path):
    """Iteration markers name their model folder relatively: a moved run re-scores without refitting."""
    BlurMethod.calls, BlurMethod.fail_on_call = 0, None
    _run(scene_dir, tmp_path / "a", iterations=2)
    marker = next((tmp_path / "a" / "models").rglob("iter_0001/fit.json"))
    assert json.loads(marker.read_text())["model_dir"] == "model"
    (tmp_path / "a").rename(tmp_path / "b")
    record = next(p for p in (tmp_path / "b" / "records").rglob("*.json") if "iter0002" in p.name)
    record.unlink()
    calls = BlurMethod.calls
    summary = _run(scene_dir, tmp_path / "b", iterations=2)
    assert not summary.failed, summary.failed
    assert BlurMethod.calls == calls and len(summary.written) == 1 and record.is_file()


@pytest.mark.parametrize("where", ["between iterations", "inside a fit", "inside the warping"])
def test_resume_after_a_kill_gives_the_same_metrics(scene_dir, tmp_path, monkeypatch, where):
    BlurMethod.calls, BlurMethod.fail_on_call = 0, None
    _run(scene_dir, tmp_path / "ref")
    reference = _final(tmp_path / "ref")
    assert sorted(reference) == [0, 1, 2, 3]

    import plantbench.bench.runner as runner
    import plantbench.core.image as image

    BlurMethod.calls = 0
    if where == "between iterations":  # killed right after iteration 1's record is written
        real_write, written = runner.write_record, []

        def write_then_die(record, path):
            written.append(real_write(record, path))
            if len(written) == 2:
                raise KeyboardInterrupt("killed between iterations")
            return written[-1]

        monkeypatch.setattr(runner, "write_record", write_then_die)
    elif where == "inside a fit":  # the fit of iteration 2 dies
        BlurMethod.fail_on_call = 3
    else:  # killed after the first warped image of iteration 1 is written
        real_image, calls = image.write_image, []

        def die_on_second(path, img, *args, **kwargs):
            calls.append(path)
            if len(calls) == 2:
                raise KeyboardInterrupt("killed while warping")
            return real_image(path, img, *args, **kwargs)

        monkeypatch.setattr(image, "write_image", die_on_second)
    try:
        summary = _run(scene_dir, tmp_path / "out")
        assert summary.failed  # a failing job is reported; a kill propagates
    except KeyboardInterrupt:
        pass
    monkeypatch.undo()
    done_before = set(_final(tmp_path / "out")) if (tmp_path / "out" / "records").exists() else set()
    assert done_before < {0, 1, 2, 3}
    BlurMethod.calls, BlurMethod.fail_on_call = 0, None
    summary = _run(scene_dir, tmp_path / "out")
    assert not summary.failed
    assert BlurMethod.calls == 4 - len(done_before)  # complete iterations are not fitted again
    assert _final(tmp_path / "out") == reference


def test_cold_restart_and_external_method_in_the_loop(scene_dir, tmp_path):
    """A stand-in external command method (cold restart is its only mode) runs in the loop."""
    pytest.importorskip("baselines.external.method")
    from baselines.external.method import ExternalMethod

    tool = tmp_path / "tool dir; x"
    tool.mkdir()
    script = tool / "method.py"
    script.write_text(textwrap.dedent("""
        import shutil, sys, pathlib
        cmd, data, model = sys.argv[1], pathlib.Path(sys.argv[2]), pathlib.Path(sys.argv[3])
        if cmd == "train":
            (model / "imgs").mkdir(parents=True, exist_ok=True)
            for p in (data / "images").iterdir():
                shutil.copy(p, model / "imgs" / p.name)
        else:
            out = model / "renders"; out.mkdir(exist_ok=True)
            for p in (model / "imgs").iterdir():
                shutil.copy(p, out / p.name)
    """))
    cfg = {"train_cmd": f"{sys.executable} '{script}' train ${{dataset_path}} ${{model_path}}",
           "render_cmd": f"{sys.executable} '{script}' render ${{dataset_path}} ${{model_path}}",
           "img_predictions": "${model_path}/renders", "iterations": 2, "imc_flow": "dis-fast"}
    cls = MotionCompensation.wrap(ExternalMethod)
    m = cls(cfg)
    assert m.warm is False
    summary = run_eval(cls, [scene_dir], tmp_path / "out", config=cfg, options=OPTS)
    assert not summary.failed, summary.failed
    recs = read_records([tmp_path / "out" / "records"])
    assert sorted(r["iteration"] for r in recs) == [0, 1, 2]
    # a copy method renders its training images exactly, so the flow is ~0 and every warped set
    # equals the originals (the loop warps the ORIGINALS, never the previous warped set)
    for warped in (tmp_path / "out" / "models").rglob("warped/*.png"):
        original = read_image(scene_dir / "images" / warped.name)
        assert np.abs(read_image(warped) - original).max() <= 2 / 255
    assert len(list((tmp_path / "out" / "models").rglob("warped/*.png"))) == 2 * 4


def test_flow_gates_keep_the_originals_where_the_flow_is_short_or_inconsistent(scene_dir, tmp_path):
    """imc_min_flow / imc_consistency (beyond the paper): identity where a flow is rejected."""
    BlurMethod.calls, BlurMethod.fail_on_call = 0, None
    cls = MotionCompensation.wrap(BlurMethod)
    cfg = {"iterations": 1, "imc_flow": "dis-fast", "imc_min_flow": 1000.0}
    assert not run_eval(cls, [scene_dir], tmp_path / "far", config=cfg, options=OPTS).failed
    it1 = next((tmp_path / "far" / "models").rglob("iter_0001"))
    info = json.loads((it1 / "warped.json").read_text())
    assert info["min_flow_px"] == 1000.0 and {v["kept_fraction"] for v in info["views"]} == {0.0}
    for warped in (it1 / "warped").glob("*.png"):
        assert np.abs(read_image(warped) - read_image(scene_dir / "images" / warped.name)).max() <= 1 / 255
    cfg = {"iterations": 1, "imc_flow": "dis-fast", "imc_consistency": True}
    assert not run_eval(cls, [scene_dir], tmp_path / "fb", config=cfg, options=OPTS).failed
    info = json.loads(next((tmp_path / "fb" / "models").rglob("iter_0001/warped.json")).read_text())
    assert info["consistency"] is True and all(0.0 < v["kept_fraction"] <= 1.0 for v in info["views"])
    with pytest.raises(UserError, match="imc_min_flow >= 0"):
        cls({"imc_min_flow": -1})


def test_iterations_of_another_config_are_never_resumed(scene_dir, tmp_path):
    """Iteration 0 depends on the inner fit only; later ones on the loop settings too."""
    BlurMethod.calls, BlurMethod.fail_on_call = 0, None
    cls = MotionCompensation.wrap(BlurMethod)
    run_eval(cls, [scene_dir], tmp_path / "out", config={"iterations": 1, "imc_flow": "dis-fast"}, options=OPTS)
    assert BlurMethod.calls == 2
    ident = next((tmp_path / "out" / "models").rglob("iter_0001/identity.json"))
    assert json.loads(ident.read_text())["loop"]["imc_flow"] == "dis-fast"
    summary = run_eval(cls, [scene_dir], tmp_path / "out", config={"iterations": 1, "imc_flow": "dis-medium"},
                       options=OPTS, overwrite=True)
    assert not summary.failed and len(summary.written) == 2
    assert BlurMethod.calls == 3  # iteration 0 (same inner fit) kept, iteration 1 refit
    assert json.loads(ident.read_text())["loop"]["imc_flow"] == "dis-medium"
    (ident.parent.parent / "iter_0000" / "identity.json").unlink()  # unknown origin: everything goes
    summary = run_eval(cls, [scene_dir], tmp_path / "out", config={"iterations": 1, "imc_flow": "dis-fast"},
                       options=OPTS, overwrite=True)
    assert not summary.failed and BlurMethod.calls == 5
