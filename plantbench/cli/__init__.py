"""Command-line interface. Thin: each verb parses its arguments and calls one library function.

Verbs are loaded lazily (``COMMANDS`` maps a verb to ``module:attribute``), so that
``plantbench --help`` imports nothing heavy.
"""

from __future__ import annotations

import importlib
import sys

import click

from plantbench import __version__
from plantbench.errors import UserError

# verb -> "module:click_command"; add a line here to add a verb.
COMMANDS: dict[str, str] = {
    "info": "plantbench.cli.data:info",
    "convert": "plantbench.cli.data:convert",
    "demo": "plantbench.cli.demo:demo",
    "synth": "plantbench.cli.synth:synth",
    "weights": "plantbench.cli.metrics:weights",
    "eval": "plantbench.cli.eval:eval_cmd",
    "fit": "plantbench.cli.bench:fit",
    "render": "plantbench.cli.bench:render",
    "report": "plantbench.cli.eval:report_cmd",
}

HELP = {
    "info": "Print the dataset statistics (Table I) of a data root.",
    "convert": "Downscale, undistort and export a scene (COLMAP, 3DGS, nerfstudio).",
    "demo": "Run the benchmark end to end on the built-in tiny synthetic scene.",
    "synth": "Render synthetic moving-plant scenes with canonical ground truth (Mitsuba 3).",
    "weights": "List, check and download the weight files of LPIPS, FID/KID and RAFT.",
    "eval": "Fit a method on scenes x seeds, render, score; one run record per run (resumes).",
    "fit": "Fit one method (gs, external, ...) on one scene into a model folder (resumes).",
    "render": "Render the views of a scene from a model folder to PNG (and depth/alpha .npy).",
    "report": "Tables (md, LaTeX, CSV) and per-iteration curves from run records, beside the paper's.",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr = COMMANDS[name].split(":")
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, HELP.get(name, "")) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="plantbench")
def cli() -> None:
    """plantbench: canonical 3D reconstruction of plants from UAV images taken in wind."""


def main(argv: list[str] | None = None) -> None:
    """Entry point: user errors become one line on stderr and exit status 2."""
    try:
        cli.main(args=argv, prog_name="plantbench", standalone_mode=False)
    except UserError as err:
        click.echo(f"error: {err}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except click.exceptions.Exit as err:
        sys.exit(err.exit_code)
