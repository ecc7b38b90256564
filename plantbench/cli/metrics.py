"""Verb on metric weights: weights."""

from __future__ import annotations

import json

import click


@click.command(help="List the pretrained weight files (LPIPS backbones, FID's Inception, RAFT): where each goes, "
                    "its URL and SHA-256 prefix, and whether the file present passes its check. --download fetches "
                    "the missing ones (needs a network).")
@click.option("--weights-dir", type=click.Path(file_okay=False, path_type=str), default=None,
              help="Folder holding the files [default: $TORCH_HOME/hub/checkpoints].")
@click.option("--only", multiple=True, help="Restrict to these keys (repeatable), e.g. --only lpips-alex.")
@click.option("--download", is_flag=True, help="Download missing or corrupt files (checksum-checked, atomic).")
@click.option("--check", is_flag=True, help="Exit with status 1 unless every listed file is present and valid.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def weights(weights_dir, only, download, check, as_json) -> None:
    import sys

    from plantbench.metrics import weights as w

    keys = [w.entry_of(k).key for k in only] if only else list(w.WEIGHTS)
    if download:
        for row in w.status(weights_dir, keys):
            if row.state != "ok":
                click.echo(f"downloading {row.entry.url} -> {row.path}", err=True)
                w.download(row.entry.key, weights_dir)
    rows = w.status(weights_dir, keys)
    if as_json:
        click.echo(json.dumps([{"key": r.entry.key, "used_by": r.entry.used_by, "file": r.entry.filename,
                                "path": str(r.path), "url": r.entry.url, "sha256_prefix": r.entry.sha256_prefix,
                                "size_mb": r.entry.size_mb, "state": r.state} for r in rows], indent=2))
    else:
        click.echo(f"weights folder: {w.weights_folder(weights_dir)}")
        click.echo("checks: SHA-256 of each file must start with the hex digits in its name (torch hub check_hash)")
        for r in rows:
            size = f"{r.entry.size_mb:.1f} MB" if r.entry.size_mb else "size unpublished"
            click.echo(f"\n{r.entry.key:14s} {r.state.upper():8s} {r.entry.used_by}")
            click.echo(f"  file   {r.entry.filename} ({size}, sha256 prefix {r.entry.sha256_prefix})")
            click.echo(f"  path   {r.path}")
            click.echo(f"  url    {r.entry.url}")
    if check and any(r.state != "ok" for r in rows):
        sys.exit(1)
