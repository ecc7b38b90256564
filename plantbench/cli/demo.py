"""`plantbench demo`: the benchmark end to end on the built-in tiny synthetic scene."""

from __future__ import annotations

import click


@click.command(help="Render the tiny synthetic scene, fit GS and GS+Ours-M on it, score both (flow-warped, "
                    "direct and canonical metrics) and print the paper's Table II layout beside the reported rows. "
                    "Rerunning reuses everything already computed in OUT.")
@click.argument("out", type=click.Path(file_okay=False), default="demo-out")
@click.option("--iterations", "-M", type=int, default=2, show_default=True, help="+Ours outer iterations.")
@click.option("--preset", default="tiny", show_default=True, help="GS step-budget preset.")
@click.option("--steps", type=int, default=None, help="Override the GS step budget of the first fit.")
@click.option("--cold-start", is_flag=True, help="Retrain from scratch every iteration (the paper's procedure).")
def demo(out: str, iterations: int, preset: str, steps: int | None, cold_start: bool) -> None:
    from pathlib import Path

    from plantbench.bench.runner import EvalOptions, run_eval
    from plantbench.report import make_report
    from plantbench.synth.suites import render_suite

    out_dir = Path(out)
    click.echo(f"[1/4] synthetic scene (suite 'tiny') -> {out_dir / 'scenes'}")
    render_suite("tiny", out_dir / "scenes")
    scenes = sorted(p for p in (out_dir / "scenes").iterdir() if (p / "sparse").is_dir())
    runs = out_dir / "runs"
    options = EvalOptions(steps=steps)
    click.echo(f"[2/4] GS (preset {preset}) -> {runs}")
    # overwrite: records of an earlier demo with other settings are replaced, not an error
    _check(run_eval("gs", scenes, runs, config={"preset": preset}, options=options, overwrite=True))
    click.echo(f"[3/4] GS+Ours-{iterations} ({'cold restart' if cold_start else 'warm start'})")
    _check(run_eval("gs+imc", scenes, runs, options=options, label="GS+Ours (cold)" if cold_start else None,
                    config={"preset": preset, "iterations": iterations, "warm_start": not cold_start},
                    overwrite=True))
    click.echo("[4/4] scores")
    for mode, title in (("warped", "the paper's protocol: PSNR/SSIM/LPIPS flow-warped, FID direct"),
                        ("canonical", "against the canonical (motion-free) ground truth, no warping")):
        table, written = make_report([runs], out=out_dir / "report" / mode, formats=("md", "csv"), mode=mode,
                                     with_reported=mode == "warped", curves=mode == "warped")
        click.echo(f"\n## {title}\n")
        click.echo(table.render("md"))
    click.echo(f"\nreport files: {out_dir / 'report'}")


def _check(summary) -> None:
    from plantbench.errors import UserError

    if summary.failed:
        job, err = summary.failed[0]
        raise UserError(f"the run on {job.scene_dir} failed: {err.splitlines()[-1]}",
                        path=summary.out, fix="see the traceback in the run's log above; rerun to resume")
