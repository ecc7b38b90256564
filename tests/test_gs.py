"""The GS method: config presets, graphdeco PLY layout, fitting, resume, warm start, floaters."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import torch
from gs_scenes import circle_poses, ground_truth, make_gs_scene, render_gt

from baselines.gs.config import PRESETS, make_config
from baselines.gs.floaters import near_camera_mask
from baselines.gs.method import GaussianSplatting
from baselines.gs.ply import GaussianCloud, latest_ply, property_names, read_ply, write_ply
from baselines.gs.views import load_views
from plantbench.bench.method import CameraSpec, cameras_of
from plantbench.bench.registry import get_method
from plantbench.cli import main
from plantbench.core import Camera, Pose
from plantbench.core.image import read_image, write_image
from plantbench.data.layout import load_scene
from plantbench.errors import UserError

FIT = {"preset": "tiny", "max_gaussians": 1500}
FIT_STEPS = 300


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(-10 * np.log10(np.mean((a.astype(np.float64) - b) ** 2)))


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """The 8-view 64x48 test scene and a tiny-preset fit of it (shared by several tests)."""
    root = tmp_path_factory.mktemp("gs")
    scene = load_scene(make_gs_scene(root / "scene"))
    method = GaussianSplatting(FIT)
    fit = method.fit(scene, root / "model", steps=FIT_STEPS, seed=0)
    return scene, method, fit, root


# -- config ------------------------------------------------------------------------------------
def test_presets_and_budget_scaling():
    paper = PRESETS["paper"]
    assert (paper.steps, paper.densify_from, paper.densify_until, paper.densify_interval) == (30000, 500, 15000, 100)
    assert (paper.opacity_reset_interval, paper.sh_interval, paper.densify_grad_threshold) == (3000, 1000, 2e-4)
    lrs = (paper.lr_position_init, paper.lr_sh_dc, paper.lr_sh_rest, paper.adam_eps)
    assert lrs == (1.6e-4, 2.5e-3, 1.25e-4, 1e-15)
    cfg = make_config({"preset": "paper"}, steps=3000)  # every schedule field x 0.1
    assert (cfg.densify_from, cfg.densify_until, cfg.densify_interval, cfg.opacity_reset_interval,
            cfg.sh_interval) == (50, 1500, 10, 300, 100)
    cfg = make_config({"preset": "tiny", "densify_interval": "7", "background": "[1,1,1]", "random_background": "true"})
    assert (cfg.steps, cfg.densify_interval, cfg.background, cfg.random_background) == (1000, 7, (1.0, 1.0, 1.0), True)
    with pytest.raises(UserError, match="unknown GS setting"):
        make_config({"preset": "tiny", "densify_intervall": 3})
    with pytest.raises(UserError, match="unknown GS preset 'huge'; use one of paper, small, tiny"):
        make_config({"preset": "huge"})
    with pytest.raises(UserError, match="cannot read densify_interval"):
        make_config({"densify_interval": "often"})


def test_methods_are_registered_as_entry_points():
    assert get_method("gs") is GaussianSplatting
    assert get_method("external").__name__ == "ExternalMethod"


# -- PLY ---------------------------------------------------------------------------------------
def _random_cloud(n: int, degree: int, seed: int = 0) -> GaussianCloud:
    rng = np.random.default_rng(seed)
    k1 = (degree + 1) ** 2 - 1
    f = rng.normal(size=(n, 3 + 3 * k1 + 1 + 3 + 4 + 3)).astype(np.float32)
    return GaussianCloud(f[:, :3], f[:, 3:6], f[:, 6:6 + 3 * k1].reshape(n, k1, 3), f[:, 6 + 3 * k1],
                         f[:, 7 + 3 * k1:10 + 3 * k1], f[:, 10 + 3 * k1:14 + 3 * k1])


@pytest.mark.parametrize("degree", [3, 1, 0])
def test_ply_round_trip(tmp_path, degree):
    cloud = _random_cloud(17, degree)
    path = write_ply(tmp_path / "point_cloud" / "iteration_5" / "point_cloud.ply", cloud)
    data = path.read_bytes()
    header = data[: data.index(b"end_header\n")].decode().splitlines()
    props = [ln.split()[2] for ln in header if ln.startswith("property")]
    assert props == property_names(degree)
    assert header[1] == "format binary_little_endian 1.0" and "element vertex 17" in header
    if degree == 3:
        assert len(props) == 62 and props[9] == "f_rest_0" and props[54] == "opacity"
    assert len(data) == len(b"\n".join(h.encode() for h in header)) + len(b"\nend_header\n") + 17 * len(props) * 4
    back = read_ply(path)
    for k in ("means", "sh_dc", "sh_rest", "opacity_logit", "log_scales", "quats"):
        np.testing.assert_array_equal(getattr(back, k), getattr(cloud, k))
    assert back.sh_degree == degree and latest_ply(tmp_path) == (path, 5)
    # f_rest is channel-major: the first rest properties are the red channel's coefficients
    row = np.frombuffer(data[data.index(b"end_header\n") + 11:], "<f4").reshape(17, -1)[0]
    if degree > 0:
        np.testing.assert_array_equal(row[9:9 + cloud.sh_rest.shape[1]], cloud.sh_rest[0, :, 0])


def test_hand_written_graphdeco_ply_renders(tmp_path):
    """A degree-1 PLY written byte by byte in graphdeco's layout; f_rest_1 is red's z coefficient."""
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", *[f"f_rest_{i}" for i in range(9)],
             "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    values = dict.fromkeys(names, 0.0)
    values.update({"opacity": 8.0, "scale_0": np.log(0.4), "scale_1": np.log(0.4), "scale_2": np.log(0.4),
                   "rot_0": 1.0, "f_rest_1": 0.5})
    header = "ply\nformat binary_little_endian 1.0\nelement vertex 1\n" + "".join(
        f"property float {n}\n" for n in names) + "end_header\n"
    model = tmp_path / "graphdeco"
    path = model / "point_cloud" / "iteration_7000" / "point_cloud.ply"
    path.parent.mkdir(parents=True)
    path.write_bytes(header.encode() + struct.pack("<" + "f" * len(names), *[values[n] for n in names]))
    cam = Camera.pinhole(40.0, 40.0, 16.0, 12.0, 32, 24)
    pose = Pose.look_at([0, 0, -2.0], [0, 0, 0], up=(0, -1, 0))  # view direction +z: SH term C1 z
    (r,) = list(GaussianSplatting({"preset": "tiny"}).render(model, [CameraSpec("c", cam, pose)]))
    red, green, blue = r.color[12, 16]
    assert red == pytest.approx(0.99 * (0.5 + 0.4886025 * 0.5), abs=0.01)  # f_rest_1 -> red, coefficient 2
    assert green == pytest.approx(0.99 * 0.5, abs=0.01) and blue == pytest.approx(green, abs=1e-5)
    assert r.alpha[12, 16] == pytest.approx(0.99, abs=0.01) and r.depth[12, 16] == pytest.approx(2.0, abs=0.05)
    assert r.alpha[0, 0] < r.alpha[12, 16]


def test_bad_ply_is_a_user_error(tmp_path):
    p = tmp_path / "bad.ply"
    p.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    with pytest.raises(UserError, match="bad.ply: PLY format 'ascii' is not supported"):
        read_ply(p)


# -- fitting ------------------------------------------------------------------------------------
def test_fit_reaches_high_psnr_on_training_views(fitted, tmp_path, capsys):
    scene, method, fit, root = fitted
    renders = list(method.render(fit.model_dir, cameras_of(scene)))
    scores = [_psnr(r.color, read_image(scene.image_path(scene.view(r.name)))) for r in renders]
    print(f"\ntraining-view PSNR {np.mean(scores):.2f} dB (min {min(scores):.2f}), "
          f"{fit.stats['gaussians']} Gaussians, {fit.steps} steps, {fit.stats['steps_per_second']:.1f} steps/s")
    assert np.mean(scores) > 28.0
    assert fit.stats["train_psnr"] == pytest.approx(np.mean(scores), abs=0.3)
    assert fit.steps == FIT_STEPS and latest_ply(fit.model_dir)[1] == FIT_STEPS
    assert fit.stats["cloned"] + fit.stats["split"] > 0 and fit.stats["sh_degree"] == 3
    # novel views halfway between the training cameras, against the ground-truth Gaussians
    gt = ground_truth()
    cam = scene.camera(scene.views[0])
    novel = [CameraSpec(f"novel{i}", cam, p) for i, p in enumerate(circle_poses(8, offset=0.5))]
    rendered = method.render(fit.model_dir, novel)
    nov = [_psnr(r.color, render_gt(gt, cam, c.pose)) for r, c in zip(rendered, novel, strict=True)]
    print(f"novel-view PSNR {np.mean(nov):.2f} dB")
    assert np.mean(nov) > 20.0
    # a second fit into the finished folder reuses it
    again = method.fit(scene, fit.model_dir, steps=FIT_STEPS, seed=0)
    assert again.stats["reused"] is True
    with pytest.raises(UserError, match="finished fit with another config"):
        method.fit(scene, fit.model_dir, steps=FIT_STEPS, seed=1)


def test_cli_render_of_a_fitted_model(fitted, tmp_path):
    scene, _, fit, _ = fitted
    out = tmp_path / "r"
    main(["render", str(fit.model_dir), str(scene.root), str(out), "--depth", "--alpha"])
    assert sorted(p.name for p in (out / "renders").iterdir()) == sorted(v.name for v in scene.views)
    d = np.load(out / "depth" / "view_000.npy")
    a = np.load(out / "alpha" / "view_000.npy")
    assert d.shape == a.shape == (48, 64) and d.dtype == np.float32
    fg = a > 0.5
    assert fg.any() and 0.8 < np.median(d[fg]) < 2.2  # the ball sits 1.1-1.9 m from the cameras
    run = json.loads((out / "run.json").read_text())
    assert run["verb"] == "render" and run["method"]["name"] == "gs" and run["scene"]["checksum"].startswith("sha256:")


def test_cli_fit_writes_model_and_run_record(tmp_path):
    scene_dir = make_gs_scene(tmp_path / "s", n_views=4, size=(32, 24), n=60)
    out = tmp_path / "m"
    main(["fit", "gs", str(scene_dir), str(out), "--preset", "tiny", "--steps", "12", "--set", "max_gaussians=200",
          "--seed", "3"])
    run = json.loads((out / "run.json").read_text())
    assert run["seed"] == 3 and run["result"]["steps"] == 12 and run["method"]["config"]["max_gaussians"] == 200
    assert latest_ply(out)[1] == 12 and json.loads((out / "method.json").read_text())["method"] == "gs"


def test_cli_fit_bad_scene_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as ex:
        main(["fit", "gs", str(tmp_path / "missing"), str(tmp_path / "o")])
    assert ex.value.code == 2
    assert f"{tmp_path / 'missing'}: no such scene folder" in capsys.readouterr().err


def _small_cfg(**kw) -> dict:
    return {"preset": "tiny", "max_gaussians": 800, "densify_from": 4, "densify_until": 30, "densify_interval": 5,
            "opacity_reset_interval": 15, "sh_interval": 10, "checkpoint_every": 10, "random_background": True,
            **kw}


def test_killed_fit_resumes_to_the_same_result(tmp_path):
    scene = load_scene(make_gs_scene(tmp_path / "scene", n_views=5, size=(32, 24), n=120))
    m = GaussianSplatting(_small_cfg())
    a = m.fit(scene, tmp_path / "a", steps=40, seed=7)

    class Killed(Exception):
        pass

    def kill(step, info):
        if step == 27:
            raise Killed

    with pytest.raises(Killed):
        m.fit(scene, tmp_path / "b", steps=40, seed=7, on_step=kill)
    assert (tmp_path / "b" / "checkpoint.pt").is_file() and latest_ply(tmp_path / "b") is None
    b = m.fit(scene, tmp_path / "b", steps=40, seed=7)
    assert b.stats["resumed_from"] == 20 and not (tmp_path / "b" / "checkpoint.pt").exists()
    pa, pb = read_ply(latest_ply(a.model_dir)[0]), read_ply(latest_ply(b.model_dir)[0])
    assert len(pa) == len(pb) and a.stats["opacity_resets"] == b.stats["opacity_resets"] == 1
    for k in ("means", "sh_dc", "sh_rest", "opacity_logit", "log_scales", "quats"):
        np.testing.assert_array_equal(getattr(pa, k), getattr(pb, k))
    c = m.fit(scene, tmp_path / "c", steps=40, seed=8)  # another seed gives another result
    assert not np.array_equal(read_ply(latest_ply(c.model_dir)[0]).means[:50], pa.means[:50])


def test_warm_start_and_replacement_images(fitted, tmp_path):
    scene, method, fit, _ = fitted
    black = tmp_path / "black.png"
    write_image(black, np.zeros((48, 64, 3), np.float32))
    views = load_views(scene, {"view_003.png": black})
    assert float(views[3].image.max()) == 0.0 and float(views[2].image.max()) > 0.1
    everything_black = {v.name: black for v in scene.views}
    warm = method.fit(scene, tmp_path / "warm", warm_start=fit.model_dir, steps=60, images=everything_black)
    assert warm.stats["init"] == str(latest_ply(fit.model_dir)[0])
    assert warm.stats["n_init"] == fit.stats["gaussians"] and warm.steps == 60
    # a warm refit refines the model: no densification, pruning or opacity reset
    assert warm.stats["cloned"] == warm.stats["split"] == warm.stats["pruned"] == warm.stats["opacity_resets"] == 0
    cams = cameras_of(scene)
    before = np.mean([r.color.mean() for r in method.render(fit.model_dir, cams)])
    after = np.mean([r.color.mean() for r in method.render(warm.model_dir, cams)])
    print(f"mean colour before {before:.4f}, after 60 warm steps on black images {after:.4f}")
    assert after < 0.8 * before  # it learnt from the replacements
    small = tmp_path / "small.png"
    write_image(small, np.zeros((10, 10, 3), np.float32))
    with pytest.raises(UserError, match="image is 10x10 but view 'view_000.png' has a 64x48 camera"):
        method.fit(scene, tmp_path / "bad", images={"view_000.png": small}, steps=2)
    with pytest.raises(UserError, match="replacement image for unknown view 'nope.png'"):
        method.fit(scene, tmp_path / "bad2", images={"nope.png": small}, steps=2)


# -- floaters ------------------------------------------------------------------------------------
def test_floater_rule_on_hand_placed_points():
    viewmat = torch.eye(4)[None]  # camera at the origin looking along +z
    pts = torch.tensor([[0, 0, 0.2], [0, 0, 0.29], [0, 0, 0.45], [0, 0, -0.3], [0.7, 0, 0.1], [0.5, 0, 0.25],
                        [0.0, 0.59, 0.0]])
    mask = near_camera_mask(pts, viewmat, depth=0.30, radius=0.60)
    assert mask.tolist() == [True, True, False, True, False, True, True]
    # a camera elsewhere: the rule is in its own frame
    pose = Pose.look_at([2.0, 0, 0], [0, 0, 0])
    vm = torch.tensor(pose.matrix, dtype=torch.float32)[None]
    p2 = torch.tensor([[1.8, 0, 0], [1.5, 0, 0], [2.3, 0, 0]])
    assert near_camera_mask(p2, vm).tolist() == [True, False, True]
    assert not near_camera_mask(pts, viewmat, depth=0.0).any()


def test_fit_removes_floaters_in_front_of_cameras(tmp_path):
    pose0 = circle_poses(5)[0]
    floater = pose0.inverse().apply(np.array([[0.0, 0.0, 0.15], [0.05, 0.0, 0.2]]))  # 15-20 cm before camera 0
    scene = load_scene(make_gs_scene(tmp_path / "s", n_views=5, size=(32, 24), n=60, extra_points=floater))
    on = GaussianSplatting({"preset": "tiny"}).fit(scene, tmp_path / "on", steps=3)
    off = GaussianSplatting({"preset": "tiny", "floater_depth": 0}).fit(scene, tmp_path / "off", steps=3)
    assert on.stats["floaters"] == 2 and off.stats["floaters"] == 0
    assert off.stats["gaussians"] == on.stats["gaussians"] + 2 == 62
    kept = torch.as_tensor(read_ply(latest_ply(on.model_dir)[0]).means)
    viewmats = torch.stack([torch.tensor(v.pose.matrix, dtype=torch.float32) for v in scene.views])
    assert not near_camera_mask(kept, viewmats).any()


# -- a synthetic plant scene (plantbench synth) ----------------------------------------------------
def test_fit_on_a_synthetic_plant_scene_at_wind_0(tmp_path):
    """16 views at 64x48 of a sugar beet on textured soil (64 spp), wind 0, the tiny preset's own
    1 000 steps: the training views reach > 28 dB (29.0 dB measured), canonical novel views > 21 dB."""
    from plantbench.synth.groundtruth import load_ground_truth

    scene_dir = tmp_path / "beet"
    main(["synth", str(scene_dir), "--crop", "sugar_beet", "--wind", "0", "--size", "64x48", "--views", "4",
          "--novel", "4", "--spp", "64", "--seed", "0"])
    scene = load_scene(scene_dir)
    method = GaussianSplatting({"preset": "tiny", "max_gaussians": 8000})
    fit = method.fit(scene, tmp_path / "model", seed=0)
    train = [_psnr(r.color, read_image(scene.image_path(scene.view(r.name))))
             for r in method.render(fit.model_dir, cameras_of(scene))]
    gt = load_ground_truth(scene_dir)
    novel = [_psnr(r.color, gt.novel_images[r.name]) for r in method.render(fit.model_dir, cameras_of(gt.novel))]
    print(f"\nsynthetic beet, {fit.steps} steps, {fit.stats['gaussians']} Gaussians: training-view PSNR "
          f"{np.mean(train):.2f} dB, canonical novel-view PSNR {np.mean(novel):.2f} dB")
    assert fit.steps == 1000
    assert np.mean(train) > 28.0 and np.mean(novel) > 21.0
