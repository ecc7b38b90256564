"""Leaf motion: wind gusts plus the UAV's downwash, turned into per-leaf rotation and bending.

Air velocity (dimensionless "gust units": 1 = the RMS gust along the mean wind) acting on a
leaf at point ``x`` at capture time ``t`` with the UAV at ``p``::

    v(x, t, p) = A * ( m + g(x, t) + D * w(x, p) )

- ``A``: ``wind.amplitude`` (0 = static plant); ``D``: ``wind.downwash``.
- ``m``: a steady component, 0.5 along the mean wind direction (the plant leans).
- ``g``: gusts, a stationary Gaussian-like random field: the sum of 24 travelling plane
  waves ``a_k cos(k_k . x - w_k t + phi_k)`` with wavelengths log-uniform around
  ``gust_length_m`` (so leaves closer than that move together), directions within 45 deg of
  the mean wind, temporal frequencies from Taylor's frozen turbulence (convection speed
  ``gust_length_m / gust_period_s``) plus a spread, and velocity amplitudes mostly along the
  wind (lateral 0.6, vertical 0.35 of it); normalised to unit RMS along the wind.
- ``w``: downwash of a small quadcopter: a downward jet below the UAV, Gaussian across with
  width ``s(d) = 0.12 m + d tan 25deg`` at depth ``d`` below the rotors and centre speed
  falling as ``(0.12 / s)**2`` (momentum flux conserved), plus a radial wall jet (outwash)
  along the ground from the point below the UAV, decaying as ``1 / distance`` and with height
  (scale 0.15 m).

Each leaf responds quasi-statically with its compliance ``c`` (from its length and a
log-normal factor drawn from the seed) and a flutter term (1.5-4 Hz sinusoid, random phase).
With ``f = v`` in the leaf's frame (x out along the leaf, y lateral, z up)::

    pitch = 0.22 c (-f_z + 0.3 f_x) + 0.3 A c sin(...)   (+ lowers the tip)
    yaw   = 0.18 c f_y
    twist = 0.25 c f_y + 0.3 A c sin(...)
    bend  = -0.30 c f_z                                  (+ curls the tip down)

each saturated smoothly (``m tanh(x / m)``) at 0.6 / 0.6 / 0.7 / 0.9 rad. Leaves outside
``moving_leaves`` and views outside ``moving_views`` stay at rest (all angles exactly 0).
A leaf that would dip into the soil has all its angles scaled down until it clears it by 3 mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plantbench.synth.config import WindConfig
from plantbench.synth.plants import MOTION_ANGLES, Plant

N_MODES = 24
STEADY = 0.5
GAIN = np.array([0.22, 0.18, 0.25, 0.30])  # pitch, yaw, twist, bend per gust unit
LIMIT = np.array([0.6, 0.6, 0.7, 0.9])  # rad
FLUTTER = 0.3
ROTOR_SCALE = 0.12  # m
SPREAD = np.tan(np.radians(25.0))
DOWNWASH_PEAK = 12.0  # core speed at the rotor scale, gust units
OUTWASH = 0.5  # wall-jet strength relative to the core at the ground
OUTWASH_HEIGHT = 0.15  # m
CLEARANCE = 0.003  # m: a posed leaf stays this far above the soil


@dataclass(frozen=True)
class GustField:
    """Sum of plane waves; ``__call__`` gives velocities (N, 3) at points (N, 3), time t (s)."""

    k: np.ndarray  # (M, 2) horizontal wave vectors, rad/m
    omega: np.ndarray  # (M,) rad/s
    phase: np.ndarray  # (M,)
    amp: np.ndarray  # (M, 3) velocity amplitude per mode
    direction: np.ndarray  # (3,) unit mean wind direction (horizontal)

    @classmethod
    def draw(cls, cfg: WindConfig, rng: np.random.Generator) -> GustField:
        heading = np.radians(cfg.direction_deg) if cfg.direction_deg is not None else rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(heading), np.sin(heading), 0.0])
        lat = np.array([-d[1], d[0], 0.0])
        wavelength = cfg.gust_length_m * np.exp(rng.uniform(np.log(0.4), np.log(2.5), N_MODES))
        kdir = heading + rng.uniform(-np.pi / 4, np.pi / 4, N_MODES)
        kmag = 2 * np.pi / wavelength
        k = np.stack([kmag * np.cos(kdir), kmag * np.sin(kdir)], 1)
        speed = cfg.gust_length_m / cfg.gust_period_s
        omega = kmag * speed * rng.uniform(0.7, 1.3, N_MODES)
        phase = rng.uniform(0, 2 * np.pi, N_MODES)
        comp = rng.normal(size=(N_MODES, 3)) * [1.0, 0.6, 0.35]
        amp = comp[:, :1] * d + comp[:, 1:2] * lat + comp[:, 2:3] * np.array([0.0, 0.0, 1.0])
        # E[cos^2] = 1/2 per mode: scale to unit RMS along d
        amp *= np.sqrt(2.0 / np.sum(comp[:, 0] ** 2))
        return cls(k, omega, phase, amp, d)

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        arg = x[:, :2] @ self.k.T - self.omega * t + self.phase  # (N, M)
        return np.cos(arg) @ self.amp


def downwash(x: np.ndarray, uav: np.ndarray) -> np.ndarray:
    """Rotor-wash velocity (N, 3), gust units, at points x (N, 3) for the UAV at ``uav`` (3,)."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    uav = np.asarray(uav, dtype=np.float64)
    depth = np.maximum(uav[2] - x[:, 2], 0.0)
    rel = x[:, :2] - uav[:2]
    rho = np.linalg.norm(rel, axis=1)
    s = ROTOR_SCALE + depth * SPREAD
    core = DOWNWASH_PEAK * (ROTOR_SCALE / s) ** 2 * np.exp(-((rho / s) ** 2))
    down = np.zeros_like(x)
    down[:, 2] = -core
    radial = rel / np.maximum(rho, 1e-6)[:, None]
    down[:, :2] += (core * SPREAD)[:, None] * radial  # the jet spreads outward
    s_g = ROTOR_SCALE + uav[2] * SPREAD
    wall = (OUTWASH * DOWNWASH_PEAK * (ROTOR_SCALE / s_g) ** 2 * np.minimum(1.0, s_g / np.maximum(rho, 1e-6))
            * np.exp(-np.maximum(x[:, 2], 0.0) / OUTWASH_HEIGHT))
    down[:, :2] += wall[:, None] * radial
    return down


def _keep_above_ground(leaf, angles: np.ndarray) -> np.ndarray:
    """Scale a leaf's angles down (bisection) until no posed vertex is below ``CLEARANCE``."""
    if not angles.any() or leaf.posed(*angles)[:, 2].min() >= CLEARANCE:
        return angles
    lo, hi = 0.0, 1.0
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        if leaf.posed(*(angles * mid))[:, 2].min() >= CLEARANCE:
            lo = mid
        else:
            hi = mid
    return angles * lo


@dataclass(frozen=True)
class LeafMotion:
    """Per-view, per-leaf motion. ``angles`` (V, L, 4): pitch, yaw, twist, bend in radians."""

    view_names: tuple[str, ...]
    angles: np.ndarray
    compliance: np.ndarray  # (L,)
    flutter_hz: np.ndarray  # (L,)
    flutter_phase: np.ndarray  # (L,)
    moving: np.ndarray  # (L,) bool
    wind_direction: np.ndarray  # (3,)

    ANGLE_NAMES = MOTION_ANGLES

    def for_view(self, name: str) -> np.ndarray:
        return self.angles[self.view_names.index(name)]


def leaf_motion(plant: Plant, views, cfg: WindConfig, seed: int) -> LeafMotion:
    """Leaf angles for each view (a ``flight.CaptureView``: name, capture_time, uav_position)."""
    rng = np.random.default_rng([seed, 5])
    gusts = GustField.draw(cfg, rng)
    n = len(plant.leaves)
    length = np.array([lf.length for lf in plant.leaves])
    compliance = np.sqrt(length / 0.2) * np.exp(rng.normal(0.0, 0.25, n))
    flutter_hz = rng.uniform(1.5, 4.0, n)
    flutter_phase = rng.uniform(0, 2 * np.pi, (n, 2))
    moving = np.ones(n, bool) if cfg.moving_leaves is None else np.isin(np.arange(n), cfg.moving_leaves)
    centres = np.stack([lf.centre for lf in plant.leaves]) if n else np.zeros((0, 3))
    frames = np.stack([lf.frame for lf in plant.leaves]) if n else np.zeros((0, 3, 3))
    names = tuple(v.name for v in views)
    angles = np.zeros((len(views), n, 4))
    if cfg.amplitude > 0 and n:
        for i, v in enumerate(views):
            if cfg.moving_views is not None and v.name not in cfg.moving_views:
                continue
            t = float(v.capture_time or 0.0)
            vel = cfg.amplitude * (STEADY * gusts.direction + gusts(centres, t)
                                   + cfg.downwash * downwash(centres, v.uav_position))
            f = np.einsum("lij,li->lj", frames, vel)  # world -> leaf frame (frames are rotations)
            flut = cfg.amplitude * FLUTTER * np.sin(2 * np.pi * flutter_hz[:, None] * t + flutter_phase)
            raw = np.stack([GAIN[0] * (-f[:, 2] + 0.3 * f[:, 0]) + flut[:, 0],
                            GAIN[1] * f[:, 1],
                            GAIN[2] * f[:, 1] + flut[:, 1],
                            -GAIN[3] * f[:, 2]], 1) * compliance[:, None]
            angles[i] = np.where(moving[:, None], LIMIT * np.tanh(raw / LIMIT), 0.0)
            for lf in plant.leaves:
                angles[i, lf.index] = _keep_above_ground(lf, angles[i, lf.index])
    return LeafMotion(names, angles, compliance, flutter_hz, flutter_phase[:, 0], moving, gusts.direction)
