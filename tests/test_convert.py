"""plantbench convert: exact geometry after scaling/undistortion/cropping, exports, bad input."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from colmap_scenes import make_scene
from plantbench.data.convert import ConvertOptions, convert_scene, decode_area, decode_reduced, psnr_uint
from plantbench.data.layout import load_scene
from plantbench.errors import UserError


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "plantbench", *args], capture_output=True, text=True)


@pytest.mark.parametrize("model,text,factor", [("OPENCV", False, 2), ("PINHOLE", True, 3),
                                               ("SIMPLE_RADIAL", False, 4), ("RADIAL", True, 2)])
def test_reprojection_after_convert(tmp_path, model, text, factor):
    src = make_scene(tmp_path / "src", model=model, text=text, size=(330, 250))
    before = load_scene(src).reprojection_errors().mean()
    convert_scene(src, tmp_path / "dst", ConvertOptions(factor=factor))
    out = load_scene(tmp_path / "dst")  # also checks every image size against its camera
    after = out.reprojection_errors().mean()
    assert after <= before / factor + 0.05, (before, after)
    for cam in out.cameras.values():
        assert cam.model == "PINHOLE" and cam.width % 8 == 0 and cam.height % 8 == 0
    assert len(out.points) == len(load_scene(src).points)


def test_exports_transforms_json_and_text_model(tmp_path):
    src = make_scene(tmp_path / "src", model="OPENCV", size=(320, 240))
    convert_scene(src, tmp_path / "dst", ConvertOptions(factor=2, model_format="both"))
    sparse = tmp_path / "dst" / "sparse" / "0"
    assert {p.name for p in sparse.iterdir()} >= {"cameras.bin", "cameras.txt", "images.txt", "points3D.bin"}
    tj = json.loads((tmp_path / "dst" / "transforms.json").read_text())
    scene = load_scene(tmp_path / "dst")
    assert tj["camera_model"] == "OPENCV" and tj["k1"] == 0.0
    assert tj["w"] == scene.cameras[1].width and len(tj["frames"]) == len(scene.views)
    frame = tj["frames"][0]
    view = scene.view(Path(frame["file_path"]).name)
    c2w = np.array(frame["transform_matrix"])
    np.testing.assert_allclose(c2w[:3, 3], view.pose.center, atol=1e-9)
    # OpenGL: the camera looks along -z of its frame
    np.testing.assert_allclose(-c2w[:3, 2], view.pose.R[2], atol=1e-9)
    assert (tmp_path / "dst" / "images" / frame["file_path"].split("/", 1)[1]).is_file()


def test_reduced_decode_matches_area_resize(tmp_path):
    rng = np.random.default_rng(0)
    base = rng.uniform(0, 255, (30, 40, 3)).astype(np.uint8)
    img = cv2.resize(base, (1600, 1200), interpolation=cv2.INTER_CUBIC)
    path = tmp_path / "big.jpg"
    cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    for r in (2, 4, 8):
        a = decode_area(path, r)
        b = decode_reduced(path, r, (a.shape[1], a.shape[0]))
        assert a.shape == b.shape and psnr_uint(a, b) > 40.0


def test_convert_records_decode_choice_and_is_idempotent(tmp_path):
    src = make_scene(tmp_path / "src", model="PINHOLE", size=(640, 480))
    rec = convert_scene(src, tmp_path / "dst", ConvertOptions(factor=4))
    assert rec["status"] == "converted" and rec["decode"] in ("reduced", "area")
    assert rec["reduced_decode_psnr_db"] is not None
    assert convert_scene(src, tmp_path / "dst", ConvertOptions(factor=4))["status"] == "up to date"


def test_converted_scene_is_not_scaled_twice(tmp_path):
    src = make_scene(tmp_path / "src", model="PINHOLE")
    convert_scene(src, tmp_path / "dst", ConvertOptions(factor=2))
    r = run_cli("convert", str(tmp_path / "dst"), str(tmp_path / "again"), "--factor", "2")
    assert r.returncode == 2
    assert "already converted by plantbench (factor 2" in r.stderr and "--factor 4" in r.stderr
    assert not (tmp_path / "again").exists()


# -- bad input: one clear line naming the file and the fix, exit 2, DST untouched -------------------
def _bad(tmp_path, *args):
    dst = tmp_path / "dst"
    r = run_cli("convert", *args, str(dst))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert not dst.exists() and not list(tmp_path.glob(".dst.tmp-*"))
    return lines[0]


def test_bad_missing_image(tmp_path):
    src = make_scene(tmp_path / "src", model="PINHOLE")
    (src / "images" / "img_002.jpg").unlink()
    msg = _bad(tmp_path, str(src))
    assert "img_002.jpg: image of registered view 'img_002.jpg' is missing; restore the image" in msg


def test_bad_truncated_model(tmp_path):
    src = make_scene(tmp_path / "src", model="PINHOLE")
    f = src / "sparse" / "0" / "images.bin"
    f.write_bytes(f.read_bytes()[:200])
    msg = _bad(tmp_path, str(src))
    assert "images.bin: truncated or corrupt COLMAP model file" in msg and "re-export the model" in msg


def test_bad_corrupt_text_model(tmp_path):
    src = make_scene(tmp_path / "src", model="PINHOLE", text=True)
    f = src / "sparse" / "0" / "points3D.txt"
    f.write_text(f.read_text() + "12 not numbers here\n")
    msg = _bad(tmp_path, str(src))
    assert "sparse/0: truncated or corrupt COLMAP model file" in msg


def test_bad_unknown_camera_model(tmp_path):
    src = make_scene(tmp_path / "src", model="PINHOLE", text=True)
    f = src / "sparse" / "0" / "cameras.txt"
    f.write_text(f.read_text().replace(" PINHOLE ", " FOV "))
    msg = _bad(tmp_path, str(src))
    assert "cameras.txt: unknown camera model 'FOV'; use one of SIMPLE_PINHOLE, PINHOLE" in msg


def test_bad_image_size(tmp_path):
    src = make_scene(tmp_path / "src", model="PINHOLE", size=(320, 240))
    p = src / "images" / "img_001.jpg"
    cv2.imwrite(str(p), cv2.resize(cv2.imread(str(p)), (160, 120)))
    msg = _bad(tmp_path, str(src))
    assert "img_001.jpg: image is 160x120 but camera 1 in the model is 320x240" in msg


def test_bad_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    msg = _bad(tmp_path, str(tmp_path / "empty"))
    assert "empty: not a scene folder (no sparse/0); each scene needs images/ and sparse/0" in msg


@pytest.mark.parametrize("factor", ["0", "-2", "2.5", "two"])
def test_bad_factor(tmp_path, factor):
    src = make_scene(tmp_path / "src", model="PINHOLE", n_views=2)
    msg = _bad(tmp_path, str(src), "--factor", factor)
    assert f"--factor '{factor}' is not a positive integer; use e.g. --factor 4" in msg


def test_existing_destination_is_refused(tmp_path):
    src = make_scene(tmp_path / "src", model="PINHOLE", n_views=2)
    (tmp_path / "dst").mkdir()
    (tmp_path / "dst" / "keep.txt").write_text("x")
    r = run_cli("convert", str(src), str(tmp_path / "dst"))
    assert r.returncode == 2 and "output folder already exists" in r.stderr
    assert (tmp_path / "dst" / "keep.txt").read_text() == "x"
    shutil.rmtree(tmp_path / "dst")


def test_failure_midway_leaves_nothing(tmp_path, monkeypatch):
    src = make_scene(tmp_path / "src", model="OPENCV", n_views=4)
    import plantbench.data.convert as conv

    calls = {"n": 0}
    real = conv.decode_area

    def flaky(path, factor):
        calls["n"] += 1
        if calls["n"] == 3:
            raise UserError("simulated failure", path=path)
        return real(path, factor)

    monkeypatch.setattr(conv, "decode_area", flaky)
    with pytest.raises(UserError, match="simulated failure"):
        convert_scene(src, tmp_path / "dst", ConvertOptions(factor=3, workers=1))
    assert not (tmp_path / "dst").exists() and not list(tmp_path.glob(".dst.tmp-*"))
