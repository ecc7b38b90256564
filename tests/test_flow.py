"""Optical flow backends, the paper's F, warping, validity masks and flow pictures."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from textures import textured

from plantbench.errors import UserError
from plantbench.flow import (
    BACKENDS,
    DEFAULT_BACKEND,
    color_wheel,
    consistency_mask,
    estimate_flow,
    flow_to_color,
    make_estimator,
    pad_to_multiple,
    sample_positions,
    valid_mask,
    warp,
)


def smooth_flow(h: int, w: int) -> np.ndarray:
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    fx = 4 * np.sin(2 * np.pi * ys / h) + 2 * np.cos(2 * np.pi * xs / w)
    fy = 3 * np.cos(3 * np.pi * xs / w)
    return np.stack([fx, fy], axis=-1).astype(np.float32)


@pytest.mark.parametrize("backend", ["dis-medium", "dis-fast", "farneback"])
def test_weight_free_backends_recover_a_smooth_warp(backend):
    h, w = 240, 320
    b = textured(h, w)
    truth = smooth_flow(h, w)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    # a(x) = b(x + truth(x)): the flow from a to b is `truth`
    a = cv2.remap(b, xs + truth[..., 0], ys + truth[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    flow = estimate_flow(make_estimator(backend), a, b)
    assert flow.shape == (h, w, 2) and flow.dtype == np.float32
    epe = np.linalg.norm(flow - truth, axis=-1)[16:-16, 16:-16]
    assert epe.mean() < 0.5, (backend, epe.mean())


def test_default_backend_is_weight_free_dis_medium():
    assert DEFAULT_BACKEND == "dis-medium" and DEFAULT_BACKEND in BACKENDS


def test_downsampled_flow_is_upsampled_and_rescaled():
    h, w = 240, 320
    b = textured(h, w, seed=3)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    a = cv2.remap(b, xs + 6.0, ys - 4.0, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    flow = estimate_flow(make_estimator("dis-medium"), a, b, downsample=2)
    assert flow.shape == (h, w, 2)
    inner = flow[24:-24, 24:-24]
    assert abs(np.median(inner[..., 0]) - 6.0) < 0.3
    assert abs(np.median(inner[..., 1]) + 4.0) < 0.3


def test_warp_keeps_identity_where_samples_fall_outside():
    h, w = 20, 30
    img = np.random.default_rng(0).random((h, w, 3)).astype(np.float32)
    flow = np.zeros((h, w, 2), np.float32)
    flow[..., 0] = 2.0  # sample two pixels to the right
    flow[:5, :, 0] = 1000.0  # far outside
    out = warp(img, flow)
    np.testing.assert_allclose(out[5:, : w - 2], img[5:, 2:], atol=1e-6)
    np.testing.assert_allclose(out[:5], img[:5], atol=1e-6)  # identity kept
    _, _, inside = sample_positions(flow)
    assert not inside[:5].any() and inside[5:, : w - 2].all() and not inside[5:, w - 2 :].any()


def test_consistency_mask_follows_the_forward_backward_formula():
    h, w = 16, 16
    fw = np.zeros((h, w, 2), np.float32)
    fw[..., 0] = 3.0
    bw = np.zeros((h, w, 2), np.float32)
    bw[..., 0] = -3.0
    assert consistency_mask(fw, bw).all()
    # |fw + bw|^2 = 1 > 0.01 (9 + 4) + 0.5 = 0.63 -> occluded; 0.5^2 = 0.25 < 0.5 + ... -> consistent
    bw_bad = bw.copy()
    bw_bad[..., 0] = -2.0
    assert not consistency_mask(fw, bw_bad).any()
    bw_ok = bw.copy()
    bw_ok[..., 0] = -2.5
    assert consistency_mask(fw, bw_ok).all()
    # in-bounds is part of validity: the last three columns sample outside
    valid = valid_mask(fw, bw)
    assert valid[:, : w - 3].all() and not valid[:, w - 3 :].any()


def test_pad_to_multiple_of_eight_splits_like_raft():
    assert pad_to_multiple(756, 1008) == (0, 0, 2, 2)
    assert pad_to_multiple(61, 70) == (1, 1, 1, 2)
    assert pad_to_multiple(64, 64) == (0, 0, 0, 0)


def test_unknown_backend_is_a_user_error():
    with pytest.raises(UserError, match="unknown flow backend 'dis-slow'; use one of dis-ultrafast"):
        make_estimator("dis-slow")


def test_raft_without_weights_names_file_folder_and_url(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    with pytest.raises(UserError) as err:
        make_estimator("raft-large")
    msg = str(err.value)
    assert str(tmp_path / "hub" / "checkpoints" / "raft_large_C_T_V1-22a6c225.pth") in msg
    assert "https://download.pytorch.org/models/raft_large_C_T_V1-22a6c225.pth" in msg
    assert not (tmp_path / "hub" / "checkpoints").exists()  # nothing downloaded or created


def test_raft_loads_a_given_checkpoint_and_pads_odd_sizes(tmp_path):
    import torch
    from torchvision.models.optical_flow import raft_large

    torch.manual_seed(0)
    ref = raft_large(weights=None, progress=False).eval()
    ckpt = tmp_path / "my_raft.pth"
    torch.save(ref.state_dict(), ckpt)
    est = make_estimator("raft-large", weights_path=ckpt, iters=2)
    assert est.params == {"weights": "my_raft.pth", "iters": 2, "pad_multiple": 8}
    loaded = est._model.state_dict()
    assert all(torch.equal(v, loaded[k]) for k, v in ref.state_dict().items())
    a = textured(129, 131)
    flow = est(a, a)
    assert flow.shape == (129, 131, 2) and flow.dtype == np.float32 and np.isfinite(flow).all()
    with pytest.raises(UserError, match="RAFT needs images of at least 128x128"):
        est(a[:100], a[:100])
    with pytest.raises(UserError, match="RAFT weights file not found"):
        make_estimator("raft-large", weights_path=tmp_path / "absent.pth")


def test_flow_colours_follow_the_middlebury_wheel():
    wheel = color_wheel()
    assert wheel.shape == (55, 3)
    flow = np.zeros((4, 4, 2), np.float32)
    flow[0, 0] = (1.0, 0.0)  # right -> red
    flow[0, 1] = (-1.0, 0.0)  # left -> cyan
    flow[0, 2] = (0.0, 1.0)  # down (+y) -> yellow
    flow[0, 3] = (np.nan, 0.0)
    img = flow_to_color(flow)
    assert img.shape == (4, 4, 3) and img.dtype == np.float32
    assert img.min() >= 0 and img.max() <= 1
    np.testing.assert_allclose(img[1, 1], 1.0)  # no motion -> white
    r, g, b = img[0, 0]
    assert r > 0.9 and g < 0.2 and b < 0.2
    r, g, b = img[0, 1]
    assert r < 0.2 and g > 0.75 and b > 0.9
    assert img[0, 2, 0] > 0.9 and img[0, 2, 1] > 0.8 and img[0, 2, 2] < 0.2
    np.testing.assert_array_equal(img[0, 3], 0.0)


def test_upsampled_flow_resolves_small_motion_on_small_images():
    """F with upsample: a 2.5 px shift of a 96x64 texture, estimated on the 4x enlarged pair,
    comes back in pixels of the small image."""
    import cv2

    from plantbench.flow import estimate_flow, make_estimator

    rng = np.random.default_rng(3)
    base = cv2.resize(rng.uniform(0, 1, (16, 24, 3)).astype(np.float32), (120, 80), interpolation=cv2.INTER_CUBIC)
    a = np.clip(base[8:72, 12:108], 0, 1)
    b = np.clip(cv2.warpAffine(base, np.float32([[1, 0, -2.5], [0, 1, 0]]), (120, 80))[8:72, 12:108], 0, 1)
    est = make_estimator("dis-medium")
    inner = (slice(12, -12), slice(12, -12))
    f4 = estimate_flow(est, a, b, upsample=4)
    np.testing.assert_allclose(np.median(f4[inner][..., 0]), -2.5, atol=0.3)
    assert abs(np.median(f4[inner][..., 1])) < 0.3
