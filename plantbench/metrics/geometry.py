"""Geometry metrics against a canonical mesh: Chamfer distance and F-score (metres).

Meshes are sampled uniformly by area (open3d, seeded); distances are nearest-neighbour
distances between the two point sets (open3d KD-tree).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from plantbench.errors import UserError


@dataclass(frozen=True)
class GeometryScore:
    """accuracy: mean distance pred -> canonical (m); completeness: canonical -> pred (m);
    chamfer: their mean (m); precision/recall/fscore at ``threshold`` (m), in [0, 1]."""

    chamfer: float
    accuracy: float
    completeness: float
    precision: float
    recall: float
    fscore: float
    threshold: float
    n_pred: int
    n_gt: int

    def to_dict(self) -> dict:
        return asdict(self)


def as_points(geometry, n_points: int = 100_000, seed: int = 0) -> np.ndarray:
    """(N, 3) float64 points from an (N, 3) array, an open3d PointCloud or TriangleMesh, or a
    .ply/.obj/.off/.stl/.pcd/.xyz file (meshes sampled uniformly, ``n_points`` samples)."""
    import open3d as o3d

    if isinstance(geometry, (str, Path)):
        path = Path(geometry)
        if not path.is_file():
            raise UserError("geometry file not found", path=path, fix="pass an existing mesh or point cloud")
        mesh = o3d.io.read_triangle_mesh(str(path)) if path.suffix.lower() in (".ply", ".obj", ".off", ".stl",
                                                                                ".gltf", ".glb") else None
        if mesh is not None and len(mesh.triangles) > 0:
            geometry = mesh
        else:
            geometry = o3d.io.read_point_cloud(str(path))
            if len(geometry.points) == 0:
                raise UserError("file holds no triangles and no points", path=path,
                                fix="export the mesh or point cloud again")
    if isinstance(geometry, o3d.geometry.TriangleMesh):
        if len(geometry.triangles) == 0:
            return np.asarray(geometry.vertices, dtype=np.float64)
        o3d.utility.random.seed(seed)
        geometry = geometry.sample_points_uniformly(number_of_points=n_points)
    if isinstance(geometry, o3d.geometry.PointCloud):
        return np.asarray(geometry.points, dtype=np.float64)
    pts = np.asarray(geometry, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {pts.shape}")
    return pts


def nearest_distances(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(N,) distance in metres from each point of ``src`` to its nearest point of ``dst``."""
    import open3d as o3d

    def cloud(p):
        return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(p, dtype=np.float64)))

    return np.asarray(cloud(src).compute_point_cloud_distance(cloud(dst)), dtype=np.float64)


def geometry_score(pred, canonical, *, threshold: float = 0.005, n_points: int = 100_000,
                   seed: int = 0) -> GeometryScore:
    """Chamfer distance (mean of both directions' mean nearest distances) and F-score at
    ``threshold`` metres between ``pred`` and ``canonical`` (points, meshes or files)."""
    p = as_points(pred, n_points, seed)
    g = as_points(canonical, n_points, seed + 1)
    if len(p) == 0 or len(g) == 0:
        raise ValueError("both geometries need at least one point")
    d_pg = nearest_distances(p, g)
    d_gp = nearest_distances(g, p)
    precision = float((d_pg < threshold).mean())
    recall = float((d_gp < threshold).mean())
    fscore = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    acc, comp = float(d_pg.mean()), float(d_gp.mean())
    return GeometryScore(chamfer=0.5 * (acc + comp), accuracy=acc, completeness=comp, precision=precision,
                         recall=recall, fscore=fscore, threshold=threshold, n_pred=len(p), n_gt=len(g))
