"""Procedural plants of the five crops of the paper's Table I, fixed by (crop, growth, seed).

A plant is static stem geometry plus a list of ``Leaf`` units, each the part that moves as
one piece in wind: a corn leaf; a sugar-beet leaf with its petiole; a bean or soy-bean
trifoliate leaf (petiole + three leaflets) or a bean's unifoliate primary leaf. Each unit is
stored in its own frame at its attachment: x points outward (horizontal), z up, y = z x x;
``posed_vertices`` rotates and bends the units about their attachments (see ``wind``).

- corn: a stalk with long strap leaves alternating (about 180 degrees) up the stalk.
- sugar beet: a rosette of broad, crinkled leaves on petioles from a crown at the ground.
- bean: a short stem, two opposite heart-shaped primary leaves, then alternate trifoliates.
- soy bean (green / yellow): a taller stem with more, narrower trifoliate leaves; yellow soy
  beans are senescent (yellow-brown colour, drooping leaflets, some leaves already shed).

``growth`` in [0, 1] scales the number and size of leaves and the stem height.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plantbench.synth import textures
from plantbench.synth.meshes import MeshPart, blade, merge, rot_x, rot_y, rot_z, tube, vertex_normals

GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))
MOTION_ANGLES = ("pitch", "yaw", "twist", "bend")


@dataclass
class Leaf:
    """One moving unit. ``mesh`` is in the unit frame; ``frame`` columns are its axes in world."""

    index: int
    kind: str  # "strap" | "rosette" | "trifoliate" | "unifoliate"
    origin: np.ndarray  # (3,) attachment point, world, metres
    frame: np.ndarray  # (3, 3) columns: local x (outward), y, z (up) in world coordinates
    length: float  # reach along local x, metres (bending scale)
    mesh: MeshPart  # unit-frame vertices, faces, atlas uv
    rest: np.ndarray = field(init=False)  # (N, 3) world vertices at rest

    def __post_init__(self) -> None:
        self.rest = self.origin + self.mesh.vertices @ self.frame.T

    @property
    def centre(self) -> np.ndarray:
        """Mean rest vertex (world): where the wind acting on the unit is sampled."""
        return self.rest.mean(axis=0)

    def posed(self, pitch: float, yaw: float, twist: float, bend: float) -> np.ndarray:
        """World vertices (N, 3) of the unit posed by ``pose_unit``; all zero returns ``rest`` itself."""
        if pitch == 0.0 and yaw == 0.0 and twist == 0.0 and bend == 0.0:
            return self.rest
        return pose_unit(self.mesh.vertices, self.origin, self.frame, self.length, (pitch, yaw, twist, bend))


def pose_unit(local: np.ndarray, origin: np.ndarray, frame: np.ndarray, length: float, angles) -> np.ndarray:
    """Bend and rotate a leaf unit about its attachment -> world vertices (N, 3).

    ``local`` (N, 3): vertices in the unit frame (x outward, z up); ``angles`` = (pitch, yaw,
    twist, bend) in radians. First the unit bends about its y axis with constant curvature
    over x > 0, turning by ``bend`` at x = ``length`` (+ curls the tip down); then it rotates
    by twist (about x), pitch (about y, + lowers the tip) and yaw (about z), in that order.
    """
    pitch, yaw, twist, bend = (float(a) for a in angles)
    x, y, z = local[:, 0], local[:, 1], local[:, 2]
    k = -bend / length  # curvature; the centre of curvature is at (0, 0, 1/k)
    th = k * np.maximum(x, 0.0)
    small = np.abs(th) < 1e-6
    safe = np.where(small, 1.0, th)
    sinc = np.where(small, 1.0 - th * th / 6.0, np.sin(th) / safe)
    cosc = np.where(small, th / 2.0, (1.0 - np.cos(th)) / safe)
    xb = np.where(x > 0, x * sinc - z * np.sin(th), x)
    zb = np.where(x > 0, z * np.cos(th) + x * cosc, z)
    bent = np.stack([xb, y, zb], 1)
    R = rot_z(yaw) @ rot_y(pitch) @ rot_x(twist)
    return origin + bent @ (frame @ R).T


@dataclass
class Plant:
    """A procedural plant: static parts (world) plus leaves, and its texture atlas."""

    crop: str
    growth: float
    stem: MeshPart  # static, world coordinates
    leaves: list[Leaf]
    atlas: np.ndarray  # (T, T, 3) uint8 sRGB

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) faces of the whole plant mesh: the stem first, then the leaves in order."""
        return merge([self.stem, *[lf.mesh for lf in self.leaves]]).faces

    @property
    def uv(self) -> np.ndarray:
        return np.concatenate([self.stem.uv, *[lf.mesh.uv for lf in self.leaves]])

    def vertex_leaf(self) -> np.ndarray:
        """(N,) leaf index of each plant vertex; -1 for the static stem."""
        return np.concatenate([np.full(len(self.stem.vertices), -1)] +
                              [np.full(len(lf.mesh.vertices), lf.index) for lf in self.leaves])

    def rest_vertices(self) -> np.ndarray:
        return np.concatenate([self.stem.vertices, *[lf.rest for lf in self.leaves]])

    def posed_vertices(self, angles: np.ndarray) -> np.ndarray:
        """(N, 3) world vertices with leaf ``l`` posed by ``angles[l]`` = (pitch, yaw, twist, bend)."""
        angles = np.asarray(angles, dtype=np.float64).reshape(len(self.leaves), 4)
        return np.concatenate([self.stem.vertices] +
                              [lf.posed(*map(float, a)) for lf, a in zip(self.leaves, angles, strict=True)])

    def normals(self, vertices: np.ndarray) -> np.ndarray:
        return vertex_normals(vertices, self.faces)

    def extent(self) -> tuple[float, float]:
        """(horizontal radius, top height) of the rest plant, metres."""
        v = self.rest_vertices()
        return float(np.linalg.norm(v[:, :2], axis=1).max()), float(v[:, 2].max())

    def aim_point(self) -> np.ndarray:
        """The plant centre the cameras look at: on the axis at half the plant's height."""
        return np.array([0.0, 0.0, 0.5 * self.extent()[1]])


def _frame(azimuth: float) -> np.ndarray:
    """Unit frame columns (x outward at ``azimuth``, y, z up)."""
    return rot_z(azimuth)


def _shape(base_exp: float, tip_exp: float):
    """Half-width profile ``u**a (1-u)**b`` scaled to a maximum of 1."""
    u = np.linspace(0, 1, 257)
    peak = (u ** base_exp * (1 - u) ** tip_exp).max()
    return lambda x: np.clip(x, 0, 1) ** base_exp * np.clip(1 - x, 0, 1) ** tip_exp / peak


def _detail(n: int, detail: float) -> int:
    return max(3, int(round(n * detail)))


class _Builder:
    def __init__(self, crop: str, growth: float, rng: np.random.Generator, atlas_px: int, detail: float):
        self.crop, self.g, self.rng, self.px, self.detail = crop, growth, rng, atlas_px, detail
        self.leaves: list[Leaf] = []
        self.stem_parts: list[MeshPart] = []

    def tile_uv(self, part: MeshPart, tile: int) -> MeshPart:
        return part.with_uv(textures.atlas_uv(part.uv, tile, self.px))

    def leaf_tile(self) -> int:
        return int(len(self.leaves) % textures.STEM_TILE)

    def add_leaf(self, kind: str, origin, azimuth: float, parts: list[MeshPart]) -> None:
        mesh = merge(parts)
        length = float(max(mesh.vertices[:, 0].max(), 1e-3))
        self.leaves.append(Leaf(len(self.leaves), kind, np.asarray(origin, float), _frame(azimuth), length, mesh))

    def add_stem(self, part: MeshPart) -> None:
        self.stem_parts.append(self.tile_uv(part, textures.STEM_TILE))

    def above_ground(self, make, origin_z: float, droop: float, tries: int = 12):
        """``make(droop)`` with the droop reduced until the part stays 5 mm above the ground."""
        for _ in range(tries):
            parts = make(droop)
            zmin = min(p.vertices[:, 2].min() for p in parts) + origin_z
            if zmin >= 0.005:
                return parts
            droop *= 0.8
        return make(0.0)


def _corn(b: _Builder) -> None:
    g, rng, d = b.g, b.rng, b.detail
    height = 0.12 + 0.55 * g
    n = 4 + int(round(6 * g))
    lean = rng.normal(0, 0.02, 2)
    zs = np.linspace(0, height, 12)
    axis = np.stack([lean[0] * (zs / height) ** 2, lean[1] * (zs / height) ** 2, zs], 1)
    r_stalk = 0.006 + 0.008 * g
    b.add_stem(tube(axis, np.linspace(r_stalk, 0.5 * r_stalk, 12), sides=_detail(7, d)))
    az0 = rng.uniform(0, 2 * np.pi)
    lmax = 0.25 + 0.45 * g
    w_shape = _shape(0.25, 0.75)
    for i in range(n):
        f = (i + 1) / (n + 1)
        z = height * (0.06 + 0.9 * i / max(n - 1, 1))
        az = az0 + i * np.pi + rng.normal(0, 0.25)
        length = lmax * (0.45 + 0.55 * np.sin(np.pi * min(1.0, 0.25 + f))) * rng.uniform(0.9, 1.1)
        halfw = (0.018 + 0.016 * g) * rng.uniform(0.85, 1.15)
        elev = np.radians(rng.uniform(45, 60) + 20 * f)
        tile = b.leaf_tile()
        k = float(np.interp(z / height, axis[:, 2] / height, np.arange(12)))
        centre = axis[int(round(k))]

        def make(droop, length=length, halfw=halfw, elev=elev):
            return [blade(length, lambda u, halfw=halfw: halfw * w_shape(0.1 + 0.9 * u), _detail(22, d),
                          _detail(5, d), elev, droop, fold=0.25, wave=0.15, wave_freq=rng.uniform(4, 7),
                          wave_phase=rng.uniform(0, 6.3), side_curve=rng.normal(0, 0.03) * length)]

        droop = np.radians(rng.uniform(100, 140) - 50 * f)
        parts = b.above_ground(make, z, droop)
        parts = [p.transformed(np.eye(3), [r_stalk, 0.0, 0.0]) for p in parts]
        b.add_leaf("strap", [centre[0], centre[1], z], az, [b.tile_uv(p, tile) for p in parts])


def _sugar_beet(b: _Builder) -> None:
    g, rng, d = b.g, b.rng, b.detail
    n = 8 + int(round(10 * g))
    crown_z = 0.02
    b.add_stem(tube(np.array([[0, 0, -0.01], [0, 0, crown_z]]), 0.02 + 0.015 * g, sides=_detail(9, d)))
    az0 = rng.uniform(0, 2 * np.pi)
    shape = _shape(0.4, 0.7)
    for i in range(n):
        age = 1.0 - i / max(n - 1, 1)  # outer leaves (first) are the oldest
        az = az0 + i * GOLDEN_ANGLE + rng.normal(0, 0.08)
        scale = (0.45 + 0.55 * age ** 0.7) * rng.uniform(0.85, 1.15)
        pet = (0.05 + 0.12 * g) * scale
        lam = (0.08 + 0.16 * g) * scale
        halfw = lam * rng.uniform(0.30, 0.38)
        elev = np.radians(75 - 50 * age + rng.normal(0, 6))
        tile = b.leaf_tile()

        def make(droop, pet=pet, lam=lam, halfw=halfw, elev=elev, tile=tile):
            pts = np.stack([np.linspace(0, pet, 6) * np.cos(elev), np.zeros(6),
                            np.linspace(0, pet, 6) * np.sin(elev)], 1)
            pts[:, 2] -= 0.15 * droop * pet * np.linspace(0, 1, 6) ** 2
            stalk = b.tile_uv(tube(pts, np.linspace(0.005, 0.0035, 6), sides=5), textures.STEM_TILE)
            e2 = elev - 0.35 * droop
            lamina = blade(lam, lambda u: halfw * shape(u), _detail(12, d), _detail(9, d), e2, droop,
                           fold=0.2, wave=0.25, wave_freq=rng.uniform(2, 4), wave_phase=rng.uniform(0, 6.3),
                           side_curve=rng.normal(0, 0.05) * lam)
            lamina = lamina.transformed(np.eye(3), pts[-1])
            return [stalk, b.tile_uv(lamina, tile)]

        droop = np.radians(rng.uniform(30, 60) * (0.4 + age))
        b.add_leaf("rosette", [0.008 * np.cos(az), 0.008 * np.sin(az), crown_z], az,
                   b.above_ground(make, crown_z, droop))


def _leaflet(b: _Builder, length: float, halfw: float, shape, elev: float, droop: float, yaw: float,
             base: np.ndarray, tile: int) -> MeshPart:
    d = b.detail
    part = blade(length, lambda u: halfw * shape(u), _detail(9, d), _detail(7, d), elev, droop, fold=0.15,
                 wave=0.08, wave_freq=2.0, wave_phase=b.rng.uniform(0, 6.3),
                 side_curve=b.rng.normal(0, 0.04) * length)
    return b.tile_uv(part.transformed(rot_z(yaw), base), tile)


def _trifoliate(b: _Builder, petiole: float, leaflet: float, width: float, shape, elev: float,
                droop: float) -> list[MeshPart]:
    rng = b.rng
    tile = b.leaf_tile()
    pts, ang = _arc(petiole, 6, elev, 0.4 * droop)
    stalk = b.tile_uv(tube(pts, np.linspace(0.0025, 0.0018, 6), sides=5), textures.STEM_TILE)
    end, a_end = pts[-1], ang[-1]
    tip_dir = np.array([np.cos(a_end), 0.0, np.sin(a_end)])
    term_base = end + 0.18 * leaflet * tip_dir
    mid = tube(np.stack([end, term_base]), 0.0015, sides=4)
    parts = [stalk, b.tile_uv(mid, textures.STEM_TILE),
             _leaflet(b, leaflet, width * leaflet, shape, a_end - 0.2, droop, rng.normal(0, 0.08), term_base, tile)]
    for side in (-1.0, 1.0):
        yaw = side * np.radians(rng.uniform(60, 85))
        parts.append(_leaflet(b, 0.85 * leaflet * rng.uniform(0.9, 1.05), width * leaflet, shape,
                              a_end - 0.45, droop, yaw, end + 0.01 * tip_dir, tile))
    return parts


def _arc(length: float, n: int, elev: float, droop: float) -> tuple[np.ndarray, np.ndarray]:
    from plantbench.synth.meshes import midrib

    return midrib(length, n, elev, droop, droop_power=1.0)


def _legume(b: _Builder, soy: bool, senescent: bool) -> None:
    g, rng, d = b.g, b.rng, b.detail
    height = (0.12 + 0.40 * g) if soy else (0.10 + 0.25 * g)
    n = (3 + int(round(6 * g))) if soy else (2 + int(round(4 * g)))
    lean = rng.normal(0, 0.03, 2)
    zs = np.linspace(0, height, 10)
    axis = np.stack([lean[0] * (zs / height) ** 1.5, lean[1] * (zs / height) ** 1.5, zs], 1)
    b.add_stem(tube(axis, np.linspace(0.0045, 0.0025, 10), sides=_detail(6, d)))
    az0 = rng.uniform(0, 2 * np.pi)
    shape = _shape(0.55, 0.9) if soy else _shape(0.45, 1.15)
    width = 0.27 if soy else 0.36
    leaflet0 = (0.05 + 0.06 * g) if soy else (0.06 + 0.06 * g)
    petiole0 = (0.06 + 0.09 * g) if soy else (0.06 + 0.08 * g)
    droop_extra = np.radians(35) if senescent else 0.0

    def at(z):
        return np.array([np.interp(z, zs, axis[:, 0]), np.interp(z, zs, axis[:, 1]), z])

    if not soy:  # two opposite unifoliate primary leaves at the first node
        z1 = 0.3 * height
        heart = _shape(0.3, 1.0)
        for k in range(2):
            az = az0 + k * np.pi + rng.normal(0, 0.1)
            lam = (0.04 + 0.04 * g) * rng.uniform(0.9, 1.1)
            tile = b.leaf_tile()

            def make(droop, lam=lam, tile=tile):
                pts, ang = _arc(0.025 + 0.02 * g, 4, np.radians(35), 0.3 * droop)
                stalk = b.tile_uv(tube(pts, 0.0018, sides=4), textures.STEM_TILE)
                return [stalk, _leaflet(b, lam, 0.42 * lam, heart, ang[-1] - 0.2, droop, 0.0, pts[-1], tile)]

            b.add_leaf("unifoliate", at(z1), az, b.above_ground(make, z1, np.radians(40)))
        az0 += np.pi / 2
    for i in range(n):
        f = i / max(n - 1, 1)
        z = height * ((0.45 + 0.55 * f) if not soy else (0.25 + 0.75 * f))
        az = az0 + i * (np.pi + rng.normal(0, 0.35)) + (i // 2) * 0.6
        scale = (0.8 + 0.35 * np.sin(np.pi * (0.3 + 0.7 * f))) * rng.uniform(0.88, 1.12)
        if senescent and i < n // 3 and rng.random() < 0.5:
            continue  # lower leaves already shed
        elev = np.radians(rng.uniform(30, 50) + 20 * f)

        def make(droop, scale=scale, elev=elev):
            return _trifoliate(b, petiole0 * scale, leaflet0 * scale, width, shape, elev, droop)

        droop = np.radians(rng.uniform(25, 45)) + droop_extra
        b.add_leaf("trifoliate", at(z), az, b.above_ground(make, z, droop))


def make_plant(crop: str, growth: float, seed: int, atlas_px: int = 1024, detail: float = 1.0) -> Plant:
    """The procedural plant of ``crop`` at ``growth`` (0..1); the same arguments give the same plant."""
    if crop not in textures.LOOKS:
        raise ValueError(f"unknown crop {crop!r}")
    geo_rng = np.random.default_rng([seed, 1])
    tex_rng = np.random.default_rng([seed, 2])
    b = _Builder(crop, float(growth), geo_rng, atlas_px, detail)
    if crop == "corn":
        _corn(b)
    elif crop == "sugar_beet":
        _sugar_beet(b)
    else:
        _legume(b, soy=crop.startswith("soybean"), senescent=crop == "soybean_yellow")
    atlas = textures.leaf_atlas(crop, atlas_px, tex_rng)
    return Plant(crop, float(growth), merge(b.stem_parts), b.leaves, atlas)
