"""Verbs ``eval`` (fit, render, score, write run records) and ``report`` (tables and curves)."""

from __future__ import annotations

import click

from plantbench.cli.bench import _settings
from plantbench.errors import UserError

_METRICS = ("psnr", "ssim", "lpips", "fid")
_MODES = ("warped", "warped_masked", "direct", "canonical")


class _Many(click.Option):
    """An option that takes one or more values after it (``--seeds 0 1 2``), and may repeat;
    ``_GreedyCommand`` spreads the values before click parses them."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("multiple", True)
        super().__init__(*args, **kwargs)


class _GreedyCommand(click.Command):
    """A command whose ``_Many`` options take every value up to the next ``-...`` argument:
    ``--seeds 0 1 2`` is read as ``--seeds 0 --seeds 1 --seeds 2`` (public click API only)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        greedy = {o for p in self.params if isinstance(p, _Many) for o in p.opts}
        out: list[str] = []
        i = 0
        while i < len(args):
            arg = args[i]
            out.append(arg)
            i += 1
            if arg == "--":
                out += args[i:]
                break
            if arg in greedy and i < len(args):
                out.append(args[i])
                i += 1
                while i < len(args) and not args[i].startswith("-"):
                    out += [arg, args[i]]
                    i += 1
        return super().parse_args(ctx, out)


def _command_of(ctx: click.Context) -> list[str]:
    """The command line that reproduces this invocation: the verb, then every parameter that
    differs from its default (in declaration order)."""
    out = ["plantbench", ctx.info_name or "eval"]
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if isinstance(param, click.Argument):
            out += [str(v) for v in (value if isinstance(value, tuple | list) else (value,))]
            continue
        if value is None or value == param.default or value == () or value is False:
            continue
        flag = param.opts[0]
        if param.is_flag:
            out.append(flag)
        elif isinstance(value, tuple | list):
            out += [flag, *map(str, value)]
        else:
            out += [flag, str(value)]
    return out


def _split_csv(values: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(v.strip().lower() for item in values for v in item.split(",") if v.strip())


@click.command("eval", cls=_GreedyCommand)
@click.argument("method")
@click.option("--scenes", cls=_Many, required=True, metavar="PATH...",
              help="Scene folders or data roots (every scene under a root).")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder (records/, models/).")
@click.option("--seeds", cls=_Many, type=int, default=(0,), show_default=True, metavar="N...", help="Seeds.")
@click.option("--preset", default=None, help="The method's preset (passed as config key 'preset').")
@click.option("--set", "sets", cls=_Many, metavar="KEY=VALUE...", help="Method config overrides.")
@click.option("--steps", type=int, default=None, help="Override the method's step budget.")
@click.option("--label", default=None, help="Row name in tables (default: the method's label).")
@click.option("--flow", default=None, help="Flow backend for the warped metrics (default: the metrics' default).")
@click.option("--flow-downsample", type=int, default=1, show_default=True, help="Compute flow at 1/N size.")
@click.option("--metrics", cls=_Many, metavar="NAME...", help=f"Subset of {', '.join(_METRICS)} (default: all).")
@click.option("--splits", cls=_Many, metavar="SPLIT...", help="input and/or novel (default: both where present).")
@click.option("--weights-dir", type=click.Path(file_okay=False), default=None,
              help="Folder with LPIPS/FID weights (see `plantbench weights`).")
@click.option("--save-renders", is_flag=True, help="Keep the renders as PNG under OUT/renders.")
@click.option("--overwrite", is_flag=True, help="Replace records made with another config or other scene files.")
@click.option("--iterations", "-M", type=int, default=None,
              help="+Ours (METHOD+imc): outer iterations M (config key 'iterations').")
@click.option("--warm-start/--cold-start", default=None,
              help="+Ours: refit from the previous model with a reduced budget, or retrain from scratch "
                   "each iteration as the paper does (config key 'warm_start'; default warm).")
@click.pass_context
def eval_cmd(ctx, method, scenes, out, seeds, preset, sets, steps, label, flow, flow_downsample, metrics, splits,
             weights_dir, save_renders, overwrite, iterations, warm_start) -> None:
    """Fit METHOD on every scene x seed, render, score, and write one run record per run.

    Complete records in OUT are skipped, so running the same command again resumes.
    """
    import sys
    from pathlib import Path

    from plantbench.bench.runner import METRICS, SPLITS, EvalOptions, run_eval

    metrics = _split_csv(metrics) or METRICS
    bad = sorted(set(metrics) - set(_METRICS))
    if bad:
        raise UserError(f"unknown metric(s) {', '.join(bad)}", fix=f"use {', '.join(_METRICS)}")
    splits = _split_csv(splits) or SPLITS
    if flow_downsample < 1:
        raise UserError("--flow-downsample must be >= 1", fix="pass 1 (full size), 2, 4, ...")
    config = _settings(sets)
    if preset is not None:
        config["preset"] = preset
    if iterations is not None:
        config["iterations"] = iterations
    if warm_start is not None:
        config["warm_start"] = warm_start
    options = EvalOptions(metrics=tuple(metrics), flow=flow, flow_downsample=flow_downsample,
                          weights_dir=Path(weights_dir) if weights_dir else None, splits=tuple(splits),
                          steps=steps, save_renders=save_renders)
    summary = run_eval(method, scenes, out, seeds=seeds, config=config, label=label, preset=preset,
                       options=options, overwrite=overwrite, command=_command_of(ctx))
    click.echo(f"{len(summary.written)} record(s) written, {len(summary.skipped)} already complete, "
               f"{len(summary.failed)} failed -> {Path(out) / 'records'}")
    for job, err in summary.failed:
        click.echo(f"failed: {job.scene_dir} seed {job.seed}: {err.splitlines()[0]}", err=True)
    if summary.failed:
        sys.exit(1)


@click.command("report")
@click.argument("records", nargs=-1, required=True, type=click.Path(exists=True))
@click.option("--format", "formats", type=click.Choice(["md", "latex", "csv"]), multiple=True,
              help="Table format(s); repeat for several (default: md).")
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Write table.* and curves.* here (default: print the table).")
@click.option("--mode", type=click.Choice(_MODES), default="warped", show_default=True,
              help="warped: the paper's protocol (PSNR/SSIM/LPIPS flow-warped, FID direct).")
@click.option("--split", type=click.Choice(["input", "novel"]), default="input", show_default=True)
@click.option("--iterations", default="last", show_default=True,
              help="Iterations of iterative methods to tabulate: last, all, or e.g. 0,10,100.")
@click.option("--average", type=click.Choice(["scenes", "views"]), default="scenes", show_default=True,
              help="Mean of per-run means, or mean over all views pooled.")
@click.option("--reported", "reported_dir", type=click.Path(exists=True, file_okay=False), default=None,
              help="Folder with the paper's reported numbers (default: leaderboard/reported).")
@click.option("--no-reported", is_flag=True, help="Leave the paper's reported rows and curves out.")
@click.option("--no-curves", is_flag=True, help="Do not draw the per-iteration curves.")
def report_cmd(records, formats, out, mode, split, iterations, average, reported_dir, no_reported, no_curves) -> None:
    """Tabulate run records in RECORDS (folders or files) like the paper's Table II."""
    from plantbench.report import make_report

    formats = formats or ("md",)
    table, written = make_report(records, out=out, formats=formats, mode=mode, split=split, iterations=iterations,
                                 average=average, reported_dir=reported_dir, with_reported=not no_reported,
                                 curves=not no_curves)
    if out is None:
        for fmt in formats:
            click.echo(table.render(fmt), nl=False)
    else:
        for path in written:
            click.echo(str(path))
