"""Tests of the differentiable Gaussian rasterizer: reference vs finite differences, fast backends vs reference."""

from __future__ import annotations

import math

import pytest
import torch

from baselines.gs.rasterizer import RasterOutput, gsplat_available, rasterize
from baselines.gs.rasterizer.scenes import look_camera, random_box_scene

PARAMS = ("means", "quats", "scales", "opacities", "sh")


def _render(scene, width, height, backend, sh_degree=3, bg=(0.2, 0.3, 0.4), viewmat=None, K=None) -> RasterOutput:
    dtype = scene["means"].dtype
    vm, KK = look_camera(width, height, dtype=dtype)
    return rasterize(**scene, viewmat=vm if viewmat is None else viewmat, K=KK if K is None else K,
                     width=width, height=height, sh_degree=sh_degree,
                     background=torch.tensor(bg, dtype=dtype), backend=backend)


def _loss_weights(height, width, dtype, seed=1):
    """Random per-pixel weights (drawn in float64 so that every dtype gets the same loss)."""
    g = torch.Generator().manual_seed(seed)
    return tuple(torch.randn(*shape, generator=g, dtype=torch.float64).to(dtype)
                 for shape in ((height, width, 3), (height, width), (height, width)))


def _loss(out: RasterOutput, w) -> torch.Tensor:
    return (out.color * w[0]).sum() + (out.depth * w[1]).sum() + (out.alpha * w[2]).sum()


def test_reference_matches_finite_differences():
    width, height = 36, 20  # three tiles across, two down (the last ones partial)
    scene = random_box_scene(6, sh_degree=3, seed=3, dtype=torch.float64, scale_range=(0.15, 0.4))
    vm, K = look_camera(width, height, dtype=torch.float64)
    bg = torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    w = _loss_weights(height, width, torch.float64)

    def f(*args):
        kw = dict(zip(PARAMS, args, strict=True))
        out = rasterize(**kw, viewmat=vm, K=K, width=width, height=height, sh_degree=3, background=bg,
                        backend="torch")
        return _loss(out, w)

    inputs = tuple(scene[k].clone().requires_grad_() for k in PARAMS)
    out = f(*inputs)
    assert out.abs() > 0
    # fast mode compares v^T J u for random u, v against finite differences (one JVP instead of one per input)
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-5, rtol=1e-4, fast_mode=True)


def test_reference_single_gaussian_closed_form():
    """One isotropic Gaussian on the optical axis: colour = bg + alpha (c - bg) at every pixel."""
    width, height = 32, 32
    dtype = torch.float64
    vm, K = look_camera(width, height, dtype=dtype)
    scene = {"means": torch.tensor([[0.0, 0.0, 3.0]], dtype=dtype),
             "quats": torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=dtype),
             "scales": torch.full((1, 3), 0.1, dtype=dtype),
             "opacities": torch.tensor([0.8], dtype=dtype),
             "sh": torch.zeros(1, 1, 3, dtype=dtype)}
    scene["sh"][0, 0] = torch.tensor([0.2, 0.4, -0.3], dtype=dtype) / 0.28209479177387814
    bg = torch.tensor([0.1, 0.1, 0.1], dtype=dtype)
    out = rasterize(**scene, viewmat=vm, K=K, width=width, height=height, sh_degree=0, background=bg, backend="torch")
    f = K[0, 0].item()
    sigma2 = (f * 0.1 / 3.0) ** 2 + 0.3
    ys, xs = torch.meshgrid(torch.arange(height, dtype=dtype) + 0.5, torch.arange(width, dtype=dtype) + 0.5,
                            indexing="ij")
    alpha = 0.8 * torch.exp(-0.5 * ((xs - 16) ** 2 + (ys - 16) ** 2) / sigma2)
    radius = math.ceil(3 * math.sqrt(sigma2))
    inside = (alpha >= 1 / 255) & ((xs - 16).abs() < 16 + radius)
    alpha = torch.where(inside, alpha, torch.zeros_like(alpha))
    color = torch.tensor([0.7, 0.9, 0.2], dtype=dtype)
    expect = bg + alpha[..., None] * (color - bg)
    torch.testing.assert_close(out.color, expect)
    torch.testing.assert_close(out.alpha, alpha)
    torch.testing.assert_close(out.depth, 3.0 * alpha)
    assert out.radii.tolist() == [radius]


def _random_pose(seed, dtype):
    """A rotated, translated world-to-camera matrix and its inverse."""
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(4, generator=g, dtype=torch.float64)
    from baselines.gs.rasterizer.projection import quat_to_rotmat

    R = quat_to_rotmat(q[None])[0]
    t = torch.randn(3, generator=g, dtype=torch.float64)
    vm = torch.eye(4, dtype=torch.float64)
    vm[:3, :3] = R
    vm[:3, 3] = t
    return vm.to(dtype), torch.linalg.inv(vm).to(dtype)


def _compare(scene64, width, height, sh_degree=3, viewmat=None, K=None, backend="numba", tol=1e-4, bg=(0.2, 0.3, 0.4)):
    """Render with the float64 reference and with ``backend`` in float32; compare outputs and all gradients."""
    results = {}
    for name, dtype in (("torch", torch.float64), (backend, torch.float32)):
        scene = {k: v.to(dtype).clone().requires_grad_() for k, v in scene64.items()}
        out = _render(scene, width, height, name, sh_degree=sh_degree, bg=bg,
                      viewmat=None if viewmat is None else viewmat.to(dtype), K=None if K is None else K.to(dtype))
        loss = _loss(out, _loss_weights(height, width, dtype))
        loss.backward()
        results[name] = {"color": out.color, "depth": out.depth, "alpha": out.alpha, "radii": out.radii,
                         "means2d.grad": out.means2d.grad, **{f"{k}.grad": v.grad for k, v in scene.items()}}
    ref, got = results["torch"], results[backend]
    if backend != "gsplat":  # gsplat's radii are its own per-axis extents
        assert torch.equal(ref["radii"], got["radii"])
    for key in ref:
        if key == "radii":
            continue
        a, b = got[key].detach().double().cpu(), ref[key].detach()
        assert a.shape == b.shape, key
        scale = max(b.abs().max().item(), 1e-12)
        err = (a - b).abs().max().item()
        assert err <= tol * scale, f"{key}: max error {err:.3g} vs scale {scale:.3g}"
    return ref


def test_numba_matches_reference_random_scene():
    width, height = 72, 40
    scene = random_box_scene(800, seed=0, dtype=torch.float64, scale_range=(0.04, 0.2))
    ref = _compare(scene, width, height)
    assert ref["alpha"].max() > 0.999 and ref["alpha"].min() < 0.9   # saturated and thin pixels


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_transmittance_stop_closed_form(backend):
    """Four stacked Gaussians centred on a pixel centre: alpha 0.99 (clamped), 0.95, 0.95, 0.5 there. The third
    would take T from 5e-4 to 2.5e-5 < 1e-4, so that pixel composites exactly the first two."""
    dtype = torch.float64
    width, height = 32, 32
    vm, K = look_camera(width, height, dtype=dtype)
    z = torch.tensor([2.0, 2.5, 3.0, 3.5], dtype=dtype)
    u = 16.5  # pixel (16, 16)
    means = torch.stack([(u - 16.0) * z / K[0, 0], (u - 16.0) * z / K[1, 1], z], dim=1)
    colors = torch.tensor([[0.9, 0.1, 0.1], [0.1, 0.9, 0.1], [0.1, 0.1, 0.9], [0.5, 0.5, 0.5]], dtype=dtype)
    scene = {"means": means, "quats": torch.tensor([[1.0, 0.0, 0.0, 0.0]] * 4, dtype=dtype),
             "scales": torch.full((4, 3), 0.2, dtype=dtype),
             "opacities": torch.tensor([0.999, 0.95, 0.95, 0.5], dtype=dtype),
             "sh": ((colors - 0.5) / 0.28209479177387814)[:, None, :].clone()}
    scene = {k: v.to(torch.float32 if backend == "numba" else dtype).requires_grad_() for k, v in scene.items()}
    bg = (0.2, 0.3, 0.4)
    out = _render(scene, width, height, backend, sh_degree=0, bg=bg)
    expect = 0.99 * colors[0] + 0.01 * 0.95 * colors[1] + 0.01 * 0.05 * torch.tensor(bg, dtype=dtype)
    torch.testing.assert_close(out.color[16, 16].double(), expect, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out.alpha[16, 16].double(), torch.tensor(1 - 5e-4, dtype=dtype), rtol=1e-5, atol=1e-6)
    out.color[16, 16].sum().backward()
    assert scene["sh"].grad[:2].abs().min() > 0
    assert scene["sh"].grad[2:].abs().max() == 0    # stopped before the third, so the back layers get nothing


def test_numba_matches_reference_posed_camera_and_opaque_gaussians():
    """Rotated camera, off-centre principal point, opacities past the 0.99 clamp, SH degree 1 of 3 stored."""
    width, height = 50, 34
    vm, inv = _random_pose(7, torch.float64)
    scene = random_box_scene(300, seed=4, dtype=torch.float64, scale_range=(0.05, 0.2))
    scene["means"] = scene["means"] @ inv[:3, :3].T + inv[:3, 3]   # same view content, moved into the world frame
    scene["opacities"] = torch.linspace(0.2, 0.9995, 300, dtype=torch.float64)
    K = torch.tensor([[40.0, 0.0, 22.0], [0.0, 44.0, 19.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    _compare(scene, width, height, sh_degree=1, viewmat=vm, K=K)


def test_edge_cases_behind_outside_and_fov_clamp():
    """Gaussians behind the camera, inside the near plane, far outside the image, and big ones beyond 1.3x the FoV
    whose footprint still reaches the image (the Jacobian clamp is active for them)."""
    dtype = torch.float64
    width, height = 40, 30
    means = torch.tensor([[0.0, 0.0, -2.0], [0.1, 0.0, 0.005], [50.0, 0.0, 3.0], [0.0, -40.0, 3.0],
                          [3.5, 0.2, 2.0], [-0.2, 2.4, 2.0], [0.1, 0.1, 3.0], [-0.3, 0.1, 2.5]], dtype=dtype)
    n = means.shape[0]
    g = torch.Generator().manual_seed(0)
    scene = {"means": means, "quats": torch.randn(n, 4, generator=g, dtype=dtype),
             "scales": torch.tensor([[0.3, 0.3, 0.3]] * 4 + [[1.5, 0.8, 1.0], [0.9, 1.4, 1.2]] + [[0.2, 0.1, 0.3]] * 2,
                                    dtype=dtype),
             "opacities": torch.full((n,), 0.7, dtype=dtype),
             "sh": 0.3 * torch.randn(n, 16, 3, generator=g, dtype=dtype)}
    ref = _compare(scene, width, height)
    radii = ref["radii"].tolist()
    assert radii[:4] == [0, 0, 0, 0]
    assert all(r > 0 for r in radii[4:])
    for key in ("means.grad", "quats.grad", "scales.grad", "opacities.grad", "sh.grad", "means2d.grad"):
        assert ref[key][:4].abs().max() == 0, key          # culled Gaussians get no gradient
        assert ref[key][4:6].abs().max() > 0, key          # the clamped-FoV ones do
    from baselines.gs.rasterizer import project

    vm, K = look_camera(width, height, dtype=dtype)
    xz = means[4:6, :2] / means[4:6, 2:]
    assert (xz.abs() > 1.3 * torch.tensor([width / 2, height / 2], dtype=dtype) / K[0, 0]).any(dim=1).all()
    assert (project(means, scene["quats"], scene["scales"], vm, K, width, height).radii[4:6] > 0).all()


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_empty_and_all_culled_scenes(backend):
    width, height = 20, 12
    bg = (0.25, 0.5, 0.75)
    for n, z in ((0, 3.0), (3, -1.0)):
        scene = {"means": torch.tensor([[0.0, 0.0, z]] * n).reshape(n, 3), "quats": torch.ones(n, 4),
                 "scales": torch.full((n, 3), 0.1), "opacities": torch.full((n,), 0.5),
                 "sh": torch.zeros(n, 4, 3)}
        scene = {k: v.requires_grad_() for k, v in scene.items()}
        out = _render(scene, width, height, backend, sh_degree=1, bg=bg)
        assert out.color.shape == (height, width, 3) and out.depth.shape == (height, width)
        torch.testing.assert_close(out.color, torch.tensor(bg).expand(height, width, 3))
        assert out.alpha.abs().max() == 0 and out.depth.abs().max() == 0
        assert out.radii.shape == (n,) and (out.radii == 0).all()
        if n:
            (out.color.sum() + out.depth.sum()).backward()
            assert out.means2d.grad is not None and out.means2d.grad.abs().max() == 0
            assert scene["means"].grad.abs().max() == 0


def test_bad_arguments_are_rejected():
    scene = random_box_scene(4)
    with pytest.raises(ValueError, match="unknown rasterizer backend 'cuda'"):
        _render(scene, 16, 16, "cuda")
    with pytest.raises(ValueError, match="sh_degree 3 needs 0..3 and 16 SH coefficients, sh has 4"):
        _render({**scene, "sh": scene["sh"][:, :4]}, 16, 16, "torch")
    with pytest.raises(ValueError, match=r"opacities must have shape \(4,\)"):
        _render({**scene, "opacities": scene["opacities"][:, None]}, 16, 16, "torch")


@pytest.mark.skipif(not gsplat_available(), reason="gsplat with CUDA is not available")
def test_gsplat_matches_reference():
    scene = random_box_scene(400, seed=2, dtype=torch.float64, scale_range=(0.03, 0.15))
    _compare(scene, 72, 40, backend="gsplat", tol=1e-2)  # alpha clamp 0.999 and tile ranges differ slightly
