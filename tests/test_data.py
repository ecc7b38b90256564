"""Dataset layout, scene cards, `plantbench info` (Table I statistics)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from colmap_scenes import make_scene
from plantbench.data.card import infer_from_path, normalise_crop, write_card, write_views_csv
from plantbench.data.layout import discover_scenes, load_scene
from plantbench.io.colmap import read_model, write_model


def test_infer_from_path():
    from pathlib import Path

    assert infer_from_path(Path("Sugar beet/plant_3/2024-07-12")) == {
        "crop": "sugar_beet", "plant": "plant03", "date": "2024-07-12"}
    assert infer_from_path(Path("soybean_yellow_p02_20240801")) == {
        "crop": "soybean_yellow", "plant": "plant02", "date": "2024-08-01"}
    assert normalise_crop("Soy bean (green)".replace("(", "").replace(")", "")) == "soybean_green"
    assert normalise_crop("tomato") is None


def _dataset(tmp_path):
    root = tmp_path / "data"
    make_scene(root / "corn" / "plant01" / "2024-06-01", model="PINHOLE", n_views=3)
    make_scene(root / "corn" / "plant01" / "2024-06-20", model="PINHOLE", n_views=4)
    make_scene(root / "corn" / "plant02" / "2024-06-01", model="PINHOLE", n_views=2)
    s = make_scene(root / "misc" / "scene_a", model="PINHOLE", n_views=5)
    write_card(s, {"crop": "sugar beet", "plant": "plant07", "date": "2024-07-01", "notes": "card wins"})
    return root


def test_discover_and_load_with_card(tmp_path):
    root = _dataset(tmp_path)
    scenes = discover_scenes(root)
    assert len(scenes) == 4
    sc = load_scene(root / "misc" / "scene_a", root=root)
    assert (sc.crop, sc.plant, sc.date, sc.extra) == ("sugar_beet", "plant07", "2024-07-01", {"notes": "card wins"})
    sc2 = load_scene(scenes[0], root=root)
    assert (sc2.crop, sc2.plant, sc2.scene_id) == ("corn", "plant01", "corn/plant01/2024-06-01")


def test_views_csv_metadata(tmp_path):
    s = make_scene(tmp_path / "s", model="PINHOLE", n_views=3)
    scene = load_scene(s)
    views = [v.__class__(**{**v.__dict__, "circle": 1, "gimbal_tilt": math.radians(40), "capture_time": 2.5 * i})
             for i, v in enumerate(scene.views)]
    write_views_csv(s, views)
    again = load_scene(s)
    assert [v.circle for v in again.views] == [1, 1, 1]
    assert again.views[2].capture_time == pytest.approx(5.0)
    assert again.views[0].gimbal_tilt == pytest.approx(math.radians(40))


def test_info_table_and_json(tmp_path):
    root = _dataset(tmp_path)
    r = subprocess.run([sys.executable, "-m", "plantbench", "info", str(root)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].split()[:4] == ["Plant", "type", "Corn", "Sugar"]
    assert lines[2].split() == ["Plants", "2", "1", "3"]
    assert lines[3].split() == ["Scenes", "3", "1", "4"]
    assert lines[4].split() == ["Images", "9", "5", "14"]
    r = subprocess.run([sys.executable, "-m", "plantbench", "info", str(root), "--json"], capture_output=True,
                       text=True)
    data = json.loads(r.stdout)
    assert data["total"] == {"plants": 3, "scenes": 4, "images": 14, "registered": 14}
    assert len(data["scenes"]) == 4


def test_info_on_empty_folder_is_a_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "plantbench", "info", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == f"error: {tmp_path}: no scenes found; each scene needs images/ and sparse/0 " \
                               "with cameras, images, points3D (.bin or .txt)"


def test_colmap4_rigs_and_frames_are_tolerated(tmp_path):
    s = make_scene(tmp_path / "s", model="OPENCV", n_views=3)
    sparse = s / "sparse" / "0"
    assert (sparse / "rigs.bin").is_file() and (sparse / "frames.bin").is_file()
    cams, views, pts = read_model(sparse)
    (sparse / "rigs.bin").unlink()
    (sparse / "frames.bin").unlink()  # a COLMAP 3 model
    cams2, views2, pts2 = read_model(sparse)
    assert [v.name for v in views2] == [v.name for v in views]
    np.testing.assert_allclose(pts2.xyz, pts.xyz)
    write_model(tmp_path / "txt", cams2, views2, pts2, text=True)
    np.testing.assert_allclose(read_model(tmp_path / "txt")[1][0].pose.R, views[0].pose.R, atol=1e-12)
