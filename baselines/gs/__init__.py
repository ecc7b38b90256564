"""3D Gaussian splatting baseline: a differentiable rasterizer (``baselines.gs.rasterizer``) and a trainer."""
