"""Everything a synthetic scene is made of, as numpy data: plant, markers, soil, light.

Renderer-independent: ``render`` turns a ``SceneAssets`` into a Mitsuba scene.
World frame: z up, the plant stands at the origin on the soil plane z = 0; metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plantbench.synth import markers as markers_mod
from plantbench.synth import textures
from plantbench.synth.config import SceneConfig
from plantbench.synth.markers import MarkerBoard
from plantbench.synth.meshes import MeshPart, quad
from plantbench.synth.plants import Plant, make_plant

GROUND_HALF_SIZE = 12.0  # m: the soil plane covers every ray of the flight
SOIL_TILE_M = 1.5  # m of soil per repetition of the soil texture

LABEL_BACKGROUND, LABEL_PLANT, LABEL_MARKER = 0, 1, 2  # values of the mask images


@dataclass
class Light:
    """Sun (directional, ``direction`` travels from the sun to the ground) plus a uniform sky."""

    sun_direction: np.ndarray  # (3,) unit
    sun_irradiance: tuple[float, float, float]
    sky_radiance: tuple[float, float, float]


@dataclass
class SceneAssets:
    plant: Plant
    board: MarkerBoard | None
    ground: MeshPart
    soil: np.ndarray  # (S, S, 3) uint8
    light: Light

    def subject_radius(self, tilt: float) -> float:
        """Radius (m) around the aim point that circle 1 (gimbal ``tilt``, rad) must frame: the
        plant's bounding sphere, or the marker ring foreshortened by the view, whichever is larger."""
        aim = self.plant.aim_point()
        r = float(np.linalg.norm(self.plant.rest_vertices() - aim, axis=1).max())
        if self.board is not None:
            reach = max(np.linalg.norm(m.centre[:2]) + 0.75 * m.size for m in self.board.markers)
            r = max(r, reach * np.sin(tilt))
        return r


def ground_mesh() -> MeshPart:
    h = GROUND_HALF_SIZE
    corners = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    return quad(corners, corners[:, :2] / SOIL_TILE_M)


def build_assets(cfg: SceneConfig) -> SceneAssets:
    """The plant, marker board, soil and light that ``cfg`` (and its seed) describe."""
    plant = make_plant(cfg.plant.crop, cfg.plant.growth, cfg.seed, cfg.render.texture_px, cfg.render.mesh_detail)
    m = cfg.markers
    board = markers_mod.make_board(m.layout, cfg.seed, m.size_m, m.radius_m, plant.extent()[0])
    soil = textures.soil_texture(cfg.render.texture_px, np.random.default_rng([cfg.seed, 6]))
    rng = np.random.default_rng([cfg.seed, 7])
    elev = np.radians(rng.uniform(50, 65))
    az = rng.uniform(0, 2 * np.pi)
    sun = -np.array([np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev)])
    light = Light(sun, (2.6, 2.5, 2.3), (0.42, 0.48, 0.58))
    return SceneAssets(plant, board, ground_mesh(), soil, light)
