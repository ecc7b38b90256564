"""Synthetic scenes: plants, wind, flight, Mitsuba renders, the scene folder and its ground truth.

One tiny scene is rendered per module (``tiny`` fixture); the wind and variant checks render a
few extra frames at 128x96 or less.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from plantbench.core.image import read_image
from plantbench.core.scene import CROPS
from plantbench.data.layout import load_scene
from plantbench.errors import UserError
from plantbench.synth.config import SceneConfig
from plantbench.synth.files import read_png
from plantbench.synth.flight import dji_mini3_camera, ideal_flight
from plantbench.synth.groundtruth import is_synthetic, load_ground_truth
from plantbench.synth.plants import make_plant
from plantbench.synth.scene import plan_scene, write_scene
from plantbench.synth.suites import load_suite
from plantbench.synth.wind import GustField, WindConfig, downwash, leaf_motion

REPO = Path(__file__).resolve().parents[1]


def tiny_config() -> SceneConfig:
    return load_suite("tiny").scenes[0]


def small_config(**wind) -> SceneConfig:
    """The tiny plant with 2 views per circle and few points: cheap extra renders."""
    return tiny_config().with_overrides({"wind": wind, "flight": {"views_per_circle": 2, "novel_views": 0},
                                         "render": {"points": 300}})


def all_files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def mad_inside_outside(scene: Path) -> tuple[float, float]:
    ins, outs = [], []
    for v in load_scene(scene).views:
        a = read_image(scene / "images" / v.name)
        b = read_image(scene / "gt" / "canonical" / "images" / v.name)
        m = (read_png(scene / "gt" / "canonical" / "mask" / v.name) == 1) | \
            (read_png(scene / "gt" / "observed" / "mask" / v.name) == 1)
        d = np.abs(a - b).mean(axis=-1)
        ins.append(d[m].mean())
        outs.append(d[~m].mean())
    return float(np.mean(ins)), float(np.mean(outs))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "tiny"
    result = write_scene(tiny_config(), out)
    assert result["status"] == "written"
    return out


@pytest.fixture(scope="module")
def wind_series(tmp_path_factory) -> dict[float, Path]:
    root = tmp_path_factory.mktemp("wind")
    out = {}
    for a in (0.0, 0.3, 1.0):
        out[a] = root / f"w{a}"
        write_scene(small_config(amplitude=a), out[a])
    return out


# -- plants, wind, flight (numpy only) -------------------------------------------------------------
@pytest.mark.parametrize("crop", sorted(CROPS))
def test_plants_are_seeded_and_grow(crop):
    a = make_plant(crop, 0.5, seed=3, atlas_px=128)
    b = make_plant(crop, 0.5, seed=3, atlas_px=128)
    c = make_plant(crop, 0.5, seed=4, atlas_px=128)
    assert np.array_equal(a.rest_vertices(), b.rest_vertices()) and np.array_equal(a.atlas, b.atlas)
    va, vc = a.rest_vertices(), c.rest_vertices()
    assert not (va.shape == vc.shape and np.array_equal(va, vc))
    big = make_plant(crop, 1.0, seed=3, atlas_px=128)
    small = make_plant(crop, 0.0, seed=3, atlas_px=128)
    assert big.extent()[0] > small.extent()[0] and len(big.leaves) >= len(small.leaves)
    assert a.rest_vertices()[:, 2].min() >= -0.011  # only the beet crown dips 1 cm into the soil
    assert len(a.faces) and a.faces.max() < len(a.rest_vertices())


def test_crops_are_recognisable():
    corn = make_plant("corn", 0.5, 1, 128)
    assert {lf.kind for lf in corn.leaves} == {"strap"}
    az = [np.arctan2(lf.frame[1, 0], lf.frame[0, 0]) for lf in corn.leaves]
    turns = np.abs(np.angle(np.exp(1j * np.diff(az))))
    assert np.all(turns > np.radians(120))  # alternating up the stalk
    heights = [lf.origin[2] for lf in corn.leaves]
    assert np.all(np.diff(heights) > 0)
    def slenderness(plant):  # reach from the attachment / width
        return [np.linalg.norm(lf.mesh.vertices, axis=1).max() / np.ptp(lf.mesh.vertices[:, 1]) for lf in plant.leaves]

    beet = make_plant("sugar_beet", 0.5, 1, 128)
    assert min(slenderness(corn)) > 3.5 > max(slenderness(beet))  # strap leaves vs broad leaves
    assert {lf.kind for lf in beet.leaves} == {"rosette"} and len(beet.leaves) >= 10
    assert max(lf.origin[2] for lf in beet.leaves) < 0.05  # from the ground
    bean = make_plant("bean", 0.5, 1, 128)
    assert [lf.kind for lf in bean.leaves][:2] == ["unifoliate"] * 2
    assert "trifoliate" in {lf.kind for lf in bean.leaves}
    green = make_plant("soybean_green", 0.5, 1, 256).atlas.reshape(-1, 3).mean(0)
    yellow = make_plant("soybean_yellow", 0.5, 1, 256).atlas.reshape(-1, 3).mean(0)
    assert green[1] > green[0] and yellow[0] > yellow[1] * 0.95 and yellow[0] > green[0] + 40


def test_leaf_motion_amplitude_and_restriction():
    cfg = tiny_config()
    plant = make_plant(cfg.plant.crop, cfg.plant.growth, cfg.seed, 128)
    views = ideal_flight(cfg.flight, dji_mini3_camera(128, 96), plant.aim_point(), 0.4, cfg.seed)
    assert not leaf_motion(plant, views, WindConfig(amplitude=0.0), 1).angles.any()
    low = leaf_motion(plant, views, WindConfig(amplitude=0.3), 1).angles
    high = leaf_motion(plant, views, WindConfig(amplitude=1.0), 1).angles
    assert 0 < np.abs(low).mean() < np.abs(high).mean()
    restricted = leaf_motion(plant, views, WindConfig(amplitude=1.0, moving_leaves=(2,),
                                                      moving_views=(views[3].name,)), 1).angles
    moved = np.argwhere(np.any(restricted != 0, axis=2))
    assert moved.tolist() == [[3, 2]]
    for i, lf in enumerate(plant.leaves):  # posed leaves stay above the soil
        for v in range(len(views)):
            assert lf.posed(*high[v, i])[:, 2].min() >= 0.0029


def test_gusts_are_spatially_correlated_and_downwash_is_local():
    rng = np.random.default_rng(0)
    samples = []
    for s in range(300):
        g = GustField.draw(WindConfig(gust_length_m=0.6), np.random.default_rng(s))
        x = np.array([[0, 0, 0.1], [0.05, 0, 0.1], [0.3, 0, 0.1], [3.0, 0, 0.1]])
        samples.append(g(x, rng.uniform(0, 1000)) @ g.direction)
    c = np.corrcoef(np.array(samples).T)[0]
    assert c[1] > 0.8 and c[1] > c[2] > abs(c[3]) and abs(c[3]) < 0.3  # correlation falls with distance
    assert 0.8 < np.std(np.array(samples)[:, 0]) < 1.2  # unit RMS along the wind
    below = downwash(np.array([[0, 0, 0.1]]), np.array([0, 0, 1.0]))[0]
    aside = downwash(np.array([[1.5, 0, 0.1]]), np.array([0, 0, 1.0]))[0]
    assert below[2] < 0 and np.linalg.norm(below) > 5 * np.linalg.norm(aside)


def test_flight_pattern_of_the_paper():
    cam = dji_mini3_camera(2016, 1512)
    assert cam.fx == pytest.approx(1400.0) and np.degrees(cam.fov_x) == pytest.approx(71.5, abs=0.5)
    assert dji_mini3_camera(256, 192).fx == pytest.approx(1400.0 * 256 / 2016)
    cfg = SceneConfig().flight
    aim = np.array([0.0, 0.0, 0.15])
    views = ideal_flight(cfg, cam, aim, 0.4, seed=0)
    assert len(views) == 100 and [v.name for v in views] == sorted(v.name for v in views)
    times = np.array([v.capture_time for v in views])
    assert np.all(np.diff(times) > 0) and times[25] - times[24] > times[1] - times[0]
    assert times[24] - times[0] == pytest.approx(450 * 24 / 25)
    by_circle = {c: [v for v in views if v.circle == c] for c in (1, 2, 3, 4)}
    assert [len(v) for v in by_circle.values()] == [25] * 4
    h = {c: np.mean([v.uav_position[2] for v in vs]) for c, vs in by_circle.items()}
    r = {c: np.mean([np.linalg.norm(v.uav_position[:2]) for v in vs]) for c, vs in by_circle.items()}
    assert h[1] == pytest.approx(h[2]) and h[3] == pytest.approx(h[4]) and h[3] > h[1]
    assert r[2] < r[1] and r[4] < r[3] and r[4] < r[1]
    for c, tilt in zip((1, 2, 3, 4), (40, 50, 50, 60), strict=True):
        for v in by_circle[c]:
            axis = v.pose.R[2]  # optical axis in world coordinates
            assert np.degrees(np.arcsin(-axis[2])) == pytest.approx(tilt, abs=1e-6)
            assert np.degrees(v.tilt) == pytest.approx(tilt)
            uv = cam.project(v.pose.apply(aim[None]))[0]
            assert np.allclose(uv, [cam.cx, cam.cy], atol=1e-6)  # aimed at the plant centre
    jittered = ideal_flight(SceneConfig().with_overrides({"flight": {"jitter_position_m": 0.05}}).flight,
                            cam, aim, 0.4, seed=0)
    d = [np.linalg.norm(a.pose.center - b.pose.center) for a, b in zip(views, jittered, strict=True)]
    assert 0.01 < np.mean(d) < 0.2


def test_config_errors_name_the_source(tmp_path):
    with pytest.raises(UserError) as e:
        SceneConfig.from_dict({"plant": {"crop": "maize2"}}, "x.toml")
    assert str(e.value) == ("x.toml: unknown crop 'maize2'; use one of bean, corn, soybean_green, "
                            "soybean_yellow, sugar_beet")
    with pytest.raises(UserError) as e:
        SceneConfig.from_dict({"render": {"widht": 3}}, "x.toml")
    assert str(e.value) == ("x.toml: unknown key render.widht; known keys here: height, max_depth, "
                            "mesh_detail, points, spp, texture_px, variant, width")
    with pytest.raises(UserError, match="render.spp = 'many' is not an integer"):
        SceneConfig.from_dict({"render": {"spp": "many"}})
    bad = tmp_path / "bad.toml"
    bad.write_text('[suite]\nname = "b"\n[[scenes]]\nname = "a"\nwind = { amplitude = "gale" }\n')
    with pytest.raises(UserError) as e:
        load_suite(bad)
    assert str(e.value) == f"{bad}: unknown wind level 'gale'; use a number >= 0 or one of none, low, high"
    with pytest.raises(UserError, match="unknown suite 'huge'"):
        load_suite("huge")


def test_suites_are_data():
    tiny = load_suite("tiny")
    assert len(tiny.scenes) == 1
    s = tiny.scenes[0]
    assert (s.render.width, s.render.height) == (128, 96)
    assert s.flight.views_per_circle * len(s.flight.tilts_deg) == 24
    small = load_suite("small")
    assert len(small.scenes) == 15 and {c.plant.crop for c in small.scenes} == set(CROPS)
    assert {c.wind.amplitude for c in small.scenes} == {0.0, 0.3, 1.0}
    assert all(c.render.width == 256 and c.flight.views_per_circle == 25 for c in small.scenes)
    paper = load_suite("paper")
    assert all((c.render.width, c.render.height) == (2016, 1512) for c in paper.scenes)


# -- rendered scenes ----------------------------------------------------------------------------------
def test_scene_loads_unchanged(tiny):
    scene = load_scene(tiny)
    assert len(scene.views) == 24 and scene.crop == "sugar_beet"
    assert scene.extra["synthetic"] is True and scene.extra["seed"] == 1
    v = scene.view("c3_02.png")
    assert v.circle == 3 and np.degrees(v.gimbal_tilt) == pytest.approx(50) and v.capture_time > 0
    assert scene.cameras[1].width == 128 and len(scene.points) > 500
    err = scene.reprojection_errors()
    assert len(err) > 5000 and err.max() < 1e-6
    assert all(len(v.point3d_ids) > 50 for v in scene.views)
    assert is_synthetic(tiny) and not (tiny.parent / ".tiny.partial").exists()
    from plantbench.data.layout import discover_scenes

    assert discover_scenes(tiny.parent) == [tiny]  # gt/novel is the scene's data, not a scene


def test_sparse_points_project_inside_masks(tiny):
    gt = load_ground_truth(tiny)
    label = dict(zip(gt.points["ids"].tolist(), gt.points["label"].tolist(), strict=True))
    hits = {0: [], 1: []}
    for v in load_scene(tiny).views:
        mask = gt.canonical_labels[v.name]
        uv = np.floor(v.keypoints).astype(int)
        got = mask[uv[:, 1], uv[:, 0]]
        want = np.array([label[i] for i in v.point3d_ids])
        for lab in (0, 1):
            hits[lab].extend(got[want == lab] == lab)
    assert len(hits[1]) > 2000 and np.mean(hits[1]) > 0.97  # plant points on plant pixels
    assert np.mean(hits[0]) > 0.97  # soil points on soil


def test_ground_truth_api(tiny):
    import open3d as o3d

    gt = load_ground_truth(tiny)
    assert gt.seed == 1 and gt.variant in ("llvm_ad_rgb", "scalar_rgb") and len(gt.canonical_images) == 24
    name = gt.view_names[0]
    img, depth, mask = gt.canonical_images[name], gt.canonical_depths[name], gt.canonical_masks[name]
    assert img.shape == (96, 128, 3) and img.dtype == np.float32 and depth.shape == mask.shape == (96, 128)
    assert 0.01 < mask.mean() < 0.6 and np.all(depth > 0)  # soil everywhere below the horizon
    assert np.median(depth[mask]) < np.median(depth[~mask])  # the plant stands above the soil
    assert gt.novel is not None and len(gt.novel.views) == 4 and set(gt.novel_images) == set(gt.novel_names)
    assert gt.novel_images[gt.novel_names[0]].shape == (96, 128, 3)
    mesh = o3d.io.read_triangle_mesh(str(gt.mesh_path))
    assert len(mesh.vertices) == len(gt.plant_mesh["vertices"]) and mesh.has_vertex_colors()
    assert np.allclose(np.asarray(mesh.vertices), gt.plant_mesh["vertices"], atol=1e-6)
    m = gt.motion
    assert m.angles.shape == (24, len(m.length), 4) and m.capture_time[0] == 0.0
    moved = next(n for n in gt.view_names if len(m.displaced_leaves(n)))
    posed = gt.posed_plant_vertices(moved)
    assert posed.shape == gt.plant_mesh["vertices"].shape
    assert not np.allclose(posed, gt.plant_mesh["vertices"])
    cfg = plan_scene(tiny_config())
    i = gt.view_names.index(moved)
    assert np.array_equal(posed, cfg.assets.plant.posed_vertices(cfg.motion.angles[i]))
    assert len(gt.markers["markers"]) == 4 and np.array(gt.markers["markers"][0]["corners"]).shape == (4, 3)
    with pytest.raises(UserError, match="no synthetic ground truth"):
        load_ground_truth(tiny / "images")


def test_wind_zero_is_static_and_motion_grows_with_amplitude(wind_series):
    s0 = wind_series[0.0]
    for v in load_scene(s0).views:
        assert (s0 / "images" / v.name).read_bytes() == (s0 / "gt" / "canonical" / "images" / v.name).read_bytes()
    (in_lo, out_lo), (in_hi, out_hi) = mad_inside_outside(wind_series[0.3]), mad_inside_outside(wind_series[1.0])
    assert 0.01 < in_lo < in_hi
    assert out_lo < 0.01 and out_hi < 0.01 and out_hi < 0.1 * in_hi  # only shadows move outside the plant


def test_moving_leaves_only_where_asked(tmp_path):
    plan = plan_scene(small_config(amplitude=1.0))
    target = plan.captures[1].name
    cfg = small_config(amplitude=1.0, moving_leaves=[0], moving_views=[target])
    out = tmp_path / "one-leaf"
    write_scene(cfg, out)
    for v in load_scene(out).views:
        same = (out / "images" / v.name).read_bytes() == (out / "gt" / "canonical" / "images" / v.name).read_bytes()
        assert same == (v.name != target)
    assert load_ground_truth(out).motion.displaced_leaves(target).tolist() == [0]


def test_a_simulated_flight_replaces_the_waypoints(tmp_path):
    from dataclasses import replace

    from plantbench.core.geometry import Pose

    cfg = small_config(amplitude=0.3)
    ideal = plan_scene(cfg).captures
    shifted = [replace(c, name=f"sim_{k:03d}.png", capture_time=10.0 * k,
                       pose=Pose(c.pose.R, c.pose.t + [0.01 * k, 0.0, 0.0])) for k, c in enumerate(ideal[:3])]
    out = tmp_path / "sim"
    write_scene(cfg, out, captures=shifted)
    scene = load_scene(out)
    assert [v.name for v in scene.views] == [c.name for c in shifted]
    for v, c in zip(scene.views, shifted, strict=True):
        assert np.allclose(v.pose.t, c.pose.t) and v.capture_time == pytest.approx(c.capture_time)
    assert write_scene(cfg, out, captures=shifted)["status"] == "exists"
    with pytest.raises(UserError, match="different config"):
        write_scene(cfg, out)  # the ideal flight is another scene


def test_same_seed_same_bytes_and_rerun_is_a_noop(tiny, tmp_path):
    out = tmp_path / "suite"
    cmd = [sys.executable, "-m", "plantbench", "synth", "--suite", "tiny", str(out)]
    first = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert first.returncode == 0, first.stderr
    scene = out / tiny_config().name
    a, b = all_files(tiny), all_files(scene)
    a.pop("run.json"), b.pop("run.json")
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a), [k for k in a if a[k] != b.get(k)][:5]
    stamp = (scene / "images" / "c1_00.png").stat().st_mtime_ns
    again = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert again.returncode == 0 and "exists:" in again.stdout
    assert (scene / "images" / "c1_00.png").stat().st_mtime_ns == stamp
    assert json.loads((out / "suite.json").read_text())["scenes"] == [tiny_config().name]


def test_killed_run_resumes_from_partial_frames(tiny, tmp_path):
    from plantbench.synth.files import write_json
    from plantbench.synth.scene import _identity

    cfg = tiny_config()
    out = tmp_path / "tiny"
    partial = tmp_path / ".tiny.partial"
    shutil.copytree(tiny / "images", partial / "images")  # as if killed after the observed frames
    shutil.copytree(tiny / "gt" / "canonical", partial / "gt" / "canonical")
    shutil.copytree(tiny / "gt" / "observed", partial / "gt" / "observed")
    for p in list((partial / "images").iterdir())[:3]:
        p.unlink()
    write_json(partial / "identity.json", _identity(cfg, None))
    result = write_scene(cfg, out)
    assert result["frames"]["observed"] == 3 and result["frames"]["canonical"] == 0
    assert result["frames"]["novel"] == 4 and result["frames"]["reused"] == 45
    a, b = all_files(tiny), all_files(out)
    a.pop("run.json"), b.pop("run.json")
    assert a == b
    with pytest.raises(UserError, match="different config"):
        write_scene(cfg.with_overrides({"seed": 2}), out)


def test_markers_detected_in_lower_circles():
    """256x192, lower two circles; prints the detection rate for the README."""
    from plantbench.core.image import to_uint8
    from plantbench.synth.markers import detect
    from plantbench.synth.render import MitsubaRenderer
    from plantbench.synth.variant import choose_variant

    cfg = tiny_config().with_overrides({"render": {"width": 256, "height": 192},
                                        "flight": {"views_per_circle": 8, "novel_views": 0}})
    plan = plan_scene(cfg)
    lower = [(i, c) for i, c in enumerate(plan.captures) if c.circle in (1, 2)]
    r = MitsubaRenderer(plan.assets, plan.camera, choose_variant("auto")[0], spp=16)
    found, errors = [], []
    for i, c in lower:
        r.set_frame(c.pose, plan.assets.plant.posed_vertices(plan.motion.angles[i]))
        ids, corners = detect(to_uint8(r.render_rgb(i)))
        found.append(len(set(ids) & {0, 1, 2, 3}) > 0)
        for mid, cc in zip(ids, corners, strict=True):
            assert mid in (0, 1, 2, 3)  # no false ids
            truth = plan.camera.project(c.pose.apply(plan.assets.board.markers[mid].corners))
            errors.append(np.abs(truth - (cc + 0.5)).max())  # OpenCV pixel centres are integers
    rate = float(np.mean(found))
    print(f"marker detection rate, circles 1-2 at 256x192: {rate:.2f} ({len(found)} views); "
          f"corner error median {np.median(errors):.2f} px, max {np.max(errors):.2f} px")
    assert rate >= 0.75
    assert np.median(errors) < 1.5 and np.max(errors) < 4.0


def test_variants_agree_and_probe_survives_a_broken_llvm(monkeypatch, tiny):
    from plantbench.synth import variant
    from plantbench.synth.render import MitsubaRenderer

    chosen, reason = variant.choose_variant("auto")
    assert chosen in ("llvm_ad_rgb", "scalar_rgb") and reason
    assert load_ground_truth(tiny).variant == chosen
    if chosen == "llvm_ad_rgb":
        cfg = small_config(amplitude=0.0).with_overrides({"render": {"width": 64, "height": 48}})
        plan = plan_scene(cfg)
        cap = plan.captures[0]
        out = {}
        for v in ("llvm_ad_rgb", "scalar_rgb"):
            r = MitsubaRenderer(plan.assets, plan.camera, v, spp=64)
            r.set_frame(cap.pose)
            out[v] = (r.render_rgb(5), *r.render_aov())
        (a, da, la), (b, db, lb) = out["llvm_ad_rgb"], out["scalar_rgb"]
        assert np.mean(la == lb) > 0.99 and np.median(np.abs(da - db)) < 1e-3
        assert np.abs(a - b).mean() < 0.03  # same scene, independent noise
        variant.set_variant("llvm_ad_rgb")
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", "/nonexistent/libLLVM.so")
    fallback, why = variant.choose_variant.__wrapped__("auto")  # uncached: probes again
    assert fallback == "scalar_rgb" and why.startswith("llvm_ad_rgb probe failed")
    assert variant.choose_variant.__wrapped__("scalar_rgb") == ("scalar_rgb", "requested")
    with pytest.raises(UserError, match="llvm_ad_rgb probe failed"):
        variant.choose_variant.__wrapped__("llvm_ad_rgb")


def test_cli_bad_input_exits_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "plantbench", "synth", str(tmp_path / "x"), "--wind", "gale"],
                       capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip() == "error: --wind: unknown wind level 'gale'; use a number >= 0 or one of none, low, high"
    assert not (tmp_path / "x").exists()


def test_cli_only_names_scenes_of_the_suite(tmp_path):
    r = subprocess.run([sys.executable, "-m", "plantbench", "synth", "--suite", "small", str(tmp_path / "x"),
                        "--only", "bean-none,beet-high"], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2
    assert "no scene beet-high in suite small" in r.stderr and "choose from bean-none, bean-low" in r.stderr
    assert not (tmp_path / "x").exists()
    r = subprocess.run([sys.executable, "-m", "plantbench", "synth", str(tmp_path / "x"), "--only", "bean-none"],
                       capture_output=True, text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2 and "--only selects scenes of a --suite" in r.stderr
