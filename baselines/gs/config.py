"""Configuration of the 3D Gaussian splatting trainer: a frozen dataclass and its presets.

Presets (``PRESETS``) fix a step budget and a schedule for it:

- ``paper``: graphdeco's recipe as published (30 000 steps, densify every 100 steps from 500
  to 15 000, opacity reset every 3 000, SH degree +1 every 1 000, no cap on the Gaussians).
- ``small``: 3 000 steps for CPU runs of ``small``-sized scenes (256x192, ~100 views):
  densify every 50 from 100 to 1 500, opacity reset at 1 000, SH +1 every 250, at most
  50 000 Gaussians.
- ``tiny``: 1 000 steps for tests and the demo: densify every 20 from 50 to 500, no opacity
  reset, SH +1 every 100, at most 10 000 Gaussians.

A warm-started fit (``warm_start``, the +Ours loop's refits) refines by default
(``warm_refine``): no densification or opacity reset, and the position learning rate runs over
the second half of its log-linear range. A short refit that replayed the rescaled schedule
would reset every opacity a third of the way in and re-densify a converged model.

A step budget other than the preset's own (``--steps N``) rescales every schedule field
(densify_from/until/interval, opacity_reset_interval, sh_interval, checkpoint_every) by
N / preset steps, rounded, each at least 1 (``GSConfig.with_steps``). The position learning
rate always decays log-linearly over the whole budget, like graphdeco's
``position_lr_max_steps = iterations``. Learning rates themselves are per step and do not
scale.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

from plantbench.errors import UserError

SCHEDULE_FIELDS = ("densify_from", "densify_until", "densify_interval", "opacity_reset_interval",
                   "sh_interval", "checkpoint_every")


@dataclass(frozen=True)
class GSConfig:
    """All knobs of one GS fit. Units: steps, metres (scene units), pixels where named."""

    preset: str = "small"
    steps: int = 3000
    # learning rates (Adam, eps 1e-15); position rates are multiplied by the scene extent
    lr_position_init: float = 1.6e-4
    lr_position_final: float = 1.6e-6
    lr_sh_dc: float = 2.5e-3
    lr_sh_rest: float = 2.5e-3 / 20
    lr_opacity: float = 0.025
    lr_scaling: float = 5e-3
    lr_rotation: float = 1e-3
    adam_eps: float = 1e-15
    # appearance
    sh_degree: int = 3
    sh_interval: int = 250
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    random_background: bool = False
    lambda_dssim: float = 0.2
    # initialisation
    init_opacity: float = 0.1
    init_random_points: int = 0  # > 0: random points when the scene has no sparse points
    # densification (graphdeco: view-space gradient in NDC units, threshold 2e-4)
    densify_from: int = 100
    densify_until: int = 1500
    densify_interval: int = 50
    densify_grad_threshold: float = 2e-4
    percent_dense: float = 0.01
    prune_opacity: float = 0.005
    prune_screen_size: float = 0.0  # pixels; 0: off (graphdeco's 20 px test never fires, see densify)
    prune_world_size: float = 0.1  # fraction of the scene extent
    opacity_reset_interval: int = 1000  # 0: never
    opacity_reset_value: float = 0.01
    max_gaussians: int = 50_000  # 0: no cap
    # the paper's floater removal (metres, camera frame); 0 disables
    floater_depth: float = 0.30
    floater_radius: float = 0.60
    # warm start (the +Ours loop's refits): refine the given model instead of replaying the whole
    # schedule: no densification, no opacity reset, position rate decaying log-linearly from the
    # value the full schedule has half-way (sqrt(init * final)) to the final one
    warm_refine: bool = True
    # bookkeeping
    checkpoint_every: int = 500
    final_psnr: bool = True  # render every training view once at the end for stats["train_psnr"]
    backend: str = "auto"
    threads: int = 0  # torch threads; 0: leave torch's default

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise UserError(f"steps must be >= 1, got {self.steps}", fix="pass --steps N with N >= 1")
        if not 0 <= self.sh_degree <= 3:
            raise UserError(f"sh_degree must be 0..3, got {self.sh_degree}", fix="--set sh_degree=3")
        if self.backend not in ("auto", "torch", "numba", "gsplat"):
            raise UserError(f"unknown rasterizer backend {self.backend!r}",
                            fix="--set backend=auto|torch|numba|gsplat")
        object.__setattr__(self, "background", tuple(float(c) for c in self.background))
        if len(self.background) != 3:
            raise UserError("background needs 3 values", fix="--set background=[0,0,0]")

    def with_steps(self, steps: int) -> GSConfig:
        """This config with budget ``steps``; schedule fields rescaled by steps / self.steps."""
        if steps == self.steps:
            return self
        ratio = steps / self.steps
        changes = {name: max(1, round(getattr(self, name) * ratio)) for name in SCHEDULE_FIELDS
                   if getattr(self, name) > 0}
        return replace(self, steps=int(steps), **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PRESETS: dict[str, GSConfig] = {
    "paper": GSConfig(preset="paper", steps=30_000, sh_interval=1000, densify_from=500,
                      densify_until=15_000, densify_interval=100, opacity_reset_interval=3000,
                      max_gaussians=0, checkpoint_every=1000),
    "small": GSConfig(preset="small"),
    "tiny": GSConfig(preset="tiny", steps=1000, sh_interval=100, densify_from=50, densify_until=500,
                     densify_interval=20, opacity_reset_interval=0, max_gaussians=10_000,
                     checkpoint_every=200),
}


def _coerce(name: str, kind, value):
    """A --set value (str, or already typed from TOML/JSON) -> the field's type."""
    text = kind if isinstance(kind, str) else getattr(kind, "__name__", str(kind))
    if isinstance(value, str):
        raw = value.strip()
        if text.startswith("str"):
            return raw
        try:
            value = json.loads(raw.replace("(", "[").replace(")", "]"))
        except json.JSONDecodeError:
            if raw.lower() in ("true", "false"):
                value = raw.lower() == "true"
            else:
                raise UserError(f"cannot read {name}={value!r}",
                                fix=f"give {name} as a {text.split('|')[0].strip()}") from None
    try:
        if text.startswith("bool"):
            if isinstance(value, str) or not isinstance(value, bool | int):
                raise TypeError
            return bool(value)
        if text.startswith("int"):
            if isinstance(value, float) and not value.is_integer():
                raise TypeError
            return int(value)
        if text.startswith("float"):
            return float(value)
        if text.startswith("tuple"):
            return tuple(float(v) for v in value)
        if text.startswith("str"):
            return str(value)
    except (TypeError, ValueError):
        raise UserError(f"cannot read {name}={value!r}", fix=f"give {name} as a {text}") from None
    return value


def make_config(settings: Mapping | None = None, steps: int | None = None) -> GSConfig:
    """A GSConfig from a mapping: ``preset`` picks the base (default ``small``), any other key
    overrides a field (strings are parsed: ``--set densify_interval=25``); ``steps`` (or a
    ``steps`` key) rescales the schedule (see ``GSConfig.with_steps``) before the overrides."""
    settings = dict(settings or {})
    preset = str(settings.pop("preset", "small"))
    if preset not in PRESETS:
        raise UserError(f"unknown GS preset {preset!r}", fix=f"use one of {', '.join(PRESETS)}")
    base = PRESETS[preset]
    kinds = {f.name: f.type for f in fields(GSConfig)}
    unknown = sorted(set(settings) - set(kinds))
    if unknown:
        raise UserError(f"unknown GS setting(s) {', '.join(unknown)}",
                        fix=f"known settings: {', '.join(k for k in kinds if k != 'preset')}")
    typed = {k: _coerce(k, kinds[k], v) for k, v in settings.items()}
    budget = steps if steps is not None else typed.pop("steps", None)
    typed.pop("steps", None)
    if budget is not None:
        base = base.with_steps(int(budget))
    return replace(base, **typed)


__all__ = ["GSConfig", "PRESETS", "SCHEDULE_FIELDS", "make_config"]
