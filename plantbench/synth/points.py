"""Sparse points sampled from the scene's surfaces (rest pose) and their 2D observations.

Like a COLMAP model: each point carries a colour and is observed in the views where it is
visible. Visibility: the point projects inside the image, in front of the camera, and its
depth agrees with the rendered canonical z-depth at that pixel (within 3 mm + 0.5 % + the
pixel's footprint z / f, for sloped surfaces). The keypoints are the exact projections
(reprojection error 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plantbench.core.camera import Camera
from plantbench.core.geometry import Pose
from plantbench.synth.assets import LABEL_BACKGROUND, LABEL_MARKER, LABEL_PLANT, SOIL_TILE_M, SceneAssets
from plantbench.synth.meshes import MeshPart

PLANT_FRACTION, MARKER_FRACTION = 0.5, 0.05
DEPTH_TOL_M, DEPTH_TOL_REL = 0.003, 0.005


@dataclass(frozen=True)
class SurfacePoints:
    xyz: np.ndarray  # (N, 3) metres
    rgb: np.ndarray  # (N, 3) uint8
    label: np.ndarray  # (N,) uint8: LABEL_PLANT / LABEL_MARKER / LABEL_BACKGROUND (soil)
    leaf: np.ndarray  # (N,) int64 leaf index, -1 for stem, soil, markers


def _texel(texture: np.ndarray, uv: np.ndarray, wrap: bool) -> np.ndarray:
    h, w = texture.shape[:2]
    u, v = uv[:, 0], uv[:, 1]
    if wrap:
        u, v = u % 1.0, v % 1.0
    col = np.clip((u * w).astype(np.int64), 0, w - 1)
    row = np.clip((v * h).astype(np.int64), 0, h - 1)
    return texture[row, col]


def _sample_mesh(part: MeshPart, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n area-uniform samples -> (xyz (n, 3), uv (n, 2), triangle index (n,))."""
    tri = part.vertices[part.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    bary = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    xyz = np.einsum("nk,nkd->nd", bary, tri[f])
    uv = np.einsum("nk,nkd->nd", bary, part.uv[part.faces[f]])
    return xyz, uv, f


def sample_points(assets: SceneAssets, n: int, radius: float, seed: int) -> SurfacePoints:
    """``n`` points: half on the plant, 5 % on the markers, the rest on the open soil within ``radius``
    (uniform in distance from the plant axis, so the density falls off as 1/r)."""
    rng = np.random.default_rng([seed, 10])
    plant = assets.plant
    n_marker = int(round(MARKER_FRACTION * n)) if assets.board is not None else 0
    n_plant = int(round(PLANT_FRACTION * n))
    n_soil = n - n_plant - n_marker
    part = MeshPart(plant.rest_vertices(), plant.faces, plant.uv)
    xyz_p, uv_p, f = _sample_mesh(part, n_plant, rng)
    leaf_of_vertex = plant.vertex_leaf()
    xyz, rgb = [xyz_p], [_texel(plant.atlas, uv_p, wrap=False)]
    label, leaf = [np.full(n_plant, LABEL_PLANT, np.uint8)], [leaf_of_vertex[part.faces[f, 0]]]
    if n_marker:
        xyz_m, uv_m, _ = _sample_mesh(assets.board.mesh, n_marker, rng)
        xyz.append(xyz_m)
        rgb.append(_texel(assets.board.texture, uv_m, wrap=False))
        label.append(np.full(n_marker, LABEL_MARKER, np.uint8))
        leaf.append(np.full(n_marker, -1))
    xyz_s = np.zeros((0, 3))
    while len(xyz_s) < n_soil:  # uniform in radius (density ~ 1/r, as features thin out with distance),
        m = 2 * (n_soil - len(xyz_s)) + 16  # not under a marker plate
        r = radius * rng.random(m)
        phi = rng.uniform(0, 2 * np.pi, m)
        cand = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(m)], 1)
        if assets.board is not None:
            cand = cand[~assets.board.covers(cand[:, :2])]
        xyz_s = np.concatenate([xyz_s, cand])[:n_soil]
    xyz.append(xyz_s)
    rgb.append(_texel(assets.soil, xyz_s[:, :2] / SOIL_TILE_M, wrap=True))
    label.append(np.full(n_soil, LABEL_BACKGROUND, np.uint8))
    leaf.append(np.full(n_soil, -1))
    return SurfacePoints(np.concatenate(xyz), np.concatenate(rgb).astype(np.uint8),
                         np.concatenate(label), np.concatenate(leaf).astype(np.int64))


def observe(xyz: np.ndarray, camera: Camera, pose: Pose, depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Visible points in one view -> (indices (K,), pixel positions (K, 2)), COLMAP pixel convention.

    ``depth_mm`` (H, W) uint16: the view's rendered canonical z-depth in millimetres.
    """
    pc = pose.apply(xyz)
    front = pc[:, 2] > 0.02
    uv = np.full((len(xyz), 2), -1.0)
    uv[front] = camera.project(pc[front])
    col, row = np.floor(uv[:, 0]).astype(np.int64), np.floor(uv[:, 1]).astype(np.int64)
    inside = front & (col >= 0) & (row >= 0) & (col < camera.width) & (row < camera.height)
    idx = np.flatnonzero(inside)
    d = depth_mm[row[idx], col[idx]].astype(np.float64) / 1000.0
    z = pc[idx, 2]
    ok = (d > 0) & (np.abs(z - d) < DEPTH_TOL_M + DEPTH_TOL_REL * z + z / camera.fx)
    return idx[ok], uv[idx[ok]]
