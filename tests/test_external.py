"""The external-command adapter, driven by a stand-in method script written by the test."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from baselines.external import commands
from baselines.external.config import make_config, shipped
from baselines.external.method import ExternalMethod
from plantbench.bench.method import CameraSpec, cameras_of
from plantbench.cli import main
from plantbench.core import Camera, Points3D, Pose, View
from plantbench.core.image import read_image, write_image
from plantbench.data.layout import load_scene
from plantbench.errors import UserError
from plantbench.io.colmap import write_model

# A stand-in "method": train copies the images into the model folder and records its argv;
# render writes one PNG per image of the dataset it is given (the trained copy where one
# exists, else the dataset's own image), named by stem or by graphdeco-style index.
FAKE = textwrap.dedent('''
    import json, shutil, sys
    from pathlib import Path
    mode, dataset, model = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
    if mode == "fail":
        print("boom: the method exploded", file=sys.stderr)
        sys.exit(3)
    if mode == "train":
        (model / "argv.json").write_text(json.dumps(sys.argv))
        shutil.copytree(dataset / "images", model / "trained")
        (model / "weights.bin").write_bytes(b"w" * 16)
        sys.exit(0)
    out, naming = Path(sys.argv[4]), sys.argv[5]
    out.mkdir(parents=True, exist_ok=True)
    (model / "render_argv.json").write_text(json.dumps(sys.argv))
    names = sorted((p.name for p in (dataset / "images").iterdir()), key=lambda n: n.split(".")[0])
    for i, name in enumerate(names):
        src = model / "trained" / name
        if not src.exists():
            src = dataset / "images" / name
        dst = out / (f"{i:05d}.png" if naming == "index" else Path(name).stem + ".png")
        shutil.copyfile(src, dst)
''')

NAMES = ["img_2.png", "img_10.png", "img_1.png"]  # natural order differs from graphdeco's sort


def _scene(root: Path) -> Path:
    cam = Camera.pinhole(30.0, 30.0, 16.0, 12.0, 32, 24)
    rng = np.random.default_rng(0)
    views = []
    for i, name in enumerate(NAMES):
        img = np.zeros((24, 32, 3), np.float32)
        img[..., i] = 1.0  # view k is pure red, green or blue
        img[:, : 4 * (i + 1)] = 0.5
        write_image(root / "images" / name, img)
        views.append(View(name, 1, Pose.look_at([2 * np.cos(i), 2 * np.sin(i), 1.0], [0, 0, 0]), image_id=i + 1))
    pts = Points3D(np.arange(1, 6), rng.uniform(-0.2, 0.2, (5, 3)), np.full((5, 3), 128, np.uint8), np.zeros(5))
    write_model(root / "sparse" / "0", {1: cam}, views, pts)
    return root


@pytest.fixture()
def setup(tmp_path):
    tool_dir = tmp_path / "my method; touch PWNED"
    tool_dir.mkdir()
    script = tool_dir / "fake method.py"
    script.write_text(FAKE)
    scene_dir = _scene(tmp_path / "scene dir")
    out = tmp_path / "out dir; rm -rf x" / "model"
    return tmp_path, script, load_scene(scene_dir), out


def _config(script: Path, naming: str = "stem", dataset_in_render: bool = True) -> dict:
    py = sys.executable
    render_ds = "${dataset_path}" if dataset_in_render else "${model_path}/../dataset"
    return {"train_cmd": f"'{py}' '{script}' train ${{dataset_path}} ${{model_path}}",
            "render_cmd": f"'{py}' '{script}' render {render_ds} ${{model_path}} ${{model_path}}/preds {naming}",
            "img_predictions": "${model_path}/preds", "model_weights": "${model_path}/weights.bin",
            "match": naming, "name": "fake"}


def test_fit_and_render_through_paths_with_spaces_and_semicolons(setup):
    tmp, script, scene, out = setup
    m = ExternalMethod(_config(script))
    fit = m.fit(scene, out)
    argv = json.loads((out / "model" / "argv.json").read_text())
    assert argv == [str(script), "train", str(out / "dataset"), str(out / "model")]  # intact, one argument each
    assert not (tmp / "PWNED").exists() and not any(tmp.rglob("PWNED"))  # no shell ran the ';' part
    assert fit.stats["model_weights_sha256"] == __import__("hashlib").sha256(b"w" * 16).hexdigest()
    renders = list(m.render(out, cameras_of(scene)))
    assert [r.name for r in renders] == [v.name for v in scene.views]
    for r in renders:  # each render is its own view's image: matched by name, not position
        np.testing.assert_allclose(r.color, read_image(scene.image_path(scene.view(r.name))), atol=1 / 255)


def test_index_matching_uses_graphdeco_sort_not_natural_sort(setup):
    _, script, scene, out = setup
    m = ExternalMethod(_config(script, naming="index", dataset_in_render=False))
    m.fit(scene, out)
    for r in m.render(out, cameras_of(scene)):
        np.testing.assert_allclose(r.color, read_image(scene.image_path(scene.view(r.name))), atol=1 / 255)


def test_render_of_new_cameras_builds_a_dataset_of_them(setup):
    _, script, scene, out = setup
    m = ExternalMethod(_config(script))
    m.fit(scene, out)
    cam = Camera.pinhole(20.0, 20.0, 10.0, 8.0, 20, 16)
    novel = CameraSpec("novel view.png", cam, Pose.look_at([0, 3, 1], [0, 0, 0]))
    (r,) = list(m.render(out, [novel]))
    assert r.color.shape == (16, 20, 3) and float(r.color.max()) == 0.0  # the black placeholder came back
    assert (out / "render_input" / "images" / "novel view.png").is_file()


def test_cameras_outside_the_training_set_need_dataset_path(setup):
    _, script, scene, out = setup
    m = ExternalMethod(_config(script, dataset_in_render=False))
    m.fit(scene, out)
    novel = CameraSpec("other.png", scene.camera(scene.views[0]), scene.views[0].pose)
    with pytest.raises(UserError, match="wrote no image for view 'other.png'"):
        list(m.render(out, [novel]))


def test_replacement_images_get_their_own_dataset_copy(setup):
    tmp, script, scene, out = setup
    repl = tmp / "warped" / "img_10.jpg"  # another format: re-encoded under the view's name
    write_image(repl, np.full((24, 32, 3), 0.25, np.float32))
    m = ExternalMethod(_config(script))
    m.fit(scene, out, images={"img_10.png": repl})
    ds = out / "dataset" / "images"
    np.testing.assert_allclose(read_image(ds / "img_10.png"), 0.25, atol=2 / 255)
    assert (ds / "img_2.png").is_symlink() and (out / "dataset" / "sparse" / "0").is_dir()
    trained = read_image(out / "model" / "trained" / "img_10.png")
    np.testing.assert_allclose(trained, 0.25, atol=2 / 255)
    np.testing.assert_allclose(read_image(scene.image_path(scene.view("img_10.png")))[0, -1], [0, 1, 0])


def test_failing_command_reports_its_stderr(setup):
    _, script, scene, out = setup
    cfg = _config(script)
    cfg["train_cmd"] = f"'{sys.executable}' '{script}' fail ${{dataset_path}} ${{model_path}}"
    with pytest.raises(UserError) as err:
        ExternalMethod(cfg).fit(scene, out)
    msg = str(err.value)
    assert "failed with exit status 3" in msg and "boom: the method exploded" in msg
    assert err.value.path == out / "logs" / "train.stderr.log"


def test_cold_restart_only_and_steps_need_a_placeholder(setup):
    tmp, script, scene, out = setup
    m = ExternalMethod(_config(script))
    with pytest.raises(UserError, match="cannot warm-start"):
        m.fit(scene, out, warm_start=tmp)
    with pytest.raises(UserError, match=r"has no \$\{steps\}"):
        m.fit(scene, out, steps=10)
    assert ExternalMethod.supports_warm_start is False


def test_placeholders_substitute_per_argument():
    values = {"dataset_path": "/a b;c", "model_path": "x"}
    args = commands.argv("run --in ${dataset_path}/images -m=${model_path}", values)
    assert args == ["run", "--in", "/a b;c/images", "-m=x"]
    with pytest.raises(UserError, match=r"uses \$\{repo\}, which has no value"):
        commands.argv("python ${repo}/train.py", {"repo": None, "dataset_path": "d"})


def test_shipped_configs_hold_the_authors_command_lines():
    assert set(shipped()) >= {"graphdeco-gs", "beta-splatting"}
    g = make_config({"preset": "graphdeco-gs", "repo": "/opt/gaussian splatting"})
    values = {"dataset_path": "D", "model_path": "M", "repo": g.repo, "steps": g.steps}
    assert commands.argv(g.train_cmd, values) == ["python", "/opt/gaussian splatting/train.py", "-s", "D", "-m", "M",
                                                  "-r", "1", "--iterations", "30000"]
    assert commands.argv(g.render_cmd, values) == ["python", "/opt/gaussian splatting/render.py", "-m", "M", "-s", "D",
                                                   "--skip_test"]
    assert commands.substitute(g.img_predictions, values) == "M/train/ours_30000/renders" and g.match == "index"
    b = make_config({"preset": "beta-splatting", "repo": "/opt/beta"})
    assert "--disable_viewer" in b.train_cmd and b.img_predictions.endswith("train/ours_${steps}/renders")
    with pytest.raises(UserError, match="unknown external-method setting"):
        make_config({"preset": "graphdeco-gs", "trian_cmd": "x"})


def test_cli_fit_and_render_with_an_authors_style_json(setup, capsys):
    tmp, script, scene, out = setup
    cfg_file = tmp / "fake.json"
    cfg_file.write_text(json.dumps(_config(script)))
    main(["fit", "external", str(scene.root), str(out), "--config", str(cfg_file)])
    run = json.loads((out / "run.json").read_text())
    assert run["verb"] == "fit" and run["method"]["name"] == "external" and run["scene"]["n_views"] == 3
    rout = tmp / "renders out"
    main(["render", str(out), str(scene.root), str(rout)])
    assert sorted(p.name for p in (rout / "renders").iterdir()) == sorted(NAMES)
    assert json.loads((rout / "run.json").read_text())["result"]["views"] == 3
    with pytest.raises(SystemExit) as ex:
        main(["render", str(tmp / "nowhere"), str(scene.root), str(rout)])
    assert ex.value.code == 2
    assert "nowhere: not a model folder" in capsys.readouterr().err
