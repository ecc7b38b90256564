"""Suites of synthetic scenes, defined as data in ``datasets/synth/<name>.toml``.

A suite file::

    [suite]
    name = "small"
    description = "..."

    [wind_levels]           # optional; names usable as wind amplitudes (defaults below)
    low = 0.3

    [defaults]              # a scene table (see plantbench.synth.config) applied to every scene
    seed = 1
    render = { width = 256, height = 192 }

    [grid]                  # optional: the product crop x wind, each a scene
    crop = ["bean", "corn"]
    wind = ["none", "low", "high"]
    name = "{crop}-{wind}"

    [[scenes]]              # optional: explicit scenes (tables merged over the defaults)
    name = "sugar_beet-low"
    plant = { crop = "sugar_beet" }
    wind = { amplitude = "low" }

Each scene is written to ``OUT/<name>`` atomically; ``OUT/suite.json`` lists them when all
are done. Re-running skips the finished scenes.
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

from plantbench.errors import UserError
from plantbench.synth.config import SceneConfig, merge

SUITE_DIR = Path(__file__).resolve().parents[2] / "datasets" / "synth"
WIND_LEVELS = {"none": 0.0, "low": 0.3, "high": 1.0}


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    path: Path
    scenes: tuple[SceneConfig, ...]

    def only(self, names: list[str]) -> Suite:
        """This suite with just the scenes ``names`` (in suite order); unknown names are a UserError."""
        known = [c.name for c in self.scenes]
        unknown = [n for n in names if n not in known]
        if unknown:
            raise UserError(f"no scene {', '.join(unknown)} in suite {self.name}", path=self.path,
                            fix=f"choose from {', '.join(known)}")
        return replace(self, scenes=tuple(c for c in self.scenes if c.name in names))


def available_suites() -> list[str]:
    return sorted(p.stem for p in SUITE_DIR.glob("*.toml")) if SUITE_DIR.is_dir() else []


def suite_path(name_or_path: str | Path) -> Path:
    """A suite name (``tiny``) or a path to a suite file -> the file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.is_file():
        if not p.is_file():
            raise UserError("no such suite file", path=p, fix="give a suite file or one of: "
                            + ", ".join(available_suites()))
        return p
    cand = SUITE_DIR / f"{name_or_path}.toml"
    if not cand.is_file():
        raise UserError(f"unknown suite {name_or_path!r}", path=SUITE_DIR,
                        fix=f"use one of: {', '.join(available_suites()) or '(none found)'}")
    return cand


def resolve_wind(value, levels: dict[str, float], source) -> float:
    """A wind amplitude given as a number or a level name -> float."""
    if isinstance(value, bool):
        raise UserError(f"wind {value!r} is not a number or level", path=source,
                        fix=f"use a number >= 0 or one of {', '.join(levels)}")
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str):
        if value in levels:
            return float(levels[value])
        try:
            return float(value)
        except ValueError:
            pass
    raise UserError(f"unknown wind level {value!r}", path=source,
                    fix=f"use a number >= 0 or one of {', '.join(levels)}")


def _scene(table: dict, levels: dict[str, float], source) -> SceneConfig:
    table = dict(table)
    wind = dict(table.get("wind", {}))
    if "amplitude" in wind:
        wind["amplitude"] = resolve_wind(wind["amplitude"], levels, source)
        table["wind"] = wind
    return SceneConfig.from_dict(table, source)


def load_suite(name_or_path: str | Path, overrides: dict | None = None) -> Suite:
    """Parse a suite file; ``overrides`` (nested like a scene table) apply to every scene."""
    path = suite_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"invalid TOML ({exc})", path=path, fix="fix the syntax") from exc
    unknown = sorted(set(data) - {"suite", "wind_levels", "defaults", "grid", "scenes"})
    if unknown:
        raise UserError(f"unknown table [{unknown[0]}]", path=path,
                        fix="use [suite], [wind_levels], [defaults], [grid], [[scenes]]")
    meta = data.get("suite", {})
    levels = {**WIND_LEVELS, **{k: float(v) for k, v in data.get("wind_levels", {}).items()}}
    defaults = data.get("defaults", {})
    tables = []
    grid = data.get("grid")
    if grid:
        crops, winds = grid.get("crop", []), grid.get("wind", [])
        if not crops or not winds:
            raise UserError("[grid] needs non-empty crop and wind lists", path=path,
                            fix='e.g. crop = ["corn"], wind = ["none", "low"]')
        pattern = grid.get("name", "{crop}-{wind}")
        for crop, wind in itertools.product(crops, winds):
            tables.append(merge(defaults, {"name": pattern.format(crop=crop, wind=wind),
                                           "plant": {"crop": crop}, "wind": {"amplitude": wind}}))
    for sc in data.get("scenes", []):
        tables.append(merge(defaults, sc))
    if not tables:
        raise UserError("the suite defines no scenes", path=path, fix="add a [grid] or [[scenes]]")
    scenes = []
    for t in tables:
        if overrides:
            t = merge(t, overrides)
        cfg = _scene(t, levels, path)
        if not cfg.name:
            raise UserError("every scene of a suite needs a name", path=path, fix='add name = "..."')
        scenes.append(cfg)
    names = [s.name for s in scenes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise UserError(f"duplicate scene name {dup[0]!r}", path=path, fix="give every scene its own name")
    return Suite(str(meta.get("name", path.stem)), str(meta.get("description", "")), path, tuple(scenes))


def render_suite(suite: Suite | str | Path, out: str | Path, progress: bool = False,
                 command: list[str] | None = None) -> list[dict]:
    """Write every scene of ``suite`` under ``out`` -> one summary per scene."""
    from plantbench.synth import files
    from plantbench.synth.scene import write_scene

    if not isinstance(suite, Suite):
        suite = load_suite(suite)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = [write_scene(cfg, out / cfg.name, progress=progress, command=command) for cfg in suite.scenes]
    files.write_json(out / "suite.json", {"suite": suite.name, "description": suite.description,
                                          "scenes": [cfg.name for cfg in suite.scenes]})
    return results
