"""The eval harness: fit a method on scenes (x seeds), render, score, write one record per run.

Two entry points:

- ``evaluate_model(method, scene, model_dir, ...)`` renders the scene's input views (and novel
  views where the scene has ground truth for them) from an already fitted model, scores them
  and returns a run record (a dict following ``run_record.schema.json``). The +Ours loop calls
  it once per outer iteration with ``iteration`` set and writes it with ``write_record``.
- ``run_eval(method, scenes, out, ...)`` makes one job per (scene, seed), runs the jobs on an
  executor (``LocalExecutor``: in this process, one after the other) and writes records to
  ``OUT/records/LABEL/SCENE/seedS[-iterIIII].json``. Complete records are skipped, so a rerun
  resumes; a finished fit is remembered in ``fit.json`` beside its model and not repeated.

Iterative methods plug in without the harness knowing them: a Method that defines
``planned_iterations() -> list[int]`` and ``fit_iterations(scene, model_dir, *, seed, steps)``
(an iterator of ``(iteration, model_dir_of_that_iteration, FitResult)``) gets one record per
yielded iteration; a job counts as complete when every planned iteration has its record.

Executors take a list of picklable ``Job`` objects and a function of one job, so a Ray executor
can be added later by running ``run_job`` remotely.
"""

from __future__ import annotations

import logging
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Protocol

import numpy as np

from plantbench.bench.method import CameraSpec, FitResult, Method, cameras_of
from plantbench.bench.provenance import HashCache, RunContext, scene_checksum
from plantbench.bench.records import (
    SCHEMA_ID,
    SCHEMA_VERSION,
    config_hash,
    jsonable,
    record_path,
    record_state,
    slug,
    write_json_atomic,
    write_record,
)
from plantbench.core.scene import Scene
from plantbench.errors import PlantbenchError, UserError

log = logging.getLogger(__name__)

SPLITS = ("input", "novel")
METRICS = ("psnr", "ssim", "lpips", "fid")
FIT_MARKER = "fit.json"


class EvalError(PlantbenchError):
    """A method broke the protocol while being evaluated (wrong names, sizes, value range)."""


@dataclass(frozen=True)
class EvalOptions:
    """How to score. ``flow=None`` uses the metrics' default backend; ``steps`` overrides the
    method's step budget; ``save_renders`` keeps the renders as PNG under ``OUT/renders``."""

    metrics: tuple[str, ...] = METRICS
    flow: str | None = None
    flow_downsample: int = 1
    weights_dir: Path | None = None
    splits: tuple[str, ...] = SPLITS
    steps: int | None = None
    save_renders: bool = False


@dataclass
class EvalSet:
    """The views of one split to render and score: cameras, ground-truth image files (same
    order), canonical ground-truth image files where the scene has them (synthetic scenes)."""

    split: str
    cameras: list[CameraSpec]
    gt: list[Path]
    canonical: list[Path] | None = None


def eval_sets(scene: Scene, splits: Sequence[str] = SPLITS) -> list[EvalSet]:
    """The splits of ``scene`` that can be scored: 'input' always (canonical ground truth
    attached for synthetic scenes), 'novel' where the scene holds held-out views
    (``plantbench.synth``: ``gt/novel`` is a scene folder of canonical renders; those images
    are the ground truth and the canonical reference at once)."""
    unknown = set(splits) - set(SPLITS)
    if unknown:
        raise UserError(f"unknown split(s) {sorted(unknown)}", fix=f"use {' and/or '.join(SPLITS)}")
    from plantbench.synth.groundtruth import is_synthetic, load_ground_truth

    gt = load_ground_truth(scene.root) if is_synthetic(scene.root) else None
    out = []
    if "input" in splits:
        cams = cameras_of(scene)
        canonical = None
        if gt is not None:
            folder = gt.canonical_images.folder
            known = set(gt.view_names)
            if all(c.name in known for c in cams):
                canonical = [folder / c.name for c in cams]
        out.append(EvalSet("input", cams, [scene.image_path(scene.view(c.name)) for c in cams], canonical))
    if "novel" in splits and gt is not None and gt.novel is not None:
        novel = gt.novel
        cams = [CameraSpec(c.name, c.camera, c.pose, None) for c in cameras_of(novel)]
        paths = [novel.image_path(novel.view(c.name)) for c in cams]
        out.append(EvalSet("novel", cams, paths, paths))
    return out


# -- rendering and scoring -------------------------------------------------------------------

def render_views(method: Method, model_dir: Path, cameras: Sequence[CameraSpec]) -> list[np.ndarray]:
    """Render ``cameras`` -> colours (H, W, 3) float32 in [0, 1], checked against the protocol."""
    preds = []
    it = iter(method.render(Path(model_dir), list(cameras)))
    for spec in cameras:
        try:
            r = next(it)
        except StopIteration:
            raise EvalError(f"method {method.name!r} rendered {len(preds)} of {len(cameras)} views") from None
        if r.name != spec.name:
            raise EvalError(f"method {method.name!r} rendered {r.name!r} where {spec.name!r} was asked for")
        color = np.asarray(r.color)
        want = (spec.camera.height, spec.camera.width, 3)
        if color.shape != want:
            raise EvalError(f"method {method.name!r} rendered {spec.name!r} as {color.shape}, expected {want}")
        if not np.isfinite(color).all():
            raise EvalError(f"method {method.name!r} rendered non-finite values in {spec.name!r}")
        preds.append(np.clip(color.astype(np.float32, copy=False), 0.0, 1.0))
    return preds


class _ImageFiles(Sequence):
    """Images read from files on access, so a split's ground truth is never all in memory."""

    def __init__(self, paths: Sequence[Path]):
        self.paths = list(paths)

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i):
        from plantbench.core.image import read_image

        if isinstance(i, slice):
            return [read_image(p) for p in self.paths[i]]
        return read_image(self.paths[i])


def score_split(preds: Sequence[np.ndarray], ev: EvalSet, options: EvalOptions) -> dict:
    """Score one split with ``plantbench.metrics.evaluate.score_views`` -> the record's split dict."""
    from plantbench.metrics.evaluate import score_views

    kwargs: dict = {"canonical": _ImageFiles(ev.canonical) if ev.canonical else None,
                    "flow_downsample": options.flow_downsample, "metrics": tuple(options.metrics),
                    "weights_dir": options.weights_dir}
    if options.flow is not None:
        kwargs["flow"] = options.flow
    res = score_views(list(preds), _ImageFiles(ev.gt), **kwargs)
    skipped = dict(res.skipped)
    if not ev.canonical and any(m in options.metrics for m in ("psnr", "ssim", "lpips", "fid")):
        skipped.setdefault("canonical", "the scene has no canonical ground truth (real data)" if ev.split == "input"
                           else "no canonical ground truth for these views")
    views = [{"name": c.name, **{k: v for k, v in pv.items() if k != "name"}}
             for c, pv in zip(ev.cameras, res.per_view, strict=True)]
    return jsonable({"n_views": len(views), "views": views, "mean": dict(res.mean),
                     "set_metrics": dict(res.set_metrics), "skipped": skipped,
                     "flow": dict(res.flow) if res.flow else None})


def _save_renders(folder: Path, ev: EvalSet, preds: Sequence[np.ndarray]) -> None:
    from plantbench.core.image import write_image

    for cam, img in zip(ev.cameras, preds, strict=True):
        write_image((folder / ev.split / cam.name).with_suffix(".png"), img)


def evaluate_model(method: Method, scene: Scene, model_dir: str | Path, *, seed: int = 0,
                   iteration: int | None = None, fit: FitResult | None = None, fit_reused: bool = False,
                   label: str | None = None, preset: str | None = None,
                   options: EvalOptions | None = None, context: RunContext | None = None,
                   checksum: tuple[str, int] | None = None, renders_dir: str | Path | None = None) -> dict:
    """Render and score a fitted model of ``scene`` -> a run record (not yet written).

    ``fit`` is the FitResult that made ``model_dir`` (its steps and seconds go into the record);
    ``checksum`` is ``scene_checksum(scene)`` when the caller has it already; ``renders_dir``
    keeps the renders as PNG. Write the record with ``records.write_record(record, path)``.
    """
    options = options or EvalOptions()
    context = context or RunContext.collect()
    t0 = time.perf_counter()
    checksum = checksum or scene_checksum(scene)
    checksum_s = time.perf_counter() - t0
    render_s = score_s = 0.0
    splits: dict[str, dict] = {}
    for ev in eval_sets(scene, options.splits):
        t = time.perf_counter()
        preds = render_views(method, Path(model_dir), ev.cameras)
        render_s += time.perf_counter() - t
        if renders_dir is not None:
            _save_renders(Path(renders_dir), ev, preds)
        t = time.perf_counter()
        splits[ev.split] = score_split(preds, ev, options)
        score_s += time.perf_counter() - t
        del preds
    if not splits:
        raise UserError("nothing to evaluate (no split of this scene was selected)", path=scene.root,
                        fix="select --splits input")
    skipped: dict[str, str] = {}
    for name, sp in splits.items():
        for metric, reason in sp["skipped"].items():
            skipped[metric if name == "input" else f"{name}:{metric}"] = reason
    desc = method.describe()
    first = next(iter(splits.values()))
    return {
        "schema": SCHEMA_ID,
        "schema_version": SCHEMA_VERSION,
        "status": "complete",
        "label": label or default_label(type(method)),
        "method": {"name": desc["name"], "version": str(desc["version"]), "config": jsonable(desc["config"]),
                   "config_hash": config_hash(desc["config"]), "preset": preset},
        "scene": {"id": scene_key(scene), "checksum": checksum[0], "n_files": checksum[1],
                  "n_views": len(scene.views), "crop": scene.crop, "plant": scene.plant, "date": scene.date},
        "seed": int(seed),
        "iteration": None if iteration is None else int(iteration),
        "fit": {"steps": None if fit is None else fit.steps, "seconds": None if fit is None else fit.seconds,
                "reused": bool(fit_reused), "stats": jsonable(fit.stats) if fit is not None else {}},
        "splits": splits,
        "skipped": skipped,
        "flow": first.get("flow"),
        "timings": {"fit_s": None if fit is None else float(fit.seconds), "render_s": render_s,
                    "score_s": score_s, "checksum_s": checksum_s},
        "environment": context.environment(),
        "command": context.command,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def default_label(cls: type[Method]) -> str:
    """Table row name of a method: its class attribute ``label`` if set, else its ``name`` in
    capitals (``gs`` -> ``GS``, as in the paper's tables)."""
    return str(getattr(cls, "label", None) or cls.name.upper())


# -- jobs and executors ----------------------------------------------------------------------

@dataclass(frozen=True)
class Job:
    """One (method, scene, seed): everything a worker needs, picklable."""

    method: str | type[Method]
    config: Mapping
    label: str
    scene_dir: Path
    scene_root: Path | None
    seed: int
    out: Path
    options: EvalOptions
    preset: str | None = None
    overwrite: bool = False


@dataclass
class JobResult:
    job: Job
    written: list[Path] = field(default_factory=list)
    skipped: list[Path] = field(default_factory=list)
    error: str | None = None


class Executor(Protocol):
    def run(self, jobs: Sequence[Job], fn: Callable[[Job], JobResult]) -> list[JobResult]: ...


class LocalExecutor:
    """Runs jobs in this process, one after the other. ``keep_going``: a failing job is
    reported in its JobResult and the others still run (otherwise the first error propagates)."""

    def __init__(self, keep_going: bool = True):
        self.keep_going = keep_going

    def run(self, jobs: Sequence[Job], fn: Callable[[Job], JobResult]) -> list[JobResult]:
        results = []
        for job in _progress(jobs):
            try:
                results.append(fn(job))
            except Exception as exc:
                if not self.keep_going:
                    raise
                log.error("job %s seed %d failed: %s", job.scene_dir.name, job.seed, exc)
                results.append(JobResult(job, error=f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))
        return results


def _progress(jobs: Sequence[Job]):
    import sys

    if sys.stderr.isatty() and len(jobs) > 1:
        from tqdm import tqdm

        return tqdm(jobs, desc="eval", unit="run")
    return jobs


def _method_class(method: str | type[Method]) -> type[Method]:
    if isinstance(method, str):
        from plantbench.bench.registry import get_method

        return get_method(method)
    return method


def scene_key(scene: Scene) -> str:
    """The id records and run folders use for a scene: its card's id, else its folder name."""
    return scene.scene_id or Path(scene.root).name


def model_folder(out: str | Path, label: str, scene_id: str, seed: int) -> Path:
    """``OUT/models/LABEL/SCENE/seedS``: the folder holding a run's ``model/`` and ``fit.json``."""
    return Path(out) / "models" / slug(label) / slug(scene_id) / f"seed{seed}"


def _job_dirs(job: Job, scene_id: str) -> tuple[Path, Path]:
    """(folder holding model/ and fit.json, renders folder) of a job."""
    models = model_folder(job.out, job.label, scene_id, job.seed)
    return models, job.out / "renders" / models.relative_to(job.out / "models")


def _check_state(path: Path, chash: str, checksum: str, overwrite: bool) -> bool:
    """True when ``path`` holds a complete record of this config and scene (skip the run)."""
    state = record_state(path, config_hash=chash, scene_checksum=checksum)
    if state == "stale" and not overwrite:
        raise UserError("a record made with another method config or other scene files is in the way",
                        path=path, fix="pass --overwrite to replace it, or write into another --out")
    return state == "complete"


def _fit_once(method: Method, scene: Scene, model_dir: Path, marker: Path, *, seed: int, steps: int | None,
              chash: str, checksum: str) -> tuple[FitResult, bool]:
    """Fit, or reuse the model that ``marker`` (fit.json) says is complete -> (fit, reused).

    The marker is written before the fit (``complete: false``) and after it. A fit of the same
    config and scene that was killed is resumed (``Method.fit`` continues in ``model_dir``);
    a model folder left by another config, or of unknown origin, is deleted first.
    """
    import json
    import shutil

    key = {"config_hash": chash, "scene_checksum": checksum, "seed": seed, "steps_requested": steps}
    prior = None
    if marker.is_file():
        try:
            prior = json.loads(marker.read_text())
        except (OSError, ValueError):
            prior = None
    same = isinstance(prior, dict) and all(prior.get(k) == v for k, v in key.items())
    if same and prior.get("complete"):
        try:
            return FitResult(model_dir, prior["steps"], float(prior["seconds"]), dict(prior.get("stats", {}))), True
        except (KeyError, TypeError, ValueError):
            pass
    if not same and model_dir.exists():
        shutil.rmtree(model_dir)
    write_json_atomic(marker, {**key, "complete": False})
    t = time.perf_counter()
    fit = method.fit(scene, model_dir, seed=seed, steps=steps)
    seconds = fit.seconds if fit.seconds else time.perf_counter() - t
    fit = FitResult(fit.model_dir, fit.steps, float(seconds), dict(fit.stats))
    write_json_atomic(marker, jsonable({**key, "complete": True, "steps": fit.steps, "seconds": fit.seconds,
                                        "stats": fit.stats}))
    return fit, False


def run_job(job: Job, context: RunContext | None = None) -> JobResult:
    """Fit, render, score and write the record(s) of one job; complete records are skipped."""
    from plantbench.data.layout import load_scene

    context = context or RunContext.collect()
    cls = _method_class(job.method)
    method = cls(dict(job.config))
    chash = config_hash(method.describe()["config"])
    scene = load_scene(job.scene_dir, root=job.scene_root)
    cache = HashCache(job.out / ".cache" / "file-hashes.json")
    t = time.perf_counter()
    checksum = scene_checksum(scene, cache)
    cache.save()
    scene_id = scene_key(scene)
    model_base, render_base = _job_dirs(job, scene_id)
    result = JobResult(job)

    def path_of(iteration: int | None) -> Path:
        return record_path(job.out, job.label, scene_id, job.seed, iteration)

    def finish(iteration: int | None, model_dir: Path, fit: FitResult, reused: bool) -> None:
        renders = None
        if job.options.save_renders:
            renders = render_base if iteration is None else render_base.with_name(
                f"{render_base.name}-iter{iteration:04d}")
        record = evaluate_model(method, scene, model_dir, seed=job.seed, iteration=iteration, fit=fit,
                                fit_reused=reused, label=job.label, preset=job.preset, options=job.options,
                                context=context, checksum=checksum, renders_dir=renders)
        record["timings"]["checksum_s"] = checksum_s
        result.written.append(write_record(record, path_of(iteration)))

    checksum_s = time.perf_counter() - t
    iterative = callable(getattr(method, "planned_iterations", None)) and \
        callable(getattr(method, "fit_iterations", None))
    if not iterative:
        path = path_of(None)
        if _check_state(path, chash, checksum[0], job.overwrite):
            result.skipped.append(path)
            return result
        model_dir = model_base / "model"
        fit, reused = _fit_once(method, scene, model_dir, model_base / FIT_MARKER, seed=job.seed,
                                steps=job.options.steps, chash=chash, checksum=checksum[0])
        finish(None, model_dir, fit, reused)
        return result

    planned = [int(i) for i in method.planned_iterations()]
    done = {i for i in planned if _check_state(path_of(i), chash, checksum[0], job.overwrite)}
    result.skipped.extend(path_of(i) for i in sorted(done))
    if done == set(planned):
        return result
    stream: Iterator = method.fit_iterations(scene, model_base / "model", seed=job.seed, steps=job.options.steps)
    for iteration, model_dir, fit in stream:
        if int(iteration) not in done:
            finish(int(iteration), Path(model_dir), fit, False)
    return result


# -- the whole run ---------------------------------------------------------------------------

@dataclass
class RunSummary:
    """Records written and skipped (already complete), and failed jobs with their errors."""

    out: Path
    written: list[Path]
    skipped: list[Path]
    failed: list[tuple[Job, str]]

    @property
    def ok(self) -> bool:
        return not self.failed


def resolve_scenes(paths: Sequence[str | Path]) -> list[tuple[Path, Path | None]]:
    """(scene folder, data root for its id) for every scene under ``paths``; ids must be unique."""
    from plantbench.data.layout import discover_scenes, is_scene_dir

    found: list[tuple[Path, Path | None]] = []
    for p in map(Path, paths):
        root = None if is_scene_dir(p) else p
        scenes = discover_scenes(p)
        # a scene folder inside another (a synthetic scene's gt/novel) is that scene's data
        inner = {s for s in scenes if any(o != s and o in s.parents for o in scenes)}
        found.extend((s, root) for s in scenes if s not in inner)
    if not found:
        raise UserError("no scenes given", fix="pass --scenes with scene folders or data roots")
    return found


def run_eval(method: str | type[Method], scenes: Sequence[str | Path], out: str | Path, *,
             seeds: Sequence[int] = (0,), config: Mapping | None = None, label: str | None = None,
             preset: str | None = None, options: EvalOptions | None = None, executor: Executor | None = None,
             command: list[str] | None = None, overwrite: bool = False) -> RunSummary:
    """Evaluate ``method`` (a registered name or a Method class) on every scene x seed.

    Writes records under ``OUT/records``, models under ``OUT/models``, ``OUT/run.json`` last.
    Returns a RunSummary; failed jobs are listed there (their records are missing, so a rerun
    retries exactly them).
    """
    from plantbench.data.layout import load_scene

    options = options or EvalOptions()
    out = Path(out)
    cls = _method_class(method)
    label = label or default_label(cls)
    scene_list = resolve_scenes(scenes)
    ids: dict[str, Path] = {}
    for sdir, root in scene_list:
        sid = load_scene(sdir, root=root, check_images=False).scene_id or sdir.name
        if sid in ids:
            raise UserError(f"two scenes share the id {sid!r} (also {ids[sid]})", path=sdir,
                            fix="give the scenes distinct ids in scene.toml, or pass their common data root")
        ids[sid] = sdir
    context = RunContext.collect(command)
    jobs = [Job(method, dict(config or {}), label, sdir, root, int(seed), out, options, preset, overwrite)
            for sdir, root in scene_list for seed in seeds]
    results = (executor or LocalExecutor()).run(jobs, lambda j: run_job(j, context))
    summary = RunSummary(out, [p for r in results for p in r.written], [p for r in results for p in r.skipped],
                         [(r.job, r.error) for r in results if r.error])
    write_json_atomic(out / "run.json", jsonable({
        "command": context.command, "label": label,
        "method": {"name": cls.name, "version": str(cls.version), "config": dict(config or {}), "preset": preset},
        "seeds": list(seeds), "scenes": sorted(ids), "options": options.__dict__,
        "written": [p.relative_to(out).as_posix() for p in summary.written],
        "skipped": [p.relative_to(out).as_posix() for p in summary.skipped],
        "failed": [{"scene": j.scene_dir.name, "seed": j.seed, "error": e.splitlines()[0]} for j, e in summary.failed],
        "environment": context.environment(), "seconds": time.time() - context.started,
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
    }))
    return summary
