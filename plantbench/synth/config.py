"""Configuration of one synthetic scene: frozen dataclasses read from TOML tables.

A scene table (in a suite's ``[defaults]`` / ``[[scenes]]`` or a single-scene file)::

    name = "corn-low"
    seed = 1
    [plant]   crop, growth
    [wind]    amplitude, downwash, gust_length_m, gust_period_s, direction_deg,
              moving_leaves, moving_views
    [flight]  views_per_circle, tilts_deg, heights_m, circle_duration_s, transition_s,
              jitter_position_m, jitter_rotation_deg, novel_views, novel_tilts_deg
    [render]  width, height, spp, max_depth, variant, texture_px, points, mesh_detail
    [markers] layout, size_m, radius_m

Units: metres and seconds; angles in degrees where a person types them (``*_deg``).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path

from plantbench.core.scene import CROPS
from plantbench.errors import UserError

VARIANTS = ("auto", "llvm_ad_rgb", "scalar_rgb")
MARKER_LAYOUTS = ("ring", "separate", "none")


@dataclass(frozen=True)
class PlantConfig:
    """``crop``: a key of ``plantbench.core.scene.CROPS``; ``growth``: 0 seedling .. 1 mature."""

    crop: str = "sugar_beet"
    growth: float = 0.5


@dataclass(frozen=True)
class WindConfig:
    """Leaf motion. ``amplitude`` scales gusts and downwash together (0 = static plant).

    ``downwash``: strength of the UAV's rotor wash relative to the gusts; ``gust_length_m``:
    spatial correlation length of the gust field; ``gust_period_s``: typical gust period;
    ``direction_deg``: mean wind direction (azimuth, counter-clockwise from +x; None = drawn
    from the seed). ``moving_leaves``: indices of the leaves allowed to move (None = all);
    ``moving_views``: names of the views in which leaves move (None = all).
    """

    amplitude: float = 0.0
    downwash: float = 1.0
    gust_length_m: float = 0.6
    gust_period_s: float = 6.0
    direction_deg: float | None = None
    moving_leaves: tuple[int, ...] | None = None
    moving_views: tuple[str, ...] | None = None


@dataclass(frozen=True)
class FlightConfig:
    """The capture pattern (paper, Sec. III): circles of waypoints around the plant.

    ``tilts_deg``: gimbal tilt per circle; ``heights_m``: camera height per circle (None =
    derived from the plant and marker extent, the first two circles at one height and the
    rest one step higher). ``circle_duration_s``/``transition_s``: the capture schedule.
    ``jitter_*``: standard deviations of the pose error (position per axis, rotation angle).
    """

    views_per_circle: int = 25
    tilts_deg: tuple[float, ...] = (40.0, 50.0, 50.0, 60.0)
    heights_m: tuple[float, ...] | None = None
    circle_duration_s: float = 450.0
    transition_s: float = 60.0
    jitter_position_m: float = 0.0
    jitter_rotation_deg: float = 0.0
    novel_views: int = 8
    novel_tilts_deg: tuple[float, ...] = (45.0, 55.0)


@dataclass(frozen=True)
class RenderConfig:
    """Image size (pixels), samples per pixel, path depth, Mitsuba variant, asset detail.

    ``texture_px``: side of the leaf atlas and the soil texture; ``points``: sparse points
    sampled from the surfaces; ``mesh_detail``: multiplier of the leaf mesh resolution.
    """

    width: int = 256
    height: int = 192
    spp: int = 16
    max_depth: int = 3
    variant: str = "auto"
    texture_px: int = 1024
    points: int = 4000
    mesh_detail: float = 1.0


@dataclass(frozen=True)
class MarkerConfig:
    """Four ArUco markers (DICT_4X4_50, ids 0-3) around the plant.

    ``layout``: ``ring`` (small markers on a ring of known layout), ``separate`` (larger loose
    markers) or ``none``. ``size_m``: side of the black square; ``radius_m``: distance of
    the marker centres from the plant; None = the layout's default (see ``markers.py``).
    """

    layout: str = "separate"
    size_m: float | None = None
    radius_m: float | None = None


@dataclass(frozen=True)
class SceneConfig:
    """Everything that determines a synthetic scene; ``seed`` fixes all random choices."""

    name: str = ""
    seed: int = 0
    plant: PlantConfig = field(default_factory=PlantConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    flight: FlightConfig = field(default_factory=FlightConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    markers: MarkerConfig = field(default_factory=MarkerConfig)

    def to_dict(self) -> dict:
        """Plain nested dict (tuples as lists), the inverse of ``from_dict``."""
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict, source: str | Path = "configuration") -> SceneConfig:
        """Build and validate a config; unknown keys or bad values raise UserError naming ``source``."""
        cfg = _build(cls, data, source, "")
        cfg.validate(source)
        return cfg

    def with_overrides(self, overrides: dict, source: str | Path = "command line") -> SceneConfig:
        """A copy with nested ``overrides`` (same shape as ``to_dict``) merged in."""
        return SceneConfig.from_dict(merge(self.to_dict(), overrides), source)

    def validate(self, source: str | Path) -> None:
        def bad(problem: str, fix: str) -> UserError:
            return UserError(problem, path=source, fix=fix)

        if self.plant.crop not in CROPS:
            raise bad(f"unknown crop {self.plant.crop!r}", f"use one of {', '.join(CROPS)}")
        if not 0.0 <= self.plant.growth <= 1.0:
            raise bad(f"plant.growth {self.plant.growth} is outside [0, 1]", "use 0 (seedling) .. 1 (mature)")
        if self.wind.amplitude < 0 or self.wind.downwash < 0:
            raise bad("wind.amplitude and wind.downwash must be >= 0", "use 0 for a static plant")
        if self.wind.gust_length_m <= 0 or self.wind.gust_period_s <= 0:
            raise bad("wind.gust_length_m and wind.gust_period_s must be > 0", "use e.g. 0.6 and 6.0")
        f = self.flight
        if f.views_per_circle < 1 or not f.tilts_deg:
            raise bad("flight needs views_per_circle >= 1 and at least one tilt", "e.g. 25 and [40, 50, 50, 60]")
        if any(not 5.0 <= t <= 89.0 for t in (*f.tilts_deg, *f.novel_tilts_deg)):
            raise bad("gimbal tilts must lie in [5, 89] degrees", "e.g. tilts_deg = [40, 50, 50, 60]")
        if f.heights_m is not None and len(f.heights_m) != len(f.tilts_deg):
            raise bad(f"flight.heights_m has {len(f.heights_m)} entries for {len(f.tilts_deg)} circles",
                      "give one height per tilt, or leave heights_m out")
        if f.novel_views < 0 or f.circle_duration_s <= 0 or f.transition_s < 0:
            raise bad("novel_views, circle_duration_s and transition_s must be >= 0 (duration > 0)",
                      "e.g. novel_views = 8, circle_duration_s = 450")
        if f.jitter_position_m < 0 or f.jitter_rotation_deg < 0:
            raise bad("pose jitter must be >= 0", "use 0 for the ideal waypoints")
        r = self.render
        if r.width < 16 or r.height < 16 or r.width % 2 or r.height % 2:
            raise bad(f"image size {r.width}x{r.height} must be even and at least 16x16", "e.g. --size 256x192")
        if r.spp < 1 or r.max_depth < 1 or r.points < 0 or r.texture_px < 64 or r.mesh_detail <= 0:
            raise bad("render needs spp >= 1, max_depth >= 1, points >= 0, texture_px >= 64, mesh_detail > 0",
                      "e.g. spp = 16, max_depth = 3")
        if r.variant not in VARIANTS:
            raise bad(f"unknown Mitsuba variant {r.variant!r}", f"use one of {', '.join(VARIANTS)}")
        m = self.markers
        if m.layout not in MARKER_LAYOUTS:
            raise bad(f"unknown marker layout {m.layout!r}", f"use one of {', '.join(MARKER_LAYOUTS)}")
        if (m.size_m is not None and m.size_m <= 0) or (m.radius_m is not None and m.radius_m <= 0):
            raise bad("markers.size_m and markers.radius_m must be > 0", "sizes are in metres, e.g. 0.18")


def merge(base: dict, over: dict) -> dict:
    """Recursive dict merge: ``over`` wins; nested tables merge key by key."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _plain(obj):
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    return obj


def _build(cls, data: dict, source, prefix: str):
    if not isinstance(data, dict):
        raise UserError(f"{prefix.rstrip('.') or 'scene'} must be a table", path=source,
                        fix="see README, plantbench synth")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise UserError(f"unknown key {prefix}{unknown[0]}", path=source,
                        fix=f"known keys here: {', '.join(sorted(names))}")
    kwargs = {}
    for name in names & set(data):
        kwargs[name] = _coerce(hints[name], data[name], source, prefix + name)
    return cls(**kwargs)


def _coerce(tp, value, source, key):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, source, key + ".")
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(inner[0], value, source, key)

    def bad(expected: str) -> UserError:
        return UserError(f"{key} = {value!r} is not {expected}", path=source, fix=f"give {key} as {expected}")

    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise bad("a list")
        return tuple(_coerce(args[0], v, source, key) for v in value)
    if tp is bool:
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad("a number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad("a string")
        return value
    raise TypeError(f"unsupported config type {tp}")  # a programming error, not user input
