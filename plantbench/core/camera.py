"""Camera intrinsics for COLMAP camera models, with distortion.

Pixel convention (COLMAP's): the image spans [0, W] x [0, H]; the centre of the top-left
pixel is (0.5, 0.5). Projection of a camera-frame point (x, y, z), z > 0:
``(u, v) = (fx * xd + cx, fy * yd + cy)`` with ``(xd, yd) = distort(x / z, y / z)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# model name -> parameter names, in COLMAP's order
CAMERA_MODELS: dict[str, tuple[str, ...]] = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    "FULL_OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
}
_SINGLE_FOCAL = {"SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"}


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one COLMAP camera. ``params`` follow ``CAMERA_MODELS[model]``; pixels."""

    model: str
    width: int
    height: int
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.model not in CAMERA_MODELS:
            raise ValueError(
                f"unknown camera model {self.model!r}; supported: {', '.join(CAMERA_MODELS)}"
            )
        n = len(CAMERA_MODELS[self.model])
        params = tuple(float(p) for p in self.params)
        if len(params) != n:
            raise ValueError(f"{self.model} takes {n} parameters, got {len(params)}")
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @classmethod
    def pinhole(cls, fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> Camera:
        return cls("PINHOLE", width, height, (fx, fy, cx, cy))

    # -- parameters ---------------------------------------------------------------------------
    def _p(self) -> dict[str, float]:
        return dict(zip(CAMERA_MODELS[self.model], self.params, strict=True))

    @property
    def fx(self) -> float:
        return self.params[0]

    @property
    def fy(self) -> float:
        return self.params[0] if self.model in _SINGLE_FOCAL else self.params[1]

    @property
    def cx(self) -> float:
        return self._p()["cx"]

    @property
    def cy(self) -> float:
        return self._p()["cy"]

    @property
    def K(self) -> np.ndarray:
        """3x3 calibration matrix (pixels)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> dict[str, float]:
        """Distortion terms by name (empty for pinhole models)."""
        return {k: v for k, v in self._p().items() if k not in ("f", "fx", "fy", "cx", "cy")}

    @property
    def is_distorted(self) -> bool:
        return any(v != 0.0 for v in self.distortion.values())

    @property
    def fov_x(self) -> float:
        """Horizontal field of view of the pinhole part (radians)."""
        return 2.0 * float(np.arctan(self.width / (2.0 * self.fx)))

    @property
    def fov_y(self) -> float:
        return 2.0 * float(np.arctan(self.height / (2.0 * self.fy)))

    # -- distortion in normalised image coordinates ------------------------------------------------
    def distort(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) undistorted normalised coordinates -> (N, 2) distorted ones."""
        xy = np.asarray(xy, dtype=np.float64)
        d = self._p()
        u, v = xy[..., 0], xy[..., 1]
        if self.model in ("SIMPLE_PINHOLE", "PINHOLE"):
            return xy.copy()
        r2 = u * u + v * v
        if self.model == "SIMPLE_RADIAL":
            radial = 1.0 + d["k"] * r2
            return np.stack([u * radial, v * radial], axis=-1)
        if self.model == "RADIAL":
            radial = 1.0 + d["k1"] * r2 + d["k2"] * r2 * r2
            return np.stack([u * radial, v * radial], axis=-1)
        if self.model == "OPENCV":
            radial = 1.0 + d["k1"] * r2 + d["k2"] * r2 * r2
        else:  # FULL_OPENCV
            r4, r6 = r2 * r2, r2 * r2 * r2
            radial = (1.0 + d["k1"] * r2 + d["k2"] * r4 + d["k3"] * r6) / (
                1.0 + d["k4"] * r2 + d["k5"] * r4 + d["k6"] * r6
            )
        p1, p2 = d["p1"], d["p2"]
        uv = u * v
        du = u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u * u)
        dv = v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v * v)
        return np.stack([du, dv], axis=-1)

    def undistort(self, xy_d: np.ndarray, iterations: int = 50) -> np.ndarray:
        """(N, 2) distorted normalised coordinates -> undistorted, by Newton's method.

        Same scheme as COLMAP's iterative undistortion (numerical Jacobian).
        """
        xy_d = np.asarray(xy_d, dtype=np.float64)
        if not self.is_distorted:
            return xy_d.copy()
        x = xy_d.copy()
        eps = 1e-9
        for _ in range(iterations):
            f = self.distort(x) - xy_d
            h = np.maximum(np.abs(x) * 1e-6, eps)
            jx = (self.distort(x + np.stack([h[..., 0], 0 * h[..., 0]], -1)) - self.distort(
                x - np.stack([h[..., 0], 0 * h[..., 0]], -1))) / (2 * h[..., :1])
            jy = (self.distort(x + np.stack([0 * h[..., 1], h[..., 1]], -1)) - self.distort(
                x - np.stack([0 * h[..., 1], h[..., 1]], -1))) / (2 * h[..., 1:])
            a, c = jx[..., 0], jx[..., 1]  # d(fu)/dx, d(fv)/dx
            b, e = jy[..., 0], jy[..., 1]  # d(fu)/dy, d(fv)/dy
            det = a * e - b * c
            det = np.where(np.abs(det) < 1e-15, 1e-15, det)
            step = np.stack([(e * f[..., 0] - b * f[..., 1]) / det,
                             (-c * f[..., 0] + a * f[..., 1]) / det], -1)
            x = x - step
            if np.max(np.abs(step), initial=0.0) < 1e-12:
                break
        return x

    # -- projection -----------------------------------------------------------------------------
    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame points (z > 0) -> (N, 2) pixel coordinates."""
        p = np.asarray(points_cam, dtype=np.float64)
        xy = p[..., :2] / p[..., 2:3]
        xd = self.distort(xy)
        return np.stack([self.fx * xd[..., 0] + self.cx, self.fy * xd[..., 1] + self.cy], -1)

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixel coordinates -> (N, 3) camera-frame rays with z = 1."""
        uv = np.asarray(pixels, dtype=np.float64)
        xd = np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], -1)
        xy = self.undistort(xd)
        return np.concatenate([xy, np.ones_like(xy[..., :1])], axis=-1)

    # -- transformations of the image ----------------------------------------------------------
    def downscaled(self, factor: int) -> Camera:
        """Intrinsics after cropping the image to a multiple of ``factor`` at the top-left and
        shrinking it by exactly ``factor`` (each new pixel covers factor x factor old pixels).
        Focal lengths and principal point scale by 1/factor; distortion terms are unchanged."""
        if factor < 1:
            raise ValueError("factor must be a positive integer")
        names = CAMERA_MODELS[self.model]
        scaled = tuple(
            v / factor if n in ("f", "fx", "fy", "cx", "cy") else v
            for n, v in zip(names, self.params, strict=True)
        )
        return Camera(self.model, self.width // factor, self.height // factor, scaled)

    def cropped(self, x0: int, y0: int, width: int, height: int) -> Camera:
        """Intrinsics of the window [x0, x0 + width) x [y0, y0 + height) of the image."""
        p = self._p()
        p["cx"] -= x0
        p["cy"] -= y0
        return Camera(self.model, width, height, tuple(p.values()))

    def as_pinhole(self) -> Camera:
        """The PINHOLE form of an undistorted camera (3DGS reads SIMPLE_PINHOLE and PINHOLE)."""
        if self.is_distorted:
            raise ValueError(f"{self.model} camera has distortion; undistort the images first")
        return Camera.pinhole(self.fx, self.fy, self.cx, self.cy, self.width, self.height)
