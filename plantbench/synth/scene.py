"""Writing one synthetic scene folder: the real dataset's layout plus ground truth in ``gt/``.

::

    SCENE/
      images/c1_00.png ...        observed images: leaves posed at capture time (sRGB PNG)
      sparse/0/                   COLMAP model: true poses (metres), points on the rest surfaces
      scene.toml, views.csv       card (crop, plant, synthetic = true, seed, ...) and per-view
                                  circle, gimbal tilt, capture time
      run.json                    command, versions, config, variant, timings (not reproducible)
      gt/config.json              the full config, seed, Mitsuba variant and why it was chosen
      gt/canonical/{images,depth,mask}/NAME.png   rest pose, same cameras and sampler seeds
      gt/observed/{depth,mask}/NAME.png           depth and mask of the observed images
      gt/novel/{images,depth,mask}/, gt/novel/sparse/0, gt/novel/views.csv
                                  held-out canonical views; a scene folder of its own
      gt/mesh/plant.ply           rest-pose plant mesh (open3d; vertex colours, normals)
      gt/plant.npz                rest vertices, faces, uv, vertex -> leaf, unit-frame vertices
      gt/motion.npz               per view x leaf angles and per-leaf parameters
      gt/points.npz               sparse point ids, label (plant/marker/soil), leaf index
      gt/markers.json             marker ids, sizes, world corners

Depth PNGs: uint16 z-depth (along the optical axis) in millimetres, 0 = no surface. Mask
PNGs: uint8 labels 0 soil/sky, 1 plant, 2 marker. The folder appears only when complete
(written as ``.NAME.partial`` beside it, then renamed); a killed run resumes from the
partial folder's finished frames; re-running over a complete folder with the same config
does nothing. Equal config and seed give byte-identical files, except ``run.json``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plantbench import __version__
from plantbench.core.camera import Camera
from plantbench.core.scene import Points3D, View
from plantbench.data import card as cards
from plantbench.errors import UserError
from plantbench.synth import files
from plantbench.synth.assets import LABEL_PLANT, SceneAssets, build_assets
from plantbench.synth.config import SceneConfig
from plantbench.synth.flight import CaptureView, dji_mini3_camera, ideal_flight, novel_views
from plantbench.synth.points import observe, sample_points
from plantbench.synth.wind import LeafMotion, leaf_motion

FORMAT_VERSION = 1
CONFIG_FILE = Path("gt") / "config.json"


@dataclass
class _Plan:
    cfg: SceneConfig
    assets: SceneAssets
    camera: Camera
    captures: list[CaptureView]
    novel: list[CaptureView]
    motion: LeafMotion
    custom_captures: bool


def plan_scene(cfg: SceneConfig, captures: list[CaptureView] | None = None) -> _Plan:
    """Assets, cameras and leaf motion of a scene, without rendering."""
    assets = build_assets(cfg)
    camera = dji_mini3_camera(cfg.render.width, cfg.render.height)
    aim = assets.plant.aim_point()
    subject = assets.subject_radius(np.radians(cfg.flight.tilts_deg[0]))
    custom = captures is not None
    if captures is None:
        captures = ideal_flight(cfg.flight, camera, aim, subject, cfg.seed)
    names = [c.name for c in captures]
    if len(set(names)) != len(names):
        raise ValueError("capture view names must be unique")
    novel = novel_views(cfg.flight, camera, aim, subject, cfg.seed)
    motion = leaf_motion(assets.plant, captures, cfg.wind, cfg.seed)
    return _Plan(cfg, assets, camera, captures, novel, motion, custom)


def _captures_digest(captures: list[CaptureView]) -> str:
    h = hashlib.sha256()
    for c in captures:
        h.update(json.dumps([c.name, c.capture_time, c.circle, c.tilt, c.waypoint]).encode())
        h.update(np.ascontiguousarray(c.pose.matrix).tobytes())
    return h.hexdigest()


def _identity(cfg: SceneConfig, plan_captures: list[CaptureView] | None) -> dict:
    return {"format": FORMAT_VERSION, "config": cfg.to_dict(),
            "captures_sha256": None if plan_captures is None else _captures_digest(plan_captures)}


def _sampler_seed(seed: int, stream: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, stream, index]).generate_state(1)[0])


def is_complete(out: Path, cfg: SceneConfig, captures: list[CaptureView] | None = None) -> bool:
    """Whether ``out`` is a finished scene written from exactly this config (and captures)."""
    path = Path(out) / CONFIG_FILE
    if not path.is_file():
        return False
    try:
        stored = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return all(stored.get(k) == v for k, v in _identity(cfg, captures).items())


def write_scene(cfg: SceneConfig, out: str | Path, captures: list[CaptureView] | None = None,
                progress: bool = False, command: list[str] | None = None) -> dict:
    """Render and write the scene ``cfg`` into ``out`` -> a summary dict (``status``: written/exists).

    ``captures`` replaces the ideal waypoints (e.g. a simulated flight); names must be unique.
    """
    out = Path(out)
    if out.exists():
        if is_complete(out, cfg, captures):
            return {"status": "exists", "path": str(out)}
        raise UserError("folder exists but does not hold this synthetic scene (different config or incomplete)",
                        path=out, fix="remove it or choose another output folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.parent / f".{out.name}.partial"
    ident = _identity(cfg, captures)
    if partial.exists():
        try:
            stale = json.loads((partial / "identity.json").read_text()) != ident
        except (OSError, ValueError):
            stale = True
        if stale:
            shutil.rmtree(partial)
    partial.mkdir(parents=True, exist_ok=True)
    files.write_json(partial / "identity.json", ident)

    from plantbench.synth.variant import choose_variant

    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    plan = plan_scene(cfg, captures)
    variant, reason = choose_variant(cfg.render.variant)
    timings["plan_s"] = time.perf_counter() - t0
    counts = _render_all(plan, variant, partial, timings, progress)
    t = time.perf_counter()
    n_points = _write_models(plan, partial)
    _write_ground_truth(plan, partial, variant, reason, ident)
    timings["write_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t0
    record = {"command": command or list(sys.argv), "plantbench_version": __version__, "config": cfg.to_dict(),
              "seed": cfg.seed, "variant": variant, "variant_reason": reason, "timings": timings,
              "frames": counts, "points": n_points, "completed_unix": time.time()}
    files.write_json(partial / "run.json", record)
    (partial / "identity.json").unlink()
    partial.rename(out)
    return {"status": "written", "path": str(out), **record}


def _render_all(plan: _Plan, variant: str, root: Path, timings: dict, progress: bool) -> dict:
    """Render every frame not already on disk; returns how many were rendered per kind."""
    from plantbench.core.image import to_uint8
    from plantbench.synth.render import MitsubaRenderer

    cfg = plan.cfg
    jobs = []  # (kind, capture, rgb path | None, depth path, mask path, plant vertices | None, seed)
    canon = root / "gt" / "canonical"
    for i, c in enumerate(plan.captures):
        jobs.append(("canonical", c, canon / "images" / c.name, canon / "depth" / c.name, canon / "mask" / c.name,
                     None, _sampler_seed(cfg.seed, 8, i)))
    for k, c in enumerate(plan.novel):
        nov = root / "gt" / "novel"
        jobs.append(("novel", c, nov / "images" / c.name, nov / "depth" / c.name, nov / "mask" / c.name,
                     None, _sampler_seed(cfg.seed, 9, k)))
    obs = root / "gt" / "observed"
    for i, c in enumerate(plan.captures):
        jobs.append(("observed", c, root / "images" / c.name, obs / "depth" / c.name, obs / "mask" / c.name,
                     i, _sampler_seed(cfg.seed, 8, i)))
    todo = [j for j in jobs if not all(p.is_file() for p in j[2:5])]
    counts = {"canonical": 0, "novel": 0, "observed": 0, "reused": len(jobs) - len(todo)}
    timings.update(renderer_init_s=0.0, geometry_s=0.0, rgb_s=0.0, aov_s=0.0, encode_s=0.0)
    if not todo:
        return counts
    t = time.perf_counter()
    renderer = MitsubaRenderer(plan.assets, plan.camera, variant, cfg.render.spp, cfg.render.max_depth)
    timings["renderer_init_s"] = time.perf_counter() - t
    plant = plan.assets.plant
    rest = renderer.rest_vertices
    bar = _progress(len(todo), progress)
    for kind, cap, rgb_path, depth_path, mask_path, view_index, seed in todo:
        t = time.perf_counter()
        verts = rest if view_index is None else plant.posed_vertices(plan.motion.angles[view_index])
        renderer.set_frame(cap.pose, verts)
        t1 = time.perf_counter()
        img = renderer.render_rgb(seed)
        t2 = time.perf_counter()
        depth, labels = renderer.render_aov()
        t3 = time.perf_counter()
        files.write_png(depth_path, files.quantise_depth(depth))
        files.write_png(mask_path, labels)
        files.write_png(rgb_path, to_uint8(img))  # last: its presence marks the frame done
        t4 = time.perf_counter()
        timings["geometry_s"] += t1 - t
        timings["rgb_s"] += t2 - t1
        timings["aov_s"] += t3 - t2
        timings["encode_s"] += t4 - t3
        counts[kind] += 1
        bar(kind)
    return counts


def _progress(total: int, enabled: bool):
    if not enabled:
        return lambda _kind: None
    from tqdm import tqdm

    pbar = tqdm(total=total, unit="frame", file=sys.stderr, leave=False)

    def step(kind: str) -> None:
        pbar.set_description(kind)
        pbar.update(1)
        if pbar.n >= total:
            pbar.close()

    return step


def _views_with_points(caps: list[CaptureView], camera: Camera, xyz: np.ndarray, depth_dir: Path
                       ) -> tuple[list[View], np.ndarray]:
    """Core ``View``s with keypoints of the visible points, and each point's observation count."""
    seen = np.zeros(len(xyz), np.int64)
    obs = []
    for c in caps:
        depth_mm = files.read_png(depth_dir / c.name)
        idx, uv = observe(xyz, camera, c.pose, depth_mm)
        seen[idx] += 1
        obs.append((idx, uv))
    views = []
    for k, (c, (idx, uv)) in enumerate(zip(caps, obs, strict=True)):
        views.append(View(name=c.name, camera_id=1, pose=c.pose, image_id=k + 1,
                          circle=c.circle if c.circle > 0 else None, gimbal_tilt=c.tilt,
                          capture_time=c.capture_time, keypoints=uv, point3d_ids=idx.astype(np.int64)))
    return views, seen


def _finish_views(views: list[View], keep: np.ndarray, new_id: np.ndarray) -> list[View]:
    out = []
    for v in views:
        m = keep[v.point3d_ids]
        out.append(View(**{**v.__dict__, "keypoints": v.keypoints[m], "point3d_ids": new_id[v.point3d_ids[m]]}))
    return out


def _ground_footprint(captures: list[CaptureView], camera) -> float:
    """Largest distance from the plant axis at which a view sees the ground (m): rays through
    the image border hitting z = 0 (rays at or above the horizon are left out)."""
    w, h = camera.width, camera.height
    border = np.array([[0, 0], [w / 2, 0], [w, 0], [0, h / 2], [w, h / 2], [0, h], [w / 2, h], [w, h]], float)
    rays = camera.unproject(border)
    reach = 0.0
    for c in captures:
        d = rays @ c.pose.R  # camera rays in world axes (R^T applied row-wise)
        o = c.pose.center
        down = d[:, 2] < -1e-6
        t = -o[2] / d[down, 2]
        hits = o[:2] + t[:, None] * d[down, :2]
        if len(hits):
            reach = max(reach, float(np.linalg.norm(hits, axis=1).max()))
    return reach


def _write_models(plan: _Plan, root: Path) -> dict:
    """sparse/0 and gt/novel/sparse/0 (points with >= 2 observations), cards, views.csv."""
    from plantbench.io.colmap import write_model

    cfg = plan.cfg
    subject = plan.assets.subject_radius(np.pi / 2)
    soil = max(1.5 * subject, min(8.0 * subject, _ground_footprint(plan.captures, plan.camera)))
    pts = sample_points(plan.assets, cfg.render.points, soil, cfg.seed)
    views, seen = _views_with_points(plan.captures, plan.camera, pts.xyz, root / "gt" / "canonical" / "depth")
    keep = seen >= 2
    new_id = np.full(len(pts.xyz), -1, np.int64)
    new_id[keep] = np.arange(1, keep.sum() + 1)
    ids = new_id[keep]
    points = Points3D(ids, pts.xyz[keep], pts.rgb[keep], np.zeros(int(keep.sum())))
    views = _finish_views(views, keep, new_id)
    write_model(root / "sparse" / "0", {1: plan.camera}, views, points)
    files.save_npz(root / "gt" / "points.npz", ids=ids, label=pts.label[keep], leaf=pts.leaf[keep])
    plant_name = f"synth{cfg.seed:04d}"
    card = {"id": cfg.name or None, "crop": cfg.plant.crop, "plant": plant_name, "synthetic": True,
            "seed": cfg.seed, "growth": cfg.plant.growth, "wind_amplitude": cfg.wind.amplitude,
            "source": "plantbench synth", "ground_truth": "gt"}
    cards.write_card(root, card)
    cards.write_views_csv(root, views)
    result = {"sparse": int(keep.sum()), "plant_sparse": int((pts.label[keep] == LABEL_PLANT).sum())}
    if plan.novel:
        nroot = root / "gt" / "novel"
        nviews, nseen = _views_with_points(plan.novel, plan.camera, pts.xyz, nroot / "depth")
        nkeep = keep & (nseen >= 1)
        nviews = _finish_views(nviews, nkeep, np.where(nkeep, new_id, -1))
        npoints = Points3D(new_id[nkeep], pts.xyz[nkeep], pts.rgb[nkeep], np.zeros(int(nkeep.sum())))
        write_model(nroot / "sparse" / "0", {1: plan.camera}, nviews, npoints)
        cards.write_card(nroot, {**card, "id": f"{cfg.name}/novel" if cfg.name else None, "novel_views": True})
        cards.write_views_csv(nroot, nviews)
        result["novel_sparse"] = int(nkeep.sum())
    return result


def _write_ground_truth(plan: _Plan, root: Path, variant: str, reason: str, ident: dict) -> None:
    import mitsuba

    cfg = plan.cfg
    gt = root / "gt"
    plant = plan.assets.plant
    rest = plant.rest_vertices()
    faces = plant.faces
    uv = plant.uv
    _write_ply(gt / "mesh" / "plant.ply", rest, faces, plant.atlas, uv)
    leaves = plant.leaves
    local = np.concatenate([plant.stem.vertices] + [lf.mesh.vertices for lf in leaves])  # stem: world
    files.save_npz(gt / "plant.npz", vertices=rest, faces=faces, uv=uv, vertex_leaf=plant.vertex_leaf(),
                   local_vertices=local, atlas=plant.atlas)
    m = plan.motion
    n = len(leaves)
    files.save_npz(gt / "motion.npz", view_names=np.array(m.view_names), angles=m.angles,
                   angle_names=np.array(m.ANGLE_NAMES),
                   capture_time=np.array([np.nan if c.capture_time is None else c.capture_time
                                          for c in plan.captures]),
                   uav_position=np.stack([c.uav_position for c in plan.captures]),
                   leaf_origin=np.stack([lf.origin for lf in leaves]) if n else np.zeros((0, 3)),
                   leaf_frame=np.stack([lf.frame for lf in leaves]) if n else np.zeros((0, 3, 3)),
                   leaf_length=np.array([lf.length for lf in leaves]),
                   leaf_kind=np.array([lf.kind for lf in leaves]),
                   leaf_centre=np.stack([lf.centre for lf in leaves]) if n else np.zeros((0, 3)),
                   compliance=m.compliance, flutter_hz=m.flutter_hz, flutter_phase=m.flutter_phase,
                   moving=m.moving, wind_direction=m.wind_direction)
    board = plan.assets.board
    files.write_json(gt / "markers.json", board.to_dict() if board is not None else {"layout": "none", "markers": []})
    files.write_json(gt / "config.json", {
        **ident, "seed": cfg.seed, "variant": variant, "variant_reason": reason,
        "mitsuba_version": mitsuba.__version__, "plantbench_version": __version__,
        "camera": {"model": plan.camera.model, "width": plan.camera.width, "height": plan.camera.height,
                   "params": list(plan.camera.params)},
        "views": [c.name for c in plan.captures], "novel_views": [c.name for c in plan.novel],
        "leaves": n, "aim_point": plant.aim_point().tolist(),
        "light": {"sun_direction": plan.assets.light.sun_direction.tolist(),
                  "sun_irradiance": list(plan.assets.light.sun_irradiance),
                  "sky_radiance": list(plan.assets.light.sky_radiance)},
        "depth_units": "uint16 millimetres of z-depth, 0 = no surface",
        "mask_labels": {"0": "soil or sky", "1": "plant", "2": "marker"},
    })


def _write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray, atlas: np.ndarray, uv: np.ndarray) -> None:
    """Rest-pose plant mesh with per-vertex albedo colours (texel at the vertex uv) and normals."""
    import open3d as o3d

    from plantbench.synth.meshes import vertex_normals
    from plantbench.synth.points import _texel

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
    mesh.vertex_colors = o3d.utility.Vector3dVector(_texel(atlas, uv, wrap=False) / 255.0)
    mesh.vertex_normals = o3d.utility.Vector3dVector(vertex_normals(vertices, faces))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part.ply")
    if not o3d.io.write_triangle_mesh(str(tmp), mesh, write_ascii=False, compressed=False):
        raise RuntimeError(f"open3d could not write {path}")
    tmp.replace(path)
