"""Verb: synth - render synthetic moving-plant scenes with ground truth (Mitsuba 3)."""

from __future__ import annotations

import click


def _size(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        w, h = (int(x) for x in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r} is not WIDTHxHEIGHT, e.g. 256x192") from None
    return w, h


def _int_list(value: str | None) -> list[int] | None:
    if value is None:
        return None
    try:
        return [int(x) for x in value.split(",") if x.strip()]
    except ValueError:
        raise click.BadParameter(f"{value!r} is not a comma-separated list of integers") from None


@click.command(help="Render synthetic scenes into OUT: a suite (--suite tiny|small|paper|FILE.toml; one "
                    "folder per scene) or one scene (OUT is the scene folder) from --config and the flags. "
                    "Re-running over finished output does nothing.")
@click.argument("out", type=click.Path(path_type=str), required=False)
@click.option("--suite", help="Suite name (datasets/synth/NAME.toml) or suite file.")
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=str),
              help="TOML file with one scene table (see README, plantbench synth).")
@click.option("--list", "list_suites", is_flag=True, help="List the suites and their scenes, then exit.")
@click.option("--crop", help="bean | corn | soybean_green | soybean_yellow | sugar_beet")
@click.option("--growth", type=float, help="Growth stage, 0 (seedling) .. 1 (mature).")
@click.option("--wind", help="Wind amplitude: a number >= 0 (0 = static) or none | low | high.")
@click.option("--seed", type=int, help="Seed that fixes plant, textures, wind, markers and noise.")
@click.option("--size", help="Image size WIDTHxHEIGHT, e.g. 256x192.")
@click.option("--views", "views_per_circle", type=int, help="Waypoints (views) per circle.")
@click.option("--novel", "novel_views", type=int, help="Number of held-out canonical novel views.")
@click.option("--spp", type=int, help="Samples per pixel.")
@click.option("--points", type=int, help="Sparse points sampled from the surfaces.")
@click.option("--markers", "marker_layout", type=click.Choice(["ring", "separate", "none"]))
@click.option("--marker-size", type=float, help="Marker side (black square), metres.")
@click.option("--moving-leaves", help="Comma-separated leaf indices that move (others stay at rest).")
@click.option("--moving-views", help="Comma-separated view names in which leaves move, e.g. c1_03.png.")
@click.option("--downwash", type=float, help="Downwash strength relative to the gusts (default 1).")
@click.option("--jitter-pos", type=float, help="Pose jitter: position standard deviation, metres.")
@click.option("--jitter-rot", type=float, help="Pose jitter: rotation standard deviation, degrees.")
@click.option("--variant", type=click.Choice(["auto", "llvm_ad_rgb", "scalar_rgb"]),
              help="Mitsuba variant (auto: probe LLVM in a subprocess, else scalar_rgb).")
@click.option("--name", help="Scene name written into the card (single scene).")
@click.option("--only", help="Comma-separated scene names of the suite to render (default: all).")
def synth(out, suite, config_file, list_suites, crop, growth, wind, seed, size, views_per_circle, novel_views, spp,
          points, marker_layout, marker_size, moving_leaves, moving_views, downwash, jitter_pos, jitter_rot,
          variant, name, only) -> None:
    import sys
    import tomllib
    from pathlib import Path

    from plantbench.errors import UserError
    from plantbench.synth.config import SceneConfig
    from plantbench.synth.suites import WIND_LEVELS, available_suites, load_suite, render_suite, resolve_wind

    if list_suites:
        for n in available_suites():
            s = load_suite(n)
            click.echo(f"{n}: {s.description} ({len(s.scenes)} scenes: {', '.join(c.name for c in s.scenes)})")
        return
    if out is None:
        raise click.UsageError("missing argument OUT")
    if only and not suite:
        raise click.UsageError("--only selects scenes of a --suite")
    if suite and config_file:
        raise click.UsageError("give --suite or --config, not both")
    over: dict = {}

    def put(section: str | None, key: str, value) -> None:
        if value is None:
            return
        (over.setdefault(section, {}) if section else over)[key] = value

    if crop is not None:
        from plantbench.data.card import normalise_crop

        crop = normalise_crop(crop) or crop
    put("plant", "crop", crop)
    put("plant", "growth", growth)
    if wind is not None:
        put("wind", "amplitude", resolve_wind(wind, WIND_LEVELS, "--wind"))
    put(None, "seed", seed)
    wh = _size(size)
    if wh:
        put("render", "width", wh[0])
        put("render", "height", wh[1])
    put("flight", "views_per_circle", views_per_circle)
    put("flight", "novel_views", novel_views)
    put("render", "spp", spp)
    put("render", "points", points)
    put("render", "variant", variant)
    put("markers", "layout", marker_layout)
    put("markers", "size_m", marker_size)
    put("wind", "moving_leaves", _int_list(moving_leaves))
    put("wind", "moving_views", [v.strip() for v in moving_views.split(",") if v.strip()] if moving_views else None)
    put("wind", "downwash", downwash)
    put("flight", "jitter_position_m", jitter_pos)
    put("flight", "jitter_rotation_deg", jitter_rot)
    progress = sys.stderr.isatty()
    command = ["plantbench", "synth", *sys.argv[2:]] if len(sys.argv) > 1 else None
    if suite:
        if name:
            raise click.UsageError("--name applies to single scenes, not suites")
        chosen = load_suite(suite, over)
        if only:
            chosen = chosen.only([n.strip() for n in only.split(",") if n.strip()])
        results = render_suite(chosen, out, progress=progress, command=command)
    else:
        base = SceneConfig()
        if config_file:
            path = Path(config_file)
            try:
                table = tomllib.loads(path.read_text())
            except FileNotFoundError:
                raise UserError("no such config file", path=path, fix="give a TOML scene file") from None
            except tomllib.TOMLDecodeError as exc:
                raise UserError(f"invalid TOML ({exc})", path=path, fix="fix the syntax") from exc
            if "wind" in table and "amplitude" in table["wind"]:
                table["wind"]["amplitude"] = resolve_wind(table["wind"]["amplitude"], WIND_LEVELS, path)
            base = SceneConfig.from_dict(table, path)
        cfg = base.with_overrides({**over, **({"name": name} if name else {})})
        if not cfg.name:
            cfg = cfg.with_overrides({"name": Path(out).name})
        from plantbench.synth.scene import write_scene

        results = [write_scene(cfg, out, progress=progress, command=command)]
    for r in results:
        if r["status"] == "exists":
            click.echo(f"exists: {r['path']} (nothing to do)")
        else:
            t = r["timings"]
            n = sum(r["frames"][k] for k in ("canonical", "novel", "observed"))
            click.echo(f"written: {r['path']} ({n} frames with {r['variant']} in {t['total_s']:.1f} s, "
                       f"{r['points']['sparse']} sparse points)")
