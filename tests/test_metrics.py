"""Image, set and geometry metrics, flow-warped scoring, weights handling and the weights verb."""

from __future__ import annotations

import hashlib
import json

import cv2
import numpy as np
import pytest
from textures import textured

from plantbench.errors import UserError
from plantbench.flow import DEFAULT_BACKEND, make_estimator
from plantbench.metrics import geometry_score, masked_ssim, psnr, score_views, ssim
from plantbench.metrics import weights as W
from plantbench.metrics.warped import warp_prediction


def noisy_pair(h=64, w=80, seed=0, sigma=0.1):
    rng = np.random.default_rng(seed)
    a = rng.random((h, w, 3), dtype=np.float32)
    b = np.clip(a + sigma * rng.standard_normal((h, w, 3)).astype(np.float32), 0, 1)
    return a, b


def shifted(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """img translated by (dx, dy): out(x) = img(x - d)."""
    h, w = img.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    return cv2.remap(img, xs - dx, ys - dy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


# ---------------------------------------------------------------- PSNR and SSIM

@pytest.mark.parametrize("seed", [0, 1])
def test_psnr_and_ssim_agree_with_scikit_image(seed):
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    a, b = noisy_pair(seed=seed)
    assert psnr(a, b) == pytest.approx(peak_signal_noise_ratio(b, a, data_range=1.0), abs=1e-4)
    ref = structural_similarity(a, b, data_range=1.0, channel_axis=2, gaussian_weights=True, sigma=1.5,
                                use_sample_covariance=False)
    assert ssim(a, b, mode="valid") == pytest.approx(ref, abs=1e-6)
    # (the default "torchmetrics" mode also averages the reflect-padded border: not scikit-image's number)


@pytest.mark.parametrize("shape", [(64, 80), (131, 97)])
def test_opencv_psnr_and_ssim_equal_torchmetrics(shape):
    import torch
    from torchmetrics.functional.image import peak_signal_noise_ratio, structural_similarity_index_measure

    def tensors(*images, dtype=torch.float64):
        return [torch.from_numpy(x).permute(2, 0, 1)[None].to(dtype) for x in images]

    for a, b in (noisy_pair(*shape, seed=3, sigma=0.2), (textured(*shape, seed=1), textured(*shape, seed=2))):
        ta, tb = tensors(a, b)
        assert ssim(a, b) == pytest.approx(float(structural_similarity_index_measure(ta, tb, data_range=1.0)), abs=1e-6)
        assert psnr(a, b) == pytest.approx(float(peak_signal_noise_ratio(ta, tb, data_range=1.0)), abs=1e-6)
        # torchmetrics on float32 tensors carries its own rounding (E[x^2] - mu^2 cancels): 5e-6 on smooth images
        ta32, tb32 = tensors(a, b, dtype=torch.float32)
        assert ssim(a, b) == pytest.approx(float(structural_similarity_index_measure(ta32, tb32, data_range=1.0)),
                                           abs=2e-5)


def test_3dgs_ssim_is_the_zero_padded_mean():
    import torch
    import torch.nn.functional as F

    a, b = noisy_pair(seed=5)
    x = torch.arange(11, dtype=torch.float64) - 5
    g = torch.exp(-(x ** 2) / (2 * 1.5 ** 2))
    g = (g / g.sum()).float()
    win = (g[:, None] @ g[None, :]).expand(3, 1, 11, 11).contiguous()

    def conv(t):
        return F.conv2d(t, win, padding=5, groups=3)

    ta, tb = (torch.from_numpy(v).permute(2, 0, 1)[None] for v in (a, b))
    mu1, mu2 = conv(ta), conv(tb)
    s1, s2, s12 = conv(ta * ta) - mu1 ** 2, conv(tb * tb) - mu2 ** 2, conv(ta * tb) - mu1 * mu2
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    ref = ((2 * mu1 * mu2 + c1) * (2 * s12 + c2)) / ((mu1 ** 2 + mu2 ** 2 + c1) * (s1 + s2 + c2))
    assert ssim(a, b, mode="3dgs") == pytest.approx(float(ref.mean()), abs=1e-6)


@pytest.mark.parametrize("mode", ["torchmetrics", "valid", "3dgs"])
def test_fused_ssim_equals_the_numpy_map_mean(mode):
    from plantbench.metrics import ssim_map

    a, b = textured(70, 90, seed=8), textured(70, 90, seed=9)
    assert ssim(a, b, mode=mode) == pytest.approx(float(ssim_map(a, b, mode=mode).mean(dtype=np.float64)), abs=1e-7)


def dycheck_masked_ssim(img0, img1, mask, reduce_all):
    """DyCheck's compute_ssim (partial convolution) transcribed to scipy, float64."""
    from scipy.signal import convolve2d

    hw = 5
    f = np.exp(-0.5 * ((np.arange(11) - hw) / 1.5) ** 2)
    f /= f.sum()

    def conv(z, m, filt):
        z_ = np.stack([convolve2d(z[..., i] * m, filt, mode="valid") for i in range(z.shape[2])], -1)
        m_ = convolve2d(m, np.ones_like(filt), mode="valid")
        return np.where(m_[..., None] != 0, z_ * np.ones_like(filt).sum() / np.where(m_ == 0, 1, m_)[..., None], 0), (
            m_ != 0).astype(np.float64)

    def filt_fn(z, m):
        z2, m2 = conv(z, m, f[None, :])
        return conv(z2, m2, f[:, None])[0]

    m = mask.astype(np.float64)
    x, y = img0.astype(np.float64), img1.astype(np.float64)
    mu0, mu1 = filt_fn(x, m), filt_fn(y, m)
    s00 = np.maximum(0, filt_fn(x * x, m) - mu0 ** 2)
    s11 = np.maximum(0, filt_fn(y * y, m) - mu1 ** 2)
    s01 = filt_fn(x * y, m) - mu0 * mu1
    s01 = np.sign(s01) * np.minimum(np.sqrt(s00 * s11), np.abs(s01))
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    smap = ((2 * mu0 * mu1 + c1) * (2 * s01 + c2)) / ((mu0 ** 2 + mu1 ** 2 + c1) * (s00 + s11 + c2))
    if reduce_all:
        return smap.mean()
    inner = mask[hw:-hw, hw:-hw]
    return smap[inner].mean()


def test_masked_ssim_is_dycheck_partial_convolution():
    a, b = noisy_pair(60, 70, seed=4, sigma=0.1)
    mask = np.zeros((60, 70), bool)
    mask[10:45, 5:50] = True
    mask[20:30, 20:30] = False
    for reduce_all in (True, False):
        ours = masked_ssim(a, b, mask, reduce="all" if reduce_all else "mask")
        assert ours == pytest.approx(dycheck_masked_ssim(a, b, mask, reduce_all), abs=1e-6)


def test_masked_psnr_and_ssim_look_only_at_the_mask():
    a, b = noisy_pair(96, 96, seed=2, sigma=0.05)
    full = np.ones((96, 96), bool)
    assert psnr(a, b, mask=full) == pytest.approx(psnr(a, b), abs=1e-7)
    # an all-ones mask reproduces the 'valid' SSIM with DyCheck's mean
    assert masked_ssim(a, b, full, reduce="all") == pytest.approx(ssim(a, b, mode="valid"), abs=1e-6)
    mask = np.zeros((96, 96), bool)
    mask[:, :40] = True
    spoiled = b.copy()
    spoiled[:, 60:] = 1.0 - spoiled[:, 60:]  # more than a window (11 px) away from the mask
    assert psnr(a, spoiled, mask=mask) == pytest.approx(psnr(a, b, mask=mask), abs=1e-9)
    assert masked_ssim(a, spoiled, mask) == pytest.approx(masked_ssim(a, b, mask), abs=1e-12)
    assert np.isnan(psnr(a, b, mask=np.zeros((96, 96), bool)))


# ---------------------------------------------------------------- flow-warped scoring

def test_flow_warped_psnr_of_a_translated_copy_is_far_above_direct():
    gt = textured(192, 256, seed=4)
    pred = shifted(gt, 5.0, -3.0)
    res = score_views([pred], [gt], metrics=("psnr", "ssim"))
    row = res.per_view[0]
    assert row["psnr_warped"] > row["psnr_direct"] + 10
    assert row["psnr_warped_masked"] > 35
    assert row["ssim_warped_masked"] > 0.98 > 0.5 > row["ssim_direct"]
    assert 0.9 < row["valid_fraction"] < 1.0  # the strip that left the image is invalid
    assert res.flow["backend"] == "dis-medium" and res.flow["downsample"] == 1


def test_masked_variant_ignores_a_pasted_occluder():
    gt = textured(192, 256, seed=6)
    clean = shifted(gt, 4.0, 3.0)
    occluded = clean.copy()
    occluded[60:120, 80:160] = 0.9  # a flat patch the ground truth does not have
    res = score_views([clean, occluded], [gt, gt], metrics=("psnr", "ssim"))
    c, o = res.per_view
    assert o["psnr_warped"] < c["psnr_warped"] - 8  # the occluder ruins the unmasked score
    assert o["psnr_warped_masked"] > o["psnr_warped"] + 8  # ... much less the masked one
    assert o["ssim_warped"] < 0.9 < 0.99 < o["ssim_warped_masked"]
    region = np.zeros((192, 256), bool)
    region[60:120, 80:160] = True
    wp = warp_prediction(occluded, gt, make_estimator(DEFAULT_BACKEND))
    assert wp.valid[region].mean() < 0.1  # the forward-backward check rejects the occluder
    assert o["valid_fraction"] == pytest.approx(wp.valid_fraction)


def test_score_views_reports_each_variant_and_the_means():
    gts = [textured(96, 128, seed=s) for s in (1, 2)]
    preds = [shifted(g, 2.0, 1.0) for g in gts]
    res = score_views(preds, gts, canonical=gts, metrics=("psnr", "ssim"), flow="dis-fast", flow_downsample=2)
    expected = {f"{m}_{v}" for m in ("psnr", "ssim") for v in ("direct", "warped", "warped_masked", "canonical")}
    assert set(res.per_view[0]) == expected | {"valid_fraction"}
    assert res.mean["psnr_direct"] == pytest.approx(np.mean([r["psnr_direct"] for r in res.per_view]))
    assert res.per_view[0]["psnr_canonical"] == pytest.approx(res.per_view[0]["psnr_direct"])
    assert res.flow["backend"] == "dis-fast" and res.flow["downsample"] == 2
    json.dumps(res.to_dict(), allow_nan=False)
    identical = score_views([gts[0]], [gts[0]], metrics=("psnr",))
    assert identical.per_view[0]["psnr_direct"] == float("inf")
    assert identical.to_dict()["per_view"][0]["psnr_direct"] is None


def test_score_views_rejects_bad_input_with_clear_errors():
    gt = textured(32, 32)
    with pytest.raises(UserError, match=r"prediction 0 has shape \(32, 16, 3\), its ground truth \(32, 32, 3\)"):
        score_views([gt[:, :16]], [gt], metrics=("psnr",))
    with pytest.raises(UserError, match=r"prediction 0 has values in \[\S+, \S+\], expected \[0, 1\]; pass float32"):
        score_views([gt * 255], [gt], metrics=("psnr",))
    with pytest.raises(UserError, match="1 predictions for 2 ground-truth views"):
        score_views([gt], [gt, gt], metrics=("psnr",))
    with pytest.raises(UserError, match=r"unknown metrics \['mse'\]"):
        score_views([gt], [gt], metrics=("mse",))


# ---------------------------------------------------------------- weights: missing, verified, downloaded

def test_missing_weights_are_skipped_with_the_reason(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    gt = textured(64, 64)
    res = score_views([gt, gt], [gt, gt], metrics=("psnr", "lpips", "fid", "kid"), flow="raft-large")
    folder = tmp_path / "hub" / "checkpoints"
    assert "missing weights for LPIPS (alex backbone, default): alexnet-owt-7be5be79.pth" in res.skipped["lpips"]
    assert all(str(tmp_path) not in reason for reason in res.skipped.values())  # records name no local folder
    assert "https://download.pytorch.org/models/alexnet-owt-7be5be79.pth" in res.skipped["lpips"]
    assert "weights-inception-2015-12-05-6726825d.pth" in res.skipped["fid"]
    assert "torch-fidelity/releases/download/v0.2.0" in res.skipped["kid"]
    assert "raft_large_C_T_V1-22a6c225.pth" in res.skipped["flow"]
    assert set(res.per_view[0]) == {"psnr_direct"}  # no number stands in for a skipped metric
    assert res.set_metrics == {}
    assert not folder.exists()  # nothing was downloaded


def test_too_few_views_skip_the_set_metrics():
    gt = textured(32, 32)
    res = score_views([gt], [gt], metrics=("psnr", "fid"))
    assert res.skipped["fid"] == "needs at least 2 views, got 1"


def test_lpips_missing_weights_message(tmp_path):
    from plantbench.metrics.lpips import LPIPS

    with pytest.raises(W.MissingWeightsError) as err:
        LPIPS("vgg", weights_dir=tmp_path)
    assert str(err.value) == (
        f"{tmp_path / 'vgg16-397923af.pth'}: missing weights for LPIPS (vgg backbone); download "
        f"https://download.pytorch.org/models/vgg16-397923af.pth into {tmp_path} (or run `plantbench weights "
        "--download --only lpips-vgg`, or pass --weights-dir)")


def test_a_corrupt_weight_file_fails_its_hash_prefix(tmp_path):
    (tmp_path / "alexnet-owt-7be5be79.pth").write_bytes(b"not alexnet")
    with pytest.raises(W.MissingWeightsError, match="SHA-256 of the file does not start with 7be5be79"):
        W.require("lpips-alex", tmp_path)
    assert [r.state for r in W.status(tmp_path, ["lpips-alex", "lpips-vgg"])] == ["bad-hash", "missing"]


def test_registry_matches_torch_hub_torchvision_and_torch_fidelity(tmp_path, monkeypatch):
    import torch.hub
    from torch_fidelity.feature_extractor_inceptionv3 import URL_INCEPTION_V3
    from torchvision.models import AlexNet_Weights, SqueezeNet1_1_Weights, VGG16_Weights
    from torchvision.models.optical_flow import Raft_Large_Weights

    assert W.HASH_REGEX.pattern == torch.hub.HASH_REGEX.pattern
    assert W.WEIGHTS["lpips-alex"].url == AlexNet_Weights.IMAGENET1K_V1.url
    assert W.WEIGHTS["lpips-vgg"].url == VGG16_Weights.IMAGENET1K_V1.url
    assert W.WEIGHTS["lpips-squeeze"].url == SqueezeNet1_1_Weights.IMAGENET1K_V1.url
    assert W.WEIGHTS["raft-large"].url == Raft_Large_Weights.C_T_V1.url
    assert W.WEIGHTS["inception"].url == URL_INCEPTION_V3
    for entry in W.WEIGHTS.values():
        assert entry.url.endswith("/" + entry.filename) and len(entry.sha256_prefix) == 8
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    assert W.torch_hub_checkpoints() == tmp_path / "hub" / "checkpoints"
    assert W.torch_hub_checkpoints().parent == __import__("pathlib").Path(torch.hub.get_dir())


def _fake_entry(monkeypatch, content: bytes, tmp_path):
    digest = hashlib.sha256(content).hexdigest()
    src = tmp_path / "served.bin"
    src.write_bytes(content)
    entry = W.WeightFile("fake", "a test", f"fake-{digest[:8]}.pth", src.as_uri(), None)
    monkeypatch.setitem(W.WEIGHTS, "fake", entry)
    return entry, src


def test_download_checks_the_prefix_and_renames_atomically(tmp_path, monkeypatch):
    entry, src = _fake_entry(monkeypatch, b"weights" * 1000, tmp_path)
    dest_dir = tmp_path / "weights"
    path = W.download("fake", dest_dir)  # a file:// URL: no network
    assert path == dest_dir / entry.filename and path.read_bytes() == src.read_bytes()
    assert W.require("fake", dest_dir) == path
    src.write_bytes(b"something else")
    path.unlink()
    with pytest.raises(UserError, match=f"expected prefix {entry.sha256_prefix}"):
        W.download("fake", dest_dir)
    assert list(dest_dir.iterdir()) == []  # neither the file nor a partial one is left
    with pytest.raises(UserError, match="cannot download"):
        W.download("fake", dest_dir, url=(tmp_path / "absent").as_uri())


def test_weights_verb_lists_checks_and_reports_json(tmp_path):
    from click.testing import CliRunner

    from plantbench.cli.metrics import weights

    runner = CliRunner()
    out = runner.invoke(weights, ["--weights-dir", str(tmp_path), "--json"])
    assert out.exit_code == 0
    rows = json.loads(out.output)
    assert [r["key"] for r in rows] == list(W.WEIGHTS)
    assert all(r["state"] == "missing" and r["path"].startswith(str(tmp_path)) for r in rows)
    text = runner.invoke(weights, ["--weights-dir", str(tmp_path), "--only", "raft-large"])
    assert "raft_large_C_T_V1-22a6c225.pth" in text.output and "MISSING" in text.output
    assert runner.invoke(weights, ["--weights-dir", str(tmp_path), "--check"]).exit_code == 1


# ---------------------------------------------------------------- LPIPS internals

def test_lpips_forward_equals_torchmetrics_and_backbone_loads(tmp_path):
    import torch
    from torchmetrics.functional.image.lpips import _NoTrainLpips
    from torchvision.models import alexnet

    from plantbench.metrics.lpips import LPIPS, _load_backbone

    torch.manual_seed(0)
    ours = LPIPS("alex", random_backbone=True, device="cpu")
    ref = _NoTrainLpips(net="alex", pretrained=True, pnet_rand=True)
    ref.load_state_dict(ours.model.state_dict())
    ref_spatial = _NoTrainLpips(net="alex", pretrained=True, pnet_rand=True, spatial=True)
    ref_spatial.load_state_dict(ours.model.state_dict())
    a, b = noisy_pair(64, 72, seed=1)
    ta, tb = (torch.from_numpy(x).permute(2, 0, 1)[None] for x in (a, b))
    with torch.inference_mode():
        assert ours(a, b) == pytest.approx(float(ref(ta, tb, normalize=True)), rel=1e-5)
        np.testing.assert_allclose(ours.spatial(a, b), ref_spatial(ta, tb, normalize=True)[0, 0].numpy(),
                                   rtol=1e-5, atol=1e-7)
    assert np.isnan(ours.masked(a, b, np.zeros((64, 72), bool)))
    # torchvision's ``features.N`` tensors land in torchmetrics' ``sliceK.N`` modules
    tv = alexnet(weights=None)
    path = tmp_path / "alex.pth"
    torch.save(tv.state_dict(), path)
    _load_backbone(ours.model.net, path)
    assert torch.equal(ours.model.net.slice2.state_dict()["3.weight"], tv.features[3].weight)


# ---------------------------------------------------------------- FID and KID

class TinyFeatures:
    """Builds a small feature extractor: uint8 (N, 3, H, W) -> (N, 6) features."""

    @staticmethod
    def build():
        import torch

        class Net(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.conv = torch.nn.Conv2d(3, 6, 4, stride=4)

            def forward(self, x):
                return torch.tanh(self.conv(x.float() / 255.0)).mean(dim=(2, 3)) * 3.0

        torch.manual_seed(0)
        return Net().eval()


def test_fid_math_matches_scipy_sqrtm_with_a_custom_feature_module():
    import scipy.linalg
    import torch

    from plantbench.metrics.distribution import extract_features, fid, fid_from_features, kid_from_features

    rng = np.random.default_rng(0)
    real = [rng.random((16, 16, 3), dtype=np.float32) for _ in range(40)]
    fake = [np.clip(rng.random((16, 16, 3), dtype=np.float32) * 0.8 + 0.1, 0, 1) for _ in range(30)]
    net = TinyFeatures.build()
    with torch.inference_mode():
        fr = net(torch.stack([(torch.from_numpy(x).permute(2, 0, 1) * 255).to(torch.uint8) for x in real]))
        ff = net(torch.stack([(torch.from_numpy(x).permute(2, 0, 1) * 255).to(torch.uint8) for x in fake]))
    fr, ff = fr.double().numpy(), ff.double().numpy()
    mu1, mu2 = fr.mean(0), ff.mean(0)
    s1, s2 = np.cov(fr, rowvar=False), np.cov(ff, rowvar=False)
    covmean = scipy.linalg.sqrtm(s1 @ s2).real
    expected = float(((mu1 - mu2) ** 2).sum() + np.trace(s1) + np.trace(s2) - 2 * np.trace(covmean))
    assert expected > 0.01
    assert fid(real, fake, feature=net) == pytest.approx(expected, rel=1e-6)  # torchmetrics with our module
    feats_r, feats_f = extract_features(real, net), extract_features(fake, net)
    assert fid_from_features(feats_r, feats_f) == pytest.approx(expected, rel=1e-6)
    # KID with one subset of all 30 samples: the unbiased polynomial-kernel MMD
    k = lambda x, y: (x @ y.T / x.shape[1] + 1) ** 3  # noqa: E731
    m = 30
    xr = fr[:m]
    kxx, kyy, kxy = k(xr, xr), k(ff, ff), k(xr, ff)
    mmd = ((kxx.sum() - np.trace(kxx)) + (kyy.sum() - np.trace(kyy))) / (m * (m - 1)) - 2 * kxy.mean()
    mean, std = kid_from_features(feats_r[:m], feats_f, subset_size=m, subsets=1)
    assert mean == pytest.approx(mmd, rel=1e-6) and std == 0
    with pytest.raises(ValueError, match=r"KID subset size 50 must be in \[2, 30\]"):
        kid_from_features(feats_r, feats_f, subset_size=50)


# ---------------------------------------------------------------- geometry

def test_geometry_metrics_on_a_sphere_and_a_shifted_sphere(tmp_path):
    import open3d as o3d

    r, d = 0.10, 0.01
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=r, resolution=80)
    moved = o3d.geometry.TriangleMesh(sphere).translate((d, 0.0, 0.0))
    same = geometry_score(sphere, sphere, threshold=0.005, n_points=100_000)
    assert same.chamfer < 0.001 and same.fscore > 0.99  # two samplings of one sphere: ~0.6 mm apart
    # analytic: distance from r*u to the sphere centred at (d, 0, 0) is | |r u - d e_x| - r |
    rng = np.random.default_rng(0)
    u = rng.standard_normal((200_000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    dist = np.abs(np.linalg.norm(r * u - [d, 0, 0], axis=1) - r)
    score = geometry_score(moved, sphere, threshold=0.005, n_points=100_000)
    assert score.chamfer == pytest.approx(dist.mean(), abs=0.0003)  # 5.0 mm; sampling adds ~0.1 mm
    assert score.accuracy == pytest.approx(score.completeness, rel=0.05)
    assert score.fscore == pytest.approx((dist < 0.005).mean(), abs=0.02)  # about one half
    # points and files go in as well
    path = tmp_path / "moved.ply"
    o3d.io.write_triangle_mesh(str(path), moved)
    pts = np.asarray(sphere.sample_points_uniformly(100_000).points)
    from_file = geometry_score(pts, path, threshold=0.005, n_points=100_000)
    assert from_file.chamfer == pytest.approx(score.chamfer, abs=0.0003)
    with pytest.raises(UserError, match="geometry file not found"):
        geometry_score(pts, tmp_path / "absent.ply")


# ---------------------------------------------------------------- with the real weights, where a machine has them

@pytest.mark.parametrize("key", ["lpips-alex", "inception"])
def test_real_weights_when_present(key):
    path = W.expected_path(key)
    if not W.verify(key, path):
        pytest.skip(f"{path.name} is not in {path.parent} (see `plantbench weights`)")
    a, b = textured(128, 128, seed=1), textured(128, 128, seed=2)
    if key == "lpips-alex":
        from plantbench.metrics.lpips import LPIPS

        lp = LPIPS("alex", device="cpu")
        assert lp(a, a) == pytest.approx(0.0, abs=1e-6) and 0.1 < lp(a, b) < 1.0
    else:
        res = score_views([a, b, a], [b, a, b], metrics=("fid", "kid"), flow="dis-fast")
        assert res.set_metrics["fid_direct"] > 0 and "fid" not in res.skipped


def test_score_views_set_metrics_with_a_stand_in_feature_extractor(monkeypatch):
    """The FID/KID plumbing of score_views (features per set, three FIDs, KID) without the
    Inception weights: a small module stands in for the extractor."""
    import torch

    from plantbench.metrics import distribution

    net = TinyFeatures.build()

    class StandIn:
        def __init__(self, **kwargs):
            self.num_features = 6

        def __call__(self, batch):
            with torch.inference_mode():
                return net(batch).double()

    monkeypatch.setattr(distribution, "InceptionFeatures", StandIn)
    gts = [textured(64, 64, seed=s) for s in range(8)]
    preds = [shifted(g, 2.0, 1.0) for g in gts]
    res = score_views(preds, gts, canonical=gts, metrics=("fid", "kid"), kid_subset_size=4)
    assert set(res.set_metrics) == {f"{m}_{v}" for m in ("fid", "kid") for v in ("direct", "warped", "canonical")} | {
        f"kid_{v}_std" for v in ("direct", "warped", "canonical")}
    expected = distribution.fid(gts, preds, feature=net)
    assert res.set_metrics["fid_direct"] == pytest.approx(expected, rel=1e-6)
    assert res.set_metrics["fid_canonical"] == pytest.approx(expected, rel=1e-6)  # canonical renders = gts here
    assert res.skipped == {} and res.per_view == [{} for _ in gts]
