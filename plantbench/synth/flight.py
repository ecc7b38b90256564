"""Cameras of a synthetic capture: the paper's four-circle flight and held-out novel views.

The boundary to the rest of synth is a list of ``CaptureView`` (pose, capture time, circle,
tilt); anything that produces such a list - e.g. a simulated, controlled flight with its
tracking errors - can replace ``ideal_flight``.

Geometry (paper, Sec. III-D and IV): circles of ``views_per_circle`` waypoints around the
plant, gimbal tilts 40/50/50/60 degrees, circles 1-2 at one height and 3-4 one step higher.
The camera looks at the plant centre, so a circle's radius is ``(height - aim_z) / tan(tilt)``:
it shrinks as the tilt grows at a given height (the pairs 1->2 and 3->4, and 1->4 overall).
Default heights put circle 1 at the distance where the subject (plant and markers, see
``SceneAssets.subject_radius``) fills 80 % of the vertical field of view; the step up is
0.35 x that distance.

Capture schedule: the paper reports 5-10 min per circle; we use ``circle_duration_s``
(default 450 s) per circle with waypoints evenly spaced in time, and ``transition_s``
(default 60 s) between circles. Times are seconds from the first image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plantbench.core.camera import Camera
from plantbench.core.geometry import Pose
from plantbench.synth.config import FlightConfig

# DJI Mini 3 Pro (FC3582), REFERENCE 3: fx ~ 1400 px at 2016 px wide, HFOV ~ 71 degrees
DJI_FX_AT_2016 = 1400.0


@dataclass(frozen=True)
class CaptureView:
    """One image of the flight: world-to-camera pose (OpenCV axes, metres) and its metadata."""

    name: str
    pose: Pose
    capture_time: float | None  # seconds since the first image; None for novel views
    circle: int  # 1-based circle; 0 for novel views
    tilt: float  # gimbal tilt below the horizon, radians
    waypoint: int

    @property
    def uav_position(self) -> np.ndarray:
        """Where the UAV is (the camera centre; the gimbal offset is neglected), metres."""
        return self.pose.center


def dji_mini3_camera(width: int, height: int) -> Camera:
    """PINHOLE intrinsics of the DJI Mini 3 Pro scaled to ``width`` (square pixels, centred)."""
    f = DJI_FX_AT_2016 * width / 2016.0
    return Camera.pinhole(f, f, width / 2.0, height / 2.0, width, height)


def default_heights(cfg: FlightConfig, camera: Camera, aim: np.ndarray, subject_radius: float) -> tuple[float, ...]:
    """Camera heights per circle: the first two circles low, the rest one step higher."""
    d1 = subject_radius / np.tan(0.8 * camera.fov_y / 2.0)
    low = float(aim[2] + d1 * np.sin(np.radians(cfg.tilts_deg[0])))
    high = low + 0.35 * d1
    n = len(cfg.tilts_deg)
    return tuple(low if i < max(1, n // 2) else high for i in range(n))


def _aimed(eye: np.ndarray, aim: np.ndarray) -> Pose:
    return Pose.look_at(eye, aim, up=(0.0, 0.0, 1.0))


def _jitter(pose: Pose, eye: np.ndarray, aim: np.ndarray, cfg: FlightConfig, rng: np.random.Generator) -> Pose:
    if cfg.jitter_position_m == 0 and cfg.jitter_rotation_deg == 0:
        return pose
    from scipy.spatial.transform import Rotation

    eye = eye + rng.normal(0.0, cfg.jitter_position_m, 3)
    base = _aimed(eye, aim)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.normal(0.0, np.radians(cfg.jitter_rotation_deg))
    R = Rotation.from_rotvec(axis * angle).as_matrix() @ base.R
    return Pose(R, -R @ eye)


def ideal_flight(cfg: FlightConfig, camera: Camera, aim: np.ndarray, subject_radius: float, seed: int,
                 start_azimuth: float | None = None) -> list[CaptureView]:
    """The waypoint images in capture order, named ``c{circle}_{waypoint:02d}.png``."""
    aim = np.asarray(aim, dtype=np.float64)
    heights = cfg.heights_m or default_heights(cfg, camera, aim, subject_radius)
    rng = np.random.default_rng([seed, 4])
    az0 = rng.uniform(0, 2 * np.pi) if start_azimuth is None else start_azimuth
    views = []
    n = cfg.views_per_circle
    for c, (tilt_deg, h) in enumerate(zip(cfg.tilts_deg, heights, strict=True)):
        tilt = np.radians(tilt_deg)
        radius = max(h - aim[2], 0.05) / np.tan(tilt)
        t0 = c * (cfg.circle_duration_s + cfg.transition_s)
        for j in range(n):
            az = az0 + 2 * np.pi * j / n
            eye = np.array([aim[0] + radius * np.cos(az), aim[1] + radius * np.sin(az), h])
            pose = _jitter(_aimed(eye, aim), eye, aim, cfg, rng)
            views.append(CaptureView(f"c{c + 1}_{j:02d}.png", pose, t0 + j * cfg.circle_duration_s / n,
                                     c + 1, float(tilt), j))
    return views


def novel_views(cfg: FlightConfig, camera: Camera, aim: np.ndarray, subject_radius: float, seed: int,
                start_azimuth: float | None = None) -> list[CaptureView]:
    """Held-out canonical views ``novel_{k:02d}.png``: rings at ``novel_tilts_deg`` between the
    flight's heights, at azimuths half-way between the flight's waypoints and shifted per ring."""
    if cfg.novel_views == 0:
        return []
    aim = np.asarray(aim, dtype=np.float64)
    heights = cfg.heights_m or default_heights(cfg, camera, aim, subject_radius)
    h = float(np.mean(heights))
    rng = np.random.default_rng([seed, 4])
    az0 = rng.uniform(0, 2 * np.pi) if start_azimuth is None else start_azimuth
    rings = cfg.novel_tilts_deg
    per = [cfg.novel_views // len(rings) + (1 if r < cfg.novel_views % len(rings) else 0) for r in range(len(rings))]
    out = []
    for r, (tilt_deg, m) in enumerate(zip(rings, per, strict=True)):
        tilt = np.radians(tilt_deg)
        radius = max(h - aim[2], 0.05) / np.tan(tilt)
        for j in range(m):
            az = az0 + np.pi / cfg.views_per_circle + 2 * np.pi * (j + 0.5 * r) / max(m, 1)
            eye = np.array([aim[0] + radius * np.cos(az), aim[1] + radius * np.sin(az), h])
            out.append(CaptureView(f"novel_{len(out):02d}.png", _aimed(eye, aim), None, 0, float(tilt), j))
    return out
