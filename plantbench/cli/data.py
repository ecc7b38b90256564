"""Verbs on datasets: info, convert."""

from __future__ import annotations

import json

import click


@click.command(help="Print the dataset statistics of ROOT in the layout of the paper's Table I.")
@click.argument("root", type=click.Path(file_okay=False, path_type=str))
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output (with per-scene rows).")
def info(root: str, as_json: bool) -> None:
    from plantbench.data.stats import dataset_stats, format_table

    stats = dataset_stats(root)
    click.echo(json.dumps(stats, indent=2) if as_json else format_table(stats))


@click.command(help="Downscale SRC by --factor, undistort, crop to multiples of 8, and write DST "
                    "(images/ + sparse/0 with PINHOLE cameras, transforms.json, scene card).")
@click.argument("src", type=click.Path(path_type=str))
@click.argument("dst", type=click.Path(path_type=str))
@click.option("--factor", "-r", default="4", show_default=True, help="Integer downscale factor R.")
@click.option("--model-format", type=click.Choice(["bin", "txt", "both"]), default="bin", show_default=True,
              help="COLMAP model files to write into sparse/0.")
@click.option("--no-undistort", is_flag=True, help="Keep the distortion model (output is then not 3DGS-ready).")
@click.option("--no-nerfstudio", is_flag=True, help="Do not write transforms.json.")
@click.option("--decode", type=click.Choice(["auto", "reduced", "area"]), default="auto", show_default=True,
              help="JPEG decoding: libjpeg's reduced decode where it is within 40 dB of area resizing.")
@click.option("--workers", type=int, default=0, help="Parallel workers (0 = one per core).")
@click.option("--jpeg-quality", type=click.IntRange(1, 100), default=95, show_default=True)
def convert(src, dst, factor, model_format, no_undistort, no_nerfstudio, decode, workers, jpeg_quality) -> None:
    import sys

    from plantbench.data.convert import ConvertOptions, convert_scene, parse_factor

    opts = ConvertOptions(factor=parse_factor(factor), undistort=not no_undistort, model_format=model_format,
                          nerfstudio=not no_nerfstudio, decode=decode, workers=workers,
                          jpeg_quality=jpeg_quality)
    rec = convert_scene(src, dst, opts, progress=sys.stderr.isatty())
    psnr = rec.get("reduced_decode_psnr_db")
    probe = f", reduced-decode probe {psnr:.1f} dB" if psnr is not None else ""
    click.echo(f"{rec['status']}: {dst} ({rec['images']} images, factor {rec['factor']}, "
               f"decode {rec['decode']}{probe})")
