"""Procedural textures (uint8 sRGB): leaf atlas tiles with veins and colour variation, soil.

A leaf tile is addressed by (u along the leaf from base to tip, v across it); columns follow
u and rows follow v, so the midrib is the middle row and veins adapt to every leaf outline.
Mitsuba reads uv (0, 0) as the first row and column of the array (checked in the tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ATLAS_GRID = 4  # atlas = 4 x 4 tiles; the last tile holds the stem colour
STEM_TILE = ATLAS_GRID * ATLAS_GRID - 1


@dataclass(frozen=True)
class LeafLook:
    """Colours (sRGB 0-255) and vein pattern of one crop's leaves."""

    base: tuple[int, int, int]
    vein: tuple[int, int, int]
    midrib: tuple[int, int, int]
    stem: tuple[int, int, int]
    veins: str  # "pinnate" | "parallel"
    vein_spacing: float  # along u (pinnate) or across v (parallel)
    mottle: float = 0.10  # low-frequency brightness variation
    crinkle: float = 0.0  # medium-frequency shading (sugar beet)
    senescent: bool = False  # yellow/brown patches (yellow soy bean)


LOOKS: dict[str, LeafLook] = {
    "bean": LeafLook((70, 128, 44), (112, 158, 74), (150, 185, 105), (96, 140, 58), "pinnate", 0.13),
    "corn": LeafLook((66, 118, 38), (104, 150, 66), (200, 208, 160), (112, 150, 70), "parallel", 0.11,
                     mottle=0.07),
    "soybean_green": LeafLook((74, 116, 50), (112, 148, 80), (140, 170, 102), (104, 132, 64), "pinnate", 0.16),
    "soybean_yellow": LeafLook((196, 170, 62), (214, 196, 110), (220, 204, 130), (160, 138, 70), "pinnate",
                               0.16, mottle=0.14, senescent=True),
    "sugar_beet": LeafLook((40, 96, 34), (86, 138, 66), (206, 214, 176), (182, 198, 134), "pinnate", 0.11,
                           crinkle=0.16),
}


def fbm(shape: tuple[int, int], rng: np.random.Generator, cells: tuple[int, ...] = (4, 8, 16, 32),
        gain: float = 0.5) -> np.ndarray:
    """Fractal value noise (H, W), zero mean, unit standard deviation, tileable."""
    import cv2

    h, w = shape
    out = np.zeros(shape, np.float64)
    amp = 1.0
    for c in cells:
        g = rng.standard_normal((c, c))
        g = np.concatenate([g, g[:1]], 0)
        g = np.concatenate([g, g[:, :1]], 1)  # periodic grid: the texture tiles seamlessly
        up = cv2.resize(g.astype(np.float32), (w + w // c, h + h // c), interpolation=cv2.INTER_CUBIC)
        out += amp * up[:h, :w]
        amp *= gain
    out -= out.mean()
    return out / max(out.std(), 1e-9)


def _mix(a: np.ndarray, b, t: np.ndarray) -> np.ndarray:
    return a * (1.0 - t[..., None]) + np.asarray(b, dtype=np.float64) * t[..., None]


def leaf_tile(look: LeafLook, size: int, rng: np.random.Generator) -> np.ndarray:
    """One leaf tile (size, size, 3) uint8."""
    u = (np.arange(size) + 0.5) / size
    v = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    U, V = np.meshgrid(u, v, indexing="xy")  # rows follow v, columns follow u
    hue = rng.normal(0.0, 0.05, 3)  # per-leaf colour shift
    col = np.broadcast_to(np.asarray(look.base, np.float64) * (1.0 + hue), (size, size, 3)).copy()
    col *= (1.0 + look.mottle * fbm((size, size), rng))[..., None]
    if look.crinkle:
        col *= (1.0 + look.crinkle * fbm((size, size), rng, cells=(16, 32, 64)))[..., None]
    px = 2.0 / size  # one texel in v units
    if look.veins == "pinnate":
        slope = rng.uniform(0.45, 0.7)
        d = (U - slope * np.abs(V)) / look.vein_spacing
        dist = np.abs(d - np.round(d)) * look.vein_spacing
        sec = np.exp(-((dist / (1.6 * px)) ** 2)) * (1.0 - 0.7 * np.abs(V)) * (U > 0.04)
        fine = np.exp(-((fbm((size, size), rng, cells=(24, 48)) / 0.10) ** 2)) * 0.35
        veins = np.clip(sec + fine, 0.0, 1.0)
    else:  # parallel, as in grasses
        veins = (0.5 + 0.5 * np.cos(2 * np.pi * V / look.vein_spacing)) ** 10 * 0.8
    col = _mix(col, look.vein, veins * 0.6)
    col = _mix(col, look.midrib, np.exp(-((V / (3.0 * px + 0.02 * (1 - U))) ** 2)))
    if look.senescent:
        brown = np.clip((fbm((size, size), rng, cells=(6, 12, 24)) - 0.7) * 1.5, 0.0, 1.0)
        col = _mix(col, (138, 96, 44), brown)
        green = np.clip(0.6 - np.abs(V) * 2.0, 0.0, 1.0) * np.clip(fbm((size, size), rng) * 0.5, 0, 1)
        col = _mix(col, (130, 146, 60), green * 0.6)
    col *= (1.0 - 0.18 * np.abs(V) ** 6)[..., None]  # slightly darker margin
    return np.clip(np.rint(col), 0, 255).astype(np.uint8)


def stem_tile(look: LeafLook, size: int, rng: np.random.Generator) -> np.ndarray:
    col = np.broadcast_to(np.asarray(look.stem, np.float64), (size, size, 3)).copy()
    col *= (1.0 + 0.06 * fbm((size, size), rng, cells=(4, 8)))[..., None]
    return np.clip(np.rint(col), 0, 255).astype(np.uint8)


def leaf_atlas(crop: str, size: int, rng: np.random.Generator) -> np.ndarray:
    """(size, size, 3) uint8 atlas of ``ATLAS_GRID**2 - 1`` leaf tiles and one stem tile."""
    look = LOOKS[crop]
    t = size // ATLAS_GRID
    atlas = np.zeros((t * ATLAS_GRID, t * ATLAS_GRID, 3), np.uint8)
    for k in range(ATLAS_GRID * ATLAS_GRID):
        r, c = divmod(k, ATLAS_GRID)
        tile = stem_tile(look, t, rng) if k == STEM_TILE else leaf_tile(look, t, rng)
        atlas[r * t:(r + 1) * t, c * t:(c + 1) * t] = tile
    return atlas


def atlas_uv(uv: np.ndarray, tile: int, atlas_px: int) -> np.ndarray:
    """Map tile-local uv (N, 2) in [0, 1] into the atlas, inset by a texel against bleeding."""
    r, c = divmod(tile, ATLAS_GRID)
    t = atlas_px // ATLAS_GRID
    inset = 1.5 / t
    local = inset + np.clip(uv, 0.0, 1.0) * (1.0 - 2 * inset)
    return np.stack([(c + local[:, 0]) / ATLAS_GRID, (r + local[:, 1]) / ATLAS_GRID], 1)


def soil_texture(size: int, rng: np.random.Generator) -> np.ndarray:
    """(size, size, 3) uint8 tileable soil: brown with clods, crumbs and small stones."""
    base = np.array([112.0, 86.0, 62.0]) * (1.0 + rng.normal(0, 0.04, 3))
    col = np.broadcast_to(base, (size, size, 3)).copy()
    col *= (1.0 + 0.10 * fbm((size, size), rng, cells=(2, 4, 8)))[..., None]
    col *= (1.0 + 0.16 * fbm((size, size), rng, cells=(16, 32, 64, 128), gain=0.7))[..., None]
    clods = np.clip(fbm((size, size), rng, cells=(24, 48, 96)) - 0.9, 0.0, 1.0)
    col = _mix(col, (78, 58, 42), np.clip(clods, 0, 0.6))
    dry = np.clip(fbm((size, size), rng, cells=(8, 16, 32)) - 1.2, 0.0, 1.0)
    col = _mix(col, (146, 124, 100), np.clip(dry, 0, 0.4))
    n_stones = int(size * size / 4000)
    yy, xx = np.mgrid[0:size, 0:size]
    for _ in range(n_stones):
        cy, cx = rng.integers(0, size, 2)
        r = rng.uniform(1.5, 4.5) * size / 1024
        grey = rng.uniform(110, 165)
        y0, y1 = max(cy - 5, 0), min(cy + 6, size)
        x0, x1 = max(cx - 5, 0), min(cx + 6, size)
        d2 = (yy[y0:y1, x0:x1] - cy) ** 2 + (xx[y0:y1, x0:x1] - cx) ** 2
        a = np.clip(r + 0.5 - np.sqrt(d2), 0.0, 1.0)
        col[y0:y1, x0:x1] = _mix(col[y0:y1, x0:x1], (grey, grey * 0.97, grey * 0.92), a)
    return np.clip(np.rint(col), 0, 255).astype(np.uint8)
