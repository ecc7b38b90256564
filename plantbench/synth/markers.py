"""Four ArUco markers (cv2.aruco DICT_4X4_50, ids 0-3) on the ground around the plant.

Two layouts as in the paper (Sec. III-A): ``ring`` - smaller markers fixed on a ring of known
layout, centred on the plant, at 45/135/225/315 degrees, each marker's top edge facing
outward; ``separate`` - larger loose markers at roughly those places (position, distance and
turn drawn from the seed, as if placed by hand and measured).

A marker of side ``size_m`` (the black square) is printed on a white plate one cell wider on
every side (8 x 8 cells). Marker frame: origin at the centre, z up (towards the sky), x to the
right and y to the top of the marker image, so the corners in OpenCV's detection order are
``(-L/2, L/2), (L/2, L/2), (L/2, -L/2), (-L/2, -L/2)`` - the object points of SOLVEPNP_IPPE_SQUARE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plantbench.synth.meshes import MeshPart, annulus, merge, quad, rot_z

DICTIONARY = "DICT_4X4_50"
CELLS = 6  # 4 x 4 data bits plus a one-cell black border
PLATE_CELLS = 8  # plus a one-cell white margin
PX_PER_CELL = 16
DEFAULTS = {"ring": (0.10, 0.36), "separate": (0.16, 0.42)}  # (size_m, radius_m)
MARKER_Z = 0.003  # plates lie 3 mm above the soil
RING_WIDTH = 0.04


@dataclass(frozen=True)
class Marker:
    """One marker: id, world pose of its frame (centre, rotation columns x, y, z), side in metres."""

    id: int
    centre: np.ndarray  # (3,)
    rotation: np.ndarray  # (3, 3)
    size: float

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) world corners in OpenCV order: top-left, top-right, bottom-right, bottom-left."""
        h = self.size / 2
        obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        return self.centre + obj @ self.rotation.T

    def to_dict(self) -> dict:
        return {"id": self.id, "size_m": self.size, "centre": self.centre.tolist(),
                "rotation": self.rotation.tolist(), "corners": self.corners.tolist()}


@dataclass
class MarkerBoard:
    layout: str
    markers: list[Marker]
    mesh: MeshPart  # world coordinates, uv into ``texture``
    texture: np.ndarray  # (H, W, 3) uint8: the marker images side by side, then a ring tile

    def covers(self, xy: np.ndarray, margin: float = 0.005) -> np.ndarray:
        """(N,) bool: ground points (N, 2) lying under a marker plate or the ring."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        out = np.zeros(len(xy), bool)
        for m in self.markers:
            local = (xy - m.centre[:2]) @ m.rotation[:2, :2]
            half = m.size * PLATE_CELLS / CELLS / 2 + margin
            out |= (np.abs(local) <= half).all(axis=1)
        if self.layout == "ring":
            radius = float(np.linalg.norm(self.markers[0].centre[:2]))
            out |= np.abs(np.linalg.norm(xy, axis=1) - radius) <= RING_WIDTH / 2 + margin
        return out

    def to_dict(self) -> dict:
        return {"layout": self.layout, "dictionary": DICTIONARY,
                "object_points": "(-L/2, L/2, 0), (L/2, L/2, 0), (L/2, -L/2, 0), (-L/2, -L/2, 0)",
                "markers": [m.to_dict() for m in self.markers]}


def marker_image(marker_id: int) -> np.ndarray:
    """(8 * PX_PER_CELL)^2 uint8 grey: the ArUco marker with its white margin."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img = cv2.aruco.generateImageMarker(d, marker_id, CELLS * PX_PER_CELL, borderBits=1)
    m = PX_PER_CELL
    return np.pad(img, ((m, m), (m, m)), constant_values=255)


def make_board(layout: str, seed: int, size_m: float | None = None, radius_m: float | None = None,
               plant_radius: float = 0.0) -> MarkerBoard | None:
    """The marker board of ``layout`` (None for 'none'); sizes default to ``DEFAULTS``. Loose
    (``separate``) markers are put outside the plant: radius >= 1.1 plant_radius + size."""
    if layout == "none":
        return None
    size_default, radius_default = DEFAULTS[layout]
    size = float(size_m or size_default)
    radius = float(radius_m or radius_default)
    if layout == "separate" and radius_m is None:
        radius = max(radius, 1.1 * plant_radius + size)
    rng = np.random.default_rng([seed, 3])
    markers, parts = [], []
    plate = size * PLATE_CELLS / CELLS
    n_tiles = 5
    for k in range(4):
        az = np.pi / 4 + k * np.pi / 2
        r, turn = radius, 0.0
        if layout == "separate":
            az += rng.normal(0, np.radians(8))
            r *= rng.uniform(0.92, 1.1)
            turn = rng.normal(0, np.radians(20))
        centre = np.array([r * np.cos(az), r * np.sin(az), MARKER_Z])
        # marker y (image top) points outward, x along the tangent: R = rot_z(az - 90 deg)
        R = rot_z(az - np.pi / 2 + turn)
        markers.append(Marker(k, centre, R, size))
        h = plate / 2
        local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        uv = np.array([[k, 0.0], [k + 1, 0.0], [k + 1, 1.0], [k, 1.0]]) / [n_tiles, 1.0]
        # counter-clockwise seen from above: top-left, bottom-left, bottom-right, top-right
        order = [0, 3, 2, 1]
        parts.append(quad(centre + local[order] @ R.T, uv[order]))
    if layout == "ring":
        ring = annulus(radius, RING_WIDTH, MARKER_Z - 0.001)
        u0 = 4.0 / n_tiles + 0.25 / n_tiles
        ring.uv = np.stack([np.full(len(ring.uv), u0), np.full(len(ring.uv), 0.5)], 1)
        parts.append(ring)
    tiles = [np.repeat(marker_image(k)[..., None], 3, axis=2) for k in range(4)]
    p = tiles[0].shape[0]
    tiles.append(np.broadcast_to(np.array([205, 205, 200], np.uint8), (p, p, 3)))
    return MarkerBoard(layout, markers, merge(parts), np.concatenate(tiles, axis=1))


def detect(image: np.ndarray) -> tuple[list[int], list[np.ndarray]]:
    """Detect DICT_4X4_50 markers in (H, W, 3) float RGB or uint8 -> (ids, corners (4, 2) each)."""
    import cv2

    img = image if image.dtype == np.uint8 else np.clip(np.rint(image * 255), 0, 255).astype(np.uint8)
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)
    corners, ids, _ = det.detectMarkers(grey)
    if ids is None:
        return [], []
    return [int(i) for i in ids.ravel()], [c.reshape(4, 2) for c in corners]
