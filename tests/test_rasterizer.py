"""Tests of the differentiable Gaussian rasterizer: reference vs finite differences, fast backends vs reference."""

from __future__ import annotations

import math

import torch

from baselines.gs.rasterizer import RasterOutput, rasterize
from baselines.gs.rasterizer.scenes import look_camera, random_box_scene

PARAMS = ("means", "quats", "scales", "opacities", "sh")


def _render(scene, width, height, backend, sh_degree=3, bg=(0.2, 0.3, 0.4), viewmat=None, K=None) -> RasterOutput:
    dtype = scene["means"].dtype
    vm, KK = look_camera(width, height, dtype=dtype)
    return rasterize(**scene, viewmat=vm if viewmat is None else viewmat, K=KK if K is None else K,
                     width=width, height=height, sh_degree=sh_degree,
                     background=torch.tensor(bg, dtype=dtype), backend=backend)


def _loss_weights(height, width, dtype, seed=1):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(height, width, 3, generator=g, dtype=dtype),
            torch.randn(height, width, generator=g, dtype=dtype),
            torch.randn(height, width, generator=g, dtype=dtype))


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
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-5, rtol=1e-4)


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
