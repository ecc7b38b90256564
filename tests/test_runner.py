"""The eval harness end to end with a stand-in method on tiny scenes made here: records, resume,
crash recovery, stale records, iterative methods, the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from colmap_scenes import make_scene
from plantbench.bench import records, registry
from plantbench.bench.method import FitResult, Method, Rendering
from plantbench.bench.runner import EvalError, EvalOptions, evaluate_model, run_eval
from plantbench.cli import main
from plantbench.core.image import read_image
from plantbench.data.layout import load_scene
from plantbench.errors import UserError

FAST = EvalOptions(metrics=("psnr", "ssim"), flow="dis-fast")
SHIFT = 2  # pixels the stand-in's renders are shifted by


class ShiftedGT(Method):
    """Stand-in: 'fits' by writing a note, 'renders' each view's ground-truth image shifted right."""

    name = "shifted-gt"
    version = "1"
    label = "Shifted"
    calls: dict[str, list] = {"fit": [], "render": []}
    fail_on: set = set()

    def fit(self, scene, model_dir, *, images=None, warm_start=None, steps=None, seed=0):
        model_dir.mkdir(parents=True, exist_ok=True)
        (model_dir / "scene.txt").write_text(str(scene.root))
        type(self).calls["fit"].append((scene.scene_id, seed))
        return FitResult(model_dir, steps or 1, 0.01)

    def render(self, model_dir, cameras):
        root = Path((model_dir / "scene.txt").read_text())
        key = (root.name, model_dir.parent.name)
        type(self).calls["render"].append(key)
        if key in type(self).fail_on:
            raise RuntimeError("simulated crash")
        for cam in cameras:
            img = read_image(root / "images" / cam.name)
            yield Rendering(cam.name, np.roll(img, SHIFT * int(self.config.get("shift", 1)), axis=1))


class Iterative(ShiftedGT):
    """Stand-in for +Ours: iteration k renders with shift SHIFT + 1 - k (3, 2, 1 pixels)."""

    name = "iterative"
    label = "Shifted+Ours"

    def planned_iterations(self):
        return [0, 1, 2]

    def fit_iterations(self, scene, model_dir, *, seed, steps):
        for k in self.planned_iterations():
            d = model_dir / f"iter{k}"
            fit = self.fit(scene, d, seed=seed, steps=steps)
            (d / "shift.txt").write_text(str(SHIFT + 1 - k))
            yield k, d, fit

    def render(self, model_dir, cameras):
        root = Path((model_dir / "scene.txt").read_text())
        shift = int((model_dir / "shift.txt").read_text())
        type(self).calls["render"].append((root.name, model_dir.name))
        for cam in cameras:
            yield Rendering(cam.name, np.roll(read_image(root / "images" / cam.name), shift, axis=1))


@pytest.fixture(autouse=True)
def reset_calls():
    ShiftedGT.calls = {"fit": [], "render": []}
    ShiftedGT.fail_on = set()
    Iterative.calls = ShiftedGT.calls


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    return [make_scene(root / name, model="PINHOLE", n_views=3, size=(64, 48), ext=".png", seed=i)
            for i, name in enumerate(("alpha", "beta"))]


def psnr(a, b):
    return float(10 * np.log10(1.0 / np.mean((a.astype(np.float64) - b) ** 2)))


def test_run_eval_end_to_end(scenes, tmp_path):
    out = tmp_path / "out"
    summary = run_eval(ShiftedGT, scenes, out, seeds=(0, 1), options=FAST, command=["plantbench", "eval"])
    assert summary.ok and len(summary.written) == 4 and not summary.skipped
    assert sorted(ShiftedGT.calls["fit"]) == [("alpha", 0), ("alpha", 1), ("beta", 0), ("beta", 1)]
    for path in summary.written:
        rec = records.read_record(path)  # validates against the schema
        from jsonschema import Draft7Validator

        Draft7Validator(records.schema()).validate(rec)  # and so does the reference validator
        assert path == records.record_path(out, "Shifted", rec["scene"]["id"], rec["seed"])
        assert rec["label"] == "Shifted" and rec["iteration"] is None
        assert rec["method"] == {"name": "shifted-gt", "version": "1", "config": {},
                                 "config_hash": records.config_hash({}), "preset": None}
        split = rec["splits"]["input"]
        scene_dir = next(s for s in scenes if s.name == rec["scene"]["id"])
        assert [v["name"] for v in split["views"]] == ["img_000.png", "img_001.png", "img_002.png"]
        for v in split["views"]:  # the harness paired each render with its own ground truth
            gt = read_image(scene_dir / "images" / v["name"])
            assert v["psnr_direct"] == pytest.approx(psnr(np.roll(gt, SHIFT, axis=1), gt), abs=1e-3)
            assert v["psnr_warped"] > v["psnr_direct"] + 1  # flow undoes most of the shift
            assert 0 < v["valid_fraction"] <= 1
        assert split["mean"]["psnr_direct"] == pytest.approx(np.mean([v["psnr_direct"] for v in split["views"]]))
        assert "lpips" not in json.dumps(split["mean"]) and "fid_direct" not in split["set_metrics"]
        assert "canonical" in rec["skipped"] and rec["flow"]["backend"].startswith("dis")
        assert rec["timings"]["render_s"] >= 0 and rec["timings"]["score_s"] > 0
        assert rec["scene"]["checksum"].startswith("sha256:") and rec["command"] == ["plantbench", "eval"]
        assert rec["environment"]["versions"]["numpy"] == np.__version__
    run = json.loads((out / "run.json").read_text())
    assert run["scenes"] == ["alpha", "beta"] and len(run["written"]) == 4 and run["failed"] == []


def test_rerun_skips_complete_records_and_resumes_a_missing_one(scenes, tmp_path):
    out = tmp_path / "out"
    first = run_eval(ShiftedGT, scenes, out, seeds=(0, 1), options=FAST)
    before = {p: p.read_text() for p in first.written}
    ShiftedGT.calls["fit"].clear()
    ShiftedGT.calls["render"].clear()
    again = run_eval(ShiftedGT, scenes, out, seeds=(0, 1), options=FAST)
    assert not again.written and sorted(again.skipped) == sorted(first.written)
    assert ShiftedGT.calls == {"fit": [], "render": []}
    assert {p: p.read_text() for p in first.written} == before
    lost = records.record_path(out, "Shifted", "beta", 1)
    lost.unlink()  # as if the run had died while scoring this one
    resumed = run_eval(ShiftedGT, scenes, out, seeds=(0, 1), options=FAST)
    assert resumed.written == [lost] and len(resumed.skipped) == 3
    assert ShiftedGT.calls["fit"] == []  # its fit had finished (fit.json) and is reused
    assert ShiftedGT.calls["render"] == [("beta", "seed1")]
    old, new = json.loads(before[lost]), records.read_record(lost)
    assert new["fit"]["reused"] and new["splits"] == old["splits"]


def test_crash_in_one_job_keeps_the_others_and_a_rerun_finishes(scenes, tmp_path):
    out = tmp_path / "out"
    ShiftedGT.fail_on = {("alpha", "seed1")}
    crashed = run_eval(ShiftedGT, scenes, out, seeds=(0, 1), options=FAST)
    assert len(crashed.written) == 3 and len(crashed.failed) == 1
    job, err = crashed.failed[0]
    assert (job.scene_dir.name, job.seed) == ("alpha", 1) and "simulated crash" in err
    assert not records.record_path(out, "Shifted", "alpha", 1).exists()
    assert not list(out.rglob("*.tmp"))
    assert json.loads((out / "run.json").read_text())["failed"][0]["seed"] == 1
    ShiftedGT.fail_on = set()
    ShiftedGT.calls["render"].clear()
    done = run_eval(ShiftedGT, scenes, out, seeds=(0, 1), options=FAST)
    assert done.ok and done.written == [records.record_path(out, "Shifted", "alpha", 1)]
    assert ShiftedGT.calls["render"] == [("alpha", "seed1")]


def test_killed_fit_is_resumed_and_foreign_models_are_cleared(scenes, tmp_path):
    out = tmp_path / "out"
    run_eval(ShiftedGT, scenes[:1], out, options=FAST)
    seed_dir = out / "models" / "Shifted" / "alpha" / "seed0"
    marker = json.loads((seed_dir / "fit.json").read_text())
    assert marker["complete"] and marker["steps"] == 1
    records.record_path(out, "Shifted", "alpha", 0).unlink()
    (seed_dir / "fit.json").write_text(json.dumps({**marker, "complete": False}))
    (seed_dir / "model" / "partial.ckpt").write_text("half")
    run_eval(ShiftedGT, scenes[:1], out, options=FAST)
    assert ShiftedGT.calls["fit"] == [("alpha", 0), ("alpha", 0)]
    assert (seed_dir / "model" / "partial.ckpt").exists()  # a killed fit continues in its folder
    records.record_path(out, "Shifted", "alpha", 0).unlink()
    (seed_dir / "fit.json").unlink()  # unknown origin: the folder is cleared before fitting
    run_eval(ShiftedGT, scenes[:1], out, options=FAST)
    assert not (seed_dir / "model" / "partial.ckpt").exists()


def test_stale_records_need_overwrite(scenes, tmp_path):
    out = tmp_path / "out"
    run_eval(ShiftedGT, scenes[:1], out, options=FAST)
    path = records.record_path(out, "Shifted", "alpha", 0)
    with pytest.raises(UserError, match="another method config") as err:
        run_eval(ShiftedGT, scenes[:1], out, config={"shift": 2}, options=FAST, executor=_Strict())
    assert str(err.value).startswith(str(path)) and "--overwrite" in str(err.value)
    summary = run_eval(ShiftedGT, scenes[:1], out, config={"shift": 2}, options=FAST, overwrite=True)
    rec = records.read_record(summary.written[0])
    assert rec["method"]["config"] == {"shift": 2}
    assert not rec["fit"]["reused"]  # the model of the old config is not reused either


class _Strict:
    def run(self, jobs, fn):
        return [fn(j) for j in jobs]


def test_iterative_method_writes_one_record_per_iteration(scenes, tmp_path):
    out = tmp_path / "out"
    summary = run_eval(Iterative, scenes[:1], out, options=FAST)
    paths = [records.record_path(out, "Shifted+Ours", "alpha", 0, k) for k in (0, 1, 2)]
    assert summary.written == paths
    recs = [records.read_record(p) for p in paths]
    assert [r["iteration"] for r in recs] == [0, 1, 2]
    direct = [r["splits"]["input"]["mean"]["psnr_direct"] for r in recs]
    assert direct[0] < direct[1] < direct[2]
    Iterative.calls["render"].clear()
    assert run_eval(Iterative, scenes[:1], out, options=FAST).skipped == paths
    assert Iterative.calls["render"] == []  # complete: the loop is not even started
    paths[1].unlink()
    again = run_eval(Iterative, scenes[:1], out, options=FAST)
    assert again.written == [paths[1]] and Iterative.calls["render"] == [("alpha", "iter1")]

    from plantbench.report import make_report

    table, _ = make_report([out], iterations="all", with_reported=False)
    assert [r.method for r in table.rows] == ["Shifted+Ours-0", "Shifted+Ours-1", "Shifted+Ours-2"]


def test_evaluate_model_for_an_outer_loop(scenes, tmp_path):
    scene = load_scene(scenes[0])
    method = ShiftedGT()
    fit = method.fit(scene, tmp_path / "m", seed=5)
    rec = evaluate_model(method, scene, tmp_path / "m", seed=5, iteration=7, fit=fit, label="X+Ours",
                         options=FAST, renders_dir=tmp_path / "renders")
    path = records.write_record(rec, records.record_path(tmp_path, rec["label"], rec["scene"]["id"], 5, 7))
    assert records.read_record(path)["iteration"] == 7 and rec["fit"]["steps"] == 1
    saved = read_image(tmp_path / "renders" / "input" / "img_001.png")
    gt = read_image(scenes[0] / "images" / "img_001.png")
    assert np.abs(saved - np.roll(gt, SHIFT, axis=1)).max() <= 1 / 255 + 1e-6


def test_protocol_violations_are_reported(scenes, tmp_path):
    class WrongSize(ShiftedGT):
        def render(self, model_dir, cameras):
            for cam in cameras:
                yield Rendering(cam.name, np.zeros((8, 8, 3), np.float32))

    scene = load_scene(scenes[0])
    WrongSize().fit(scene, tmp_path / "m")
    with pytest.raises(EvalError, match=r"rendered 'img_000.png' as \(8, 8, 3\), expected \(48, 64, 3\)"):
        evaluate_model(WrongSize(), scene, tmp_path / "m", options=FAST)
    summary = run_eval(WrongSize, scenes[:1], tmp_path / "out", options=FAST)
    assert len(summary.failed) == 1 and "EvalError" in summary.failed[0][1]


def test_scene_ids_must_be_unique(scenes, tmp_path):
    other = tmp_path / "elsewhere" / "alpha"
    shutil.copytree(scenes[0], other)
    with pytest.raises(UserError, match="two scenes share the id 'alpha'"):
        run_eval(ShiftedGT, [scenes[0], other], tmp_path / "out", options=FAST)


def test_cli_eval_and_report(scenes, tmp_path, monkeypatch, capsys):
    real = registry.get_method
    monkeypatch.setattr(registry, "get_method", lambda name: ShiftedGT if name == "shifted-gt" else real(name))
    out = tmp_path / "out"
    argv = ["eval", "shifted-gt", "--scenes", str(scenes[0].parent), "--out", str(out), "--seeds", "0", "1",
            "--metrics", "psnr", "ssim", "--flow", "dis-fast", "--set", "shift=1", "--label", "GS"]
    main(argv)
    assert "4 record(s) written, 0 already complete, 0 failed" in capsys.readouterr().out
    main(argv)
    assert "0 record(s) written, 4 already complete" in capsys.readouterr().out
    rec = records.read_record(records.record_path(out, "GS", "alpha", 1))
    assert rec["method"]["config"] == {"shift": 1}
    assert rec["command"] == ["plantbench", "eval", "shifted-gt", "--scenes", str(scenes[0].parent), "--out",
                              str(out), "--seeds", "0", "1", "--set", "shift=1", "--label", "GS", "--flow",
                              "dis-fast", "--metrics", "psnr", "ssim"]
    main(["report", str(out)])
    md = capsys.readouterr().out
    assert "| GS | measured | 2 | 4 |" in md and "| GS | reported | 11 |" in md
    row = next(line for line in md.splitlines() if line.startswith("| GS | measured"))
    assert row.count("—") == 2  # LPIPS and FID were not asked for: dashes, not numbers
    with pytest.raises(SystemExit) as exc:
        main(["eval", "shifted-gt", "--scenes", str(scenes[0]), "--out", str(out), "--metrics", "psnr", "bleu"])
    assert exc.value.code == 2
    assert "unknown metric(s) bleu" in capsys.readouterr().err


class CanonicalShifted(ShiftedGT):
    """Stand-in for a motion-compensating method: renders the canonical ground truth, shifted."""

    name = "canonical-shifted"
    label = "Canon"

    def render(self, model_dir, cameras):
        from plantbench.synth.groundtruth import load_ground_truth

        gt = load_ground_truth(Path((model_dir / "scene.txt").read_text()))
        for cam in cameras:
            source = gt.novel_images if cam.name in gt.novel_names else gt.canonical_images
            yield Rendering(cam.name, np.roll(source[cam.name], 1, axis=1))


@pytest.fixture(scope="module")
def synthetic_scene(tmp_path_factory):
    from plantbench.synth.config import SceneConfig
    from plantbench.synth.scene import write_scene

    cfg = SceneConfig.from_dict({"name": "tiny", "seed": 1, "wind": {"amplitude": 0.5},
                                 "flight": {"views_per_circle": 3, "tilts_deg": [45.0, 55.0], "novel_views": 2},
                                 "render": {"width": 64, "height": 48, "spp": 4, "texture_px": 128, "points": 300,
                                            "mesh_detail": 0.3}})
    out = tmp_path_factory.mktemp("synth") / "tiny"
    write_scene(cfg, out)
    return out


def test_synthetic_scene_scores_canonical_and_novel_views(synthetic_scene, tmp_path):
    from plantbench.synth.groundtruth import load_ground_truth

    out = tmp_path / "out"
    summary = run_eval(CanonicalShifted, [synthetic_scene.parent], out, options=FAST)  # a data root
    assert summary.ok, summary.failed
    assert len(summary.written) == 1  # gt/novel is a scene folder too, but part of this scene
    rec = records.read_record(summary.written[0])
    gt = load_ground_truth(synthetic_scene)
    inp, novel = rec["splits"]["input"], rec["splits"]["novel"]
    assert [v["name"] for v in inp["views"]] == sorted(gt.view_names)
    assert [v["name"] for v in novel["views"]] == sorted(gt.novel_names) and novel["n_views"] == 2
    assert "canonical" not in rec["skipped"]
    for v in inp["views"]:
        can = gt.canonical_images[v["name"]]
        assert v["psnr_canonical"] == pytest.approx(psnr(np.roll(can, 1, axis=1), can), abs=1e-3)
    for v in novel["views"]:  # held-out views are canonical renders: both references agree
        assert v["psnr_direct"] == pytest.approx(v["psnr_canonical"])
        ref = gt.novel_images[v["name"]]
        assert v["psnr_direct"] == pytest.approx(psnr(np.roll(ref, 1, axis=1), ref), abs=1e-3)

    from plantbench.report import make_report

    table, _ = make_report([out], mode="canonical", split="novel", with_reported=False)
    assert table.rows[0].values["psnr"] == pytest.approx(novel["mean"]["psnr_canonical"])
    only_input = run_eval(CanonicalShifted, [synthetic_scene], tmp_path / "o2",
                          options=EvalOptions(metrics=("psnr",), flow="dis-fast", splits=("input",)))
    assert list(records.read_record(only_input.written[0])["splits"]) == ["input"]
