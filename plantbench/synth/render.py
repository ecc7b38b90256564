"""Mitsuba 3 rendering of ``SceneAssets``: one scene built once, updated per frame.

The scene is built with ``mi.load_dict`` from meshes made in numpy (``mi.Mesh``); per frame
only parameters change through ``mi.traverse``: the plant's vertex positions and normals and
the two sensors' ``to_world``. Two sensors share the intrinsics: ``rgb`` (independent
sampler, ``spp`` samples, box filter) for images, and ``aov`` (one unjittered stratified
sample per pixel, i.e. the pixel centre) for depth and labels, so masks are not blurred by
the reconstruction filter.

Camera convention: poses are world-to-camera with OpenCV axes; Mitsuba's camera looks along
+z with +x to the left and +y up, so ``to_world = inverse(pose) @ diag(-1, -1, 1, 1)``.
Images come out linear and are encoded to sRGB here.
"""

from __future__ import annotations

import numpy as np

from plantbench.core.camera import Camera
from plantbench.core.geometry import Pose
from plantbench.synth.assets import LABEL_BACKGROUND, LABEL_MARKER, LABEL_PLANT, SceneAssets
from plantbench.synth.meshes import MeshPart, vertex_normals
from plantbench.synth.variant import set_variant

_FLIP = np.diag([-1.0, -1.0, 1.0, 1.0])


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """sRGB transfer function on linear values (clipped to [0, 1]) -> float32."""
    x = np.clip(np.asarray(x, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055).astype(np.float32)


def to_world(pose: Pose) -> np.ndarray:
    """4x4 Mitsuba sensor-to-world matrix for a world-to-camera OpenCV pose."""
    c2w = np.eye(4)
    c2w[:3, :3] = pose.R.T
    c2w[:3, 3] = pose.center
    return c2w @ _FLIP


class MitsubaRenderer:
    """Renders images, z-depth and labels of ``assets`` through ``camera`` with Mitsuba."""

    def __init__(self, assets: SceneAssets, camera: Camera, variant: str, spp: int = 16, max_depth: int = 3):
        if abs(camera.cx - camera.width / 2) > 1e-6 or abs(camera.cy - camera.height / 2) > 1e-6 \
                or abs(camera.fx - camera.fy) > 1e-9 or camera.is_distorted:
            raise ValueError("the renderer needs a centred, square-pixel, undistorted camera")
        self.mi = mi = set_variant(variant)
        self.variant = variant
        self.camera = camera
        self.spp = spp
        plant = assets.plant
        self._plant_faces = plant.faces
        rest = plant.rest_vertices()
        plant_part = MeshPart(rest, self._plant_faces, plant.uv)
        shapes = {
            "plant": self._mesh("plant", plant_part, self._bitmap_bsdf(plant.atlas, "bilinear", "clamp"),
                                normals=vertex_normals(rest, self._plant_faces)),
            "ground": self._mesh("ground", assets.ground, self._bitmap_bsdf(assets.soil, "bilinear", "repeat")),
        }
        if assets.board is not None:
            shapes["markers"] = self._mesh("markers", assets.board.mesh,
                                           self._bitmap_bsdf(assets.board.texture, "nearest", "clamp"))
        light = assets.light
        fov = float(np.degrees(camera.fov_x))

        def sensor(sampler: dict) -> dict:
            return {"type": "perspective", "fov": fov, "fov_axis": "x", "near_clip": 0.01, "far_clip": 100.0,
                    "to_world": mi.ScalarTransform4f(np.eye(4).tolist()),
                    "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height,
                             "rfilter": {"type": "box"}, "pixel_format": "rgb"},
                    "sampler": sampler}

        self.scene = mi.load_dict({
            "type": "scene",
            "integrator": {"type": "path", "max_depth": int(max_depth)},
            "sky": {"type": "constant", "radiance": {"type": "rgb", "value": list(light.sky_radiance)}},
            "sun": {"type": "directional", "direction": [float(v) for v in light.sun_direction],
                    "irradiance": {"type": "rgb", "value": list(light.sun_irradiance)}},
            **shapes,
            "rgb_cam": sensor({"type": "independent", "sample_count": int(spp)}),
            "aov_cam": sensor({"type": "stratified", "sample_count": 1, "jitter": False}),
        })
        self._aov = mi.load_dict({"type": "aov", "aovs": "dd.y:depth,sid:shape_index"})
        ids = [s.id() for s in self.scene.shapes()]
        names = {"plant": LABEL_PLANT, "markers": LABEL_MARKER, "ground": LABEL_BACKGROUND}
        # shape_index AOV: 0 = no hit, k = the k-th shape of scene.shapes() (1-based)
        self._labels = np.array([LABEL_BACKGROUND] + [names[i] for i in ids], np.uint8)
        sensors = [s.id() for s in self.scene.sensors()]
        self._rgb, self._aovs = sensors.index("rgb_cam"), sensors.index("aov_cam")
        self.params = mi.traverse(self.scene)
        self.rest_vertices = rest  # (N, 3) the plant at rest; pass this array to skip geometry updates
        self._current_plant: np.ndarray | None = rest
        u = (np.arange(camera.width) + 0.5 - camera.cx) / camera.fx
        v = (np.arange(camera.height) + 0.5 - camera.cy) / camera.fy
        U, V = np.meshgrid(u, v)
        self._dz = (1.0 / np.sqrt(U * U + V * V + 1.0)).astype(np.float32)  # ray distance -> z

    # -- construction ---------------------------------------------------------------------------
    def _bitmap_bsdf(self, image: np.ndarray, filter_type: str, wrap: str):
        mi = self.mi
        return mi.load_dict({"type": "twosided", "material": {"type": "diffuse", "reflectance": {
            "type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(image, dtype=np.uint8)),
            "filter_type": filter_type, "wrap_mode": wrap}}})

    def _mesh(self, name: str, part: MeshPart, bsdf, normals: np.ndarray | None = None):
        mi = self.mi
        props = mi.Properties()
        props["bsdf"] = bsdf
        mesh = mi.Mesh(name, len(part.vertices), len(part.faces), props=props,
                       has_vertex_normals=normals is not None, has_vertex_texcoords=True)
        p = mi.traverse(mesh)
        p["vertex_positions"] = np.ravel(part.vertices).astype(np.float32)
        p["faces"] = np.ravel(part.faces).astype(np.uint32)
        p["vertex_texcoords"] = np.ravel(part.uv).astype(np.float32)
        if normals is not None:
            p["vertex_normals"] = np.ravel(normals).astype(np.float32)
        p.update()
        return mesh

    # -- per frame ---------------------------------------------------------------------------------
    def set_frame(self, pose: Pose, plant_vertices: np.ndarray | None = None) -> None:
        """Move both sensors to ``pose`` and, if given, the plant to ``plant_vertices`` (N, 3)."""
        mi = self.mi
        m = mi.ScalarTransform4f(to_world(pose).tolist())
        self.params["rgb_cam.to_world"] = m
        self.params["aov_cam.to_world"] = m
        if plant_vertices is not None and plant_vertices is not self._current_plant:
            self.params["plant.vertex_positions"] = np.ravel(plant_vertices).astype(np.float32)
            self.params["plant.vertex_normals"] = np.ravel(
                vertex_normals(plant_vertices, self._plant_faces)).astype(np.float32)
            self._current_plant = plant_vertices
        self.params.update()

    def render_rgb(self, seed: int) -> np.ndarray:
        """(H, W, 3) float32 sRGB image in [0, 1] of the current frame; ``seed`` fixes the noise."""
        img = self.mi.render(self.scene, sensor=self._rgb, seed=int(seed) & 0xFFFFFFFF, spp=self.spp)
        return linear_to_srgb(np.array(img)[..., :3])

    def render_aov(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel-centre z-depth (H, W) float32 metres (0 = no surface) and labels (H, W) uint8."""
        out = np.array(self.mi.render(self.scene, sensor=self._aovs, integrator=self._aov, seed=0, spp=1))
        dist, sid = out[..., 0], np.rint(out[..., 1]).astype(np.int64)
        labels = self._labels[np.clip(sid, 0, len(self._labels) - 1)]
        depth = np.where(sid > 0, dist * self._dz, 0.0).astype(np.float32)
        return depth, labels
