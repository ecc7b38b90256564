"""Triangle-mesh primitives in numpy: leaf blades, tubes, quads; normals; merging.

All coordinates are metres. A ``MeshPart`` holds vertices (N, 3) float64, faces (F, 3) int64
and texture coordinates uv (N, 2) float64 in the unit square of one atlas tile or texture.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class MeshPart:
    vertices: np.ndarray  # (N, 3) float64, metres
    faces: np.ndarray  # (F, 3) int64
    uv: np.ndarray  # (N, 2) float64

    def transformed(self, R: np.ndarray, t: np.ndarray) -> MeshPart:
        """The part moved by ``x -> R @ x + t``."""
        return MeshPart(self.vertices @ np.asarray(R).T + t, self.faces, self.uv)

    def with_uv(self, uv: np.ndarray) -> MeshPart:
        return MeshPart(self.vertices, self.faces, uv)


def merge(parts: list[MeshPart]) -> MeshPart:
    """One mesh from several (face indices offset)."""
    if not parts:
        return MeshPart(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 2)))
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return MeshPart(np.concatenate([p.vertices for p in parts]),
                    np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)]),
                    np.concatenate([p.uv for p in parts]))


def grid_faces(n_u: int, n_v: int) -> np.ndarray:
    """Faces of a regular (n_u x n_v) vertex grid indexed ``i * n_v + j`` -> (2 (n_u-1)(n_v-1), 3)."""
    i, j = np.meshgrid(np.arange(n_u - 1), np.arange(n_v - 1), indexing="ij")
    a = (i * n_v + j).ravel()
    b, c, d = a + n_v, a + 1, a + n_v + 1
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int64)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (N, 3); isolated vertices get +z."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(v)
    for k in range(3):
        for axis in range(3):
            n[:, axis] += np.bincount(faces[:, k], weights=fn[:, axis], minlength=len(v))
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    up = np.array([0.0, 0.0, 1.0])
    return np.where(norm > 1e-20, n / np.maximum(norm, 1e-30), up)


def midrib(length: float, n_u: int, elevation: float, droop: float, droop_power: float = 1.5
           ) -> tuple[np.ndarray, np.ndarray]:
    """A planar curve in the local x-z plane: points (n_u, 3) and angles (n_u,) above horizontal.

    The direction starts at ``elevation`` (rad) and turns down by ``droop`` (rad) at the tip,
    as ``elevation - droop * u ** droop_power`` for ``u`` in [0, 1] along the arc.
    """
    u = np.linspace(0.0, 1.0, n_u)
    ang = elevation - droop * u ** droop_power
    ds = length / (n_u - 1)
    step = np.stack([np.cos(ang), np.zeros(n_u), np.sin(ang)], 1)
    pts = np.zeros((n_u, 3))
    pts[1:] = np.cumsum(0.5 * (step[1:] + step[:-1]) * ds, axis=0)
    return pts, ang


def blade(length: float, half_width: Callable[[np.ndarray], np.ndarray], n_u: int, n_v: int,
          elevation: float, droop: float, fold: float = 0.0, wave: float = 0.0,
          wave_freq: float = 3.0, wave_phase: float = 0.0, side_curve: float = 0.0) -> MeshPart:
    """A leaf blade along a drooping midrib from the origin, in its frame (x out, z up).

    ``half_width(u)`` gives the half width (metres) at arc fraction ``u``; ``fold`` raises the
    margins by ``fold * |v| * w`` (V-shaped cross-section), ``wave`` ripples the margins,
    ``side_curve`` bends the midrib sideways (metres at the tip). uv: (u along, across in [0, 1]).
    """
    n_v = n_v + (n_v + 1) % 2  # odd: a vertex row on the midrib
    pts, ang = midrib(length, n_u, elevation, droop)
    u = np.linspace(0.0, 1.0, n_u)
    v = np.linspace(-1.0, 1.0, n_v)
    w = np.maximum(half_width(u), 1e-3 * length)  # no zero-area triangles at the tip
    normal = np.stack([-np.sin(ang), np.zeros(n_u), np.cos(ang)], 1)
    U, V = np.meshgrid(np.arange(n_u), v, indexing="ij")
    wu = w[U]
    lift = fold * np.abs(V) * wu + wave * wu * V ** 2 * np.sin(2 * np.pi * wave_freq * u[U] + wave_phase)
    verts = pts[U] + normal[U] * lift[..., None]
    verts[..., 1] += V * wu + side_curve * u[U] ** 2
    uv = np.stack([u[U], 0.5 * (V + 1.0)], -1)
    return MeshPart(verts.reshape(-1, 3), grid_faces(n_u, n_v), uv.reshape(-1, 2))


def tube(points: np.ndarray, radius: np.ndarray | float, sides: int = 6) -> MeshPart:
    """An open tube along a polyline (n, 3) with per-point radius; uv = (along, around)."""
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    tang = np.gradient(p, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    ref = np.where(np.abs(tang[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    a = np.cross(tang, ref)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(tang, a)
    phi = np.linspace(0.0, 2 * np.pi, sides + 1)  # seam vertex duplicated for uv
    ring = np.cos(phi)[None, :, None] * a[:, None] + np.sin(phi)[None, :, None] * b[:, None]
    verts = p[:, None] + r[:, None, None] * ring
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    s = s / max(s[-1], 1e-9)
    uv = np.stack(np.broadcast_arrays(s[:, None], (phi / (2 * np.pi))[None, :]), -1)
    return MeshPart(verts.reshape(-1, 3), grid_faces(n, sides + 1), uv.reshape(-1, 2))


def quad(corners: np.ndarray, uv: np.ndarray) -> MeshPart:
    """Two triangles over four corners (4, 3) given counter-clockwise, with their uv (4, 2)."""
    return MeshPart(np.asarray(corners, dtype=np.float64), np.array([[0, 1, 2], [0, 2, 3]], np.int64),
                    np.asarray(uv, dtype=np.float64))


def annulus(radius: float, width: float, z: float, segments: int = 64) -> MeshPart:
    """A flat ring in the plane ``z`` (for the ring marker board)."""
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)
    rr = np.array([radius - width / 2, radius + width / 2])
    R, P = np.meshgrid(phi, rr, indexing="ij")
    verts = np.stack([P * np.cos(R), P * np.sin(R), np.full_like(R, z)], -1).reshape(-1, 3)
    uv = np.stack([R / (2 * np.pi), (P - rr[0]) / width], -1).reshape(-1, 2)
    return MeshPart(verts, grid_faces(segments + 1, 2), uv)


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
