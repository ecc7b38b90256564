"""Camera models: round trips (hypothesis) and agreement with pycolmap's projection."""

import numpy as np
import pycolmap
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from colmap_scenes import make_camera
from plantbench.core import Camera, Pose
from plantbench.io.colmap import to_pycolmap_camera

MODELS = ["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"]
coord = st.floats(-0.6, 0.6, allow_nan=False)


@pytest.mark.parametrize("model", MODELS)
@settings(max_examples=60, deadline=None)
@given(x=coord, y=coord, z=st.floats(0.2, 20.0))
def test_project_unproject_round_trip(model, x, y, z):
    """(x, y) are normalised coordinates within the field of view, z the depth in metres."""
    cam = make_camera(model, 640, 480)
    point = np.array([[x * z, y * z, z]])
    ray = cam.unproject(cam.project(point))
    np.testing.assert_allclose(ray * z, point, atol=1e-8 * z)


@pytest.mark.parametrize("model", MODELS)
@settings(max_examples=60, deadline=None)
@given(x=coord, y=coord)
def test_distort_undistort_round_trip(model, x, y):
    cam = make_camera(model, 640, 480)
    xy = np.array([[x, y]])
    np.testing.assert_allclose(cam.undistort(cam.distort(xy)), xy, atol=1e-9)


@pytest.mark.parametrize("model", [*MODELS, "FULL_OPENCV"])
def test_projection_matches_pycolmap(model):
    if model == "FULL_OPENCV":
        cam = Camera(model, 640, 480, (500, 505, 321, 239, 0.05, -0.02, 0.001, -0.002, 0.003, 0.01, -0.004, 0.001))
    else:
        cam = make_camera(model, 640, 480)
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-0.5, 0.5, (50, 2)), rng.uniform(1, 3, 50)]
    ours = cam.project(pts)
    theirs = to_pycolmap_camera(cam).img_from_cam(pts)
    np.testing.assert_allclose(ours, theirs, atol=1e-9)


def test_downscale_and_crop_keep_pixel_convention():
    cam = Camera.pinhole(1400.0, 1400.0, 1008.0, 756.0, 2016, 1512)
    small = cam.downscaled(4)
    assert (small.width, small.height, small.fx, small.cx) == (504, 378, 350.0, 252.0)
    # the centre of the top-left 4x4 block (2, 2) maps to the centre of the new pixel (0.5, 0.5)
    p = cam.unproject(np.array([[2.0, 2.0]]))
    np.testing.assert_allclose(small.project(p), [[0.5, 0.5]], atol=1e-12)
    crop = small.cropped(4, 5, 496, 368)
    np.testing.assert_allclose(crop.project(p), [[0.5 - 4, 0.5 - 5]], atol=1e-12)


def test_unknown_model_and_wrong_parameter_count():
    with pytest.raises(ValueError, match="unknown camera model 'FOO'"):
        Camera("FOO", 10, 10, (1, 2, 3))
    with pytest.raises(ValueError, match="PINHOLE takes 4 parameters"):
        Camera("PINHOLE", 10, 10, (1, 2, 3))


def test_pose_look_at_and_inverse():
    pose = Pose.look_at([2.0, 0, 1.0], [0, 0, 0])
    np.testing.assert_allclose(pose.center, [2.0, 0, 1.0], atol=1e-12)
    target_cam = pose.apply(np.zeros((1, 3)))[0]
    assert target_cam[0] == pytest.approx(0, abs=1e-12) and target_cam[1] == pytest.approx(0, abs=1e-12)
    assert target_cam[2] > 0
    # world up (+z) points to image up (-y)
    assert (pose.R @ np.array([0, 0, 1.0]))[1] < 0
    np.testing.assert_allclose(pose.compose(pose.inverse()).matrix, np.eye(4), atol=1e-12)
    q = pose.qvec
    np.testing.assert_allclose(Pose.from_qt(q, pose.t).R, pose.R, atol=1e-12)
    pc = pycolmap.Rotation3d(pose.R)
    np.testing.assert_allclose(pc.matrix(), pose.R, atol=1e-12)
