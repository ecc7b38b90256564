"""3DGS point clouds in graphdeco's PLY layout (numpy only).

One ``vertex`` element, float32 properties in this order: ``x y z nx ny nz f_dc_0..2
f_rest_0..(3K-4) opacity scale_0..2 rot_0..3`` with K = (degree + 1)^2 SH coefficients per
channel (62 properties at degree 3). Values are pre-activation: logit opacity, log scale, raw
wxyz quaternion. ``f_rest`` is channel-major: all rest coefficients of red, then green, then
blue. graphdeco saves it at ``point_cloud/iteration_N/point_cloud.ply``.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plantbench.errors import UserError

_PLY_TYPES = {"float": "f4", "float32": "f4", "double": "f8", "float64": "f8", "uchar": "u1",
              "uint8": "u1", "char": "i1", "int8": "i1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4"}
_REST_DEGREE = {0: 0, 9: 1, 24: 2, 45: 3}
_ITER = re.compile(r"^iteration_(\d+)$")


@dataclass
class GaussianCloud:
    """Gaussians as numpy arrays, pre-activation (graphdeco's storage).

    means (N, 3) metres; sh_dc (N, 3); sh_rest (N, K-1, 3) coefficient-major like the
    renderer's ``sh`` tensor (the PLY stores it transposed, channel-major); opacity_logit (N,);
    log_scales (N, 3); quats (N, 4) wxyz, not necessarily normalised.
    """

    means: np.ndarray
    sh_dc: np.ndarray
    sh_rest: np.ndarray
    opacity_logit: np.ndarray
    log_scales: np.ndarray
    quats: np.ndarray

    def __len__(self) -> int:
        return len(self.means)

    @property
    def sh_degree(self) -> int:
        return int(round(np.sqrt(self.sh_rest.shape[1] + 1))) - 1


def property_names(sh_degree: int) -> list[str]:
    """graphdeco's property names for a given SH degree (62 at degree 3)."""
    n_rest = 3 * ((sh_degree + 1) ** 2 - 1)
    return (["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
            + [f"f_rest_{i}" for i in range(n_rest)]
            + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"])


def write_ply(path: str | Path, cloud: GaussianCloud) -> Path:
    """Write ``cloud`` as binary little-endian PLY in graphdeco's layout, atomically."""
    path = Path(path)
    n = len(cloud)
    rest = np.asarray(cloud.sh_rest, np.float32)
    names = property_names(cloud.sh_degree)
    cols = np.concatenate([
        np.asarray(cloud.means, np.float32), np.zeros((n, 3), np.float32),
        np.asarray(cloud.sh_dc, np.float32).reshape(n, 3),
        rest.transpose(0, 2, 1).reshape(n, -1),  # (N, 3, K-1): channel-major
        np.asarray(cloud.opacity_logit, np.float32).reshape(n, 1),
        np.asarray(cloud.log_scales, np.float32).reshape(n, 3),
        np.asarray(cloud.quats, np.float32).reshape(n, 4)], axis=1)
    assert cols.shape[1] == len(names)
    header = "ply\nformat binary_little_endian 1.0\n" + f"element vertex {n}\n" + "".join(
        f"property float {name}\n" for name in names) + "end_header\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(np.ascontiguousarray(cols, dtype="<f4").tobytes())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _bad(path: Path, problem: str) -> UserError:
    return UserError(problem, path=path, fix="give a point_cloud.ply written by 3DGS (graphdeco) or plantbench")


def read_ply(path: str | Path) -> GaussianCloud:
    """Read a graphdeco-layout PLY (any SH degree 0..3; properties found by name)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise _bad(path, f"cannot read PLY ({exc.strerror or exc})") from exc
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply") or end < 0:
        raise _bad(path, "not a PLY file (no 'ply' magic or no end_header)")
    lines = data[:end].decode("ascii", errors="replace").splitlines()
    fmt, elements = None, []  # elements: [name, count, [(prop, dtype)]]
    for line in lines[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            elements.append([tok[1], int(tok[2]), []])
        elif tok[0] == "property":
            if tok[1] == "list" or not elements:
                raise _bad(path, f"unsupported PLY property line {line!r}")
            if tok[1] not in _PLY_TYPES:
                raise _bad(path, f"unknown PLY property type {tok[1]!r}")
            elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        raise _bad(path, f"PLY format {fmt!r} is not supported (3DGS writes binary_little_endian)")
    if not elements or elements[0][0] != "vertex":
        raise _bad(path, "first PLY element is not 'vertex'")
    _, n, props = elements[0]
    order = "<" if fmt == "binary_little_endian" else ">"
    dtype = np.dtype([(name, order + t) for name, t in props])
    body = data[end + len(b"end_header\n"):]
    if len(body) < n * dtype.itemsize:
        raise _bad(path, f"truncated PLY: {n} vertices need {n * dtype.itemsize} bytes, found {len(body)}")
    v = np.frombuffer(body, dtype=dtype, count=n)
    have = set(dtype.names)
    needed = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
              "rot_0", "rot_1", "rot_2", "rot_3"]
    missing = [k for k in needed if k not in have]
    if missing:
        raise _bad(path, f"PLY lacks 3DGS properties {', '.join(missing)}")
    rest_names = sorted((k for k in have if k.startswith("f_rest_")), key=lambda k: int(k.split("_")[-1]))
    if len(rest_names) not in _REST_DEGREE:
        raise _bad(path, f"{len(rest_names)} f_rest properties; 3DGS has 0, 9, 24 or 45 (SH degree 0..3)")
    k1 = len(rest_names) // 3

    def stack(keys: list[str]) -> np.ndarray:
        return np.stack([v[k].astype(np.float32) for k in keys], axis=1) if keys else np.zeros((n, 0), np.float32)

    rest = stack(rest_names).reshape(n, 3, k1).transpose(0, 2, 1)
    return GaussianCloud(
        means=stack(["x", "y", "z"]), sh_dc=stack(["f_dc_0", "f_dc_1", "f_dc_2"]),
        sh_rest=np.ascontiguousarray(rest), opacity_logit=v["opacity"].astype(np.float32),
        log_scales=stack(["scale_0", "scale_1", "scale_2"]), quats=stack(["rot_0", "rot_1", "rot_2", "rot_3"]))


def ply_path(model_dir: str | Path, iteration: int) -> Path:
    """``model_dir/point_cloud/iteration_N/point_cloud.ply``, graphdeco's place."""
    return Path(model_dir) / "point_cloud" / f"iteration_{iteration}" / "point_cloud.ply"


def latest_ply(model_dir: str | Path) -> tuple[Path, int] | None:
    """The PLY of the highest iteration under ``model_dir/point_cloud`` and that iteration, or None."""
    root = Path(model_dir) / "point_cloud"
    best = None
    if root.is_dir():
        for d in root.iterdir():
            m = _ITER.match(d.name)
            if m and (d / "point_cloud.ply").is_file() and (best is None or int(m.group(1)) > best[1]):
                best = (d / "point_cloud.ply", int(m.group(1)))
    return best
