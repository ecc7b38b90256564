"""Command templates -> argument lists, and running them without a shell.

A template is split with ``shlex.split`` first; placeholders ``${name}`` are then replaced
inside each argument, so a value with spaces, quotes or ``;`` stays one argument and is never
interpreted by a shell.
"""

from __future__ import annotations

import re
import shlex
import subprocess
from collections.abc import Mapping
from pathlib import Path

from plantbench.errors import UserError

_PLACEHOLDER = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")


def placeholders(template: str) -> set[str]:
    """Names of the ``${...}`` placeholders in a template."""
    return set(_PLACEHOLDER.findall(template))


def substitute(text: str, values: Mapping[str, object], what: str = "command") -> str:
    """Replace every ``${name}`` in ``text``; an unknown or unset name is a UserError."""
    def one(m: re.Match) -> str:
        key = m.group(1)
        if values.get(key) is None:
            known = ", ".join(f"${{{k}}}" for k, v in values.items() if v is not None)
            raise UserError(f"{what} uses ${{{key}}}, which has no value here (known: {known})",
                            fix=f"remove ${{{key}}} from the {what} or set {key} in the config")
        return str(values[key])

    return _PLACEHOLDER.sub(one, text)


def argv(template: str, values: Mapping[str, object], what: str = "command") -> list[str]:
    """``shlex.split(template)`` with placeholders substituted per argument."""
    try:
        parts = shlex.split(template)
    except ValueError as exc:
        raise UserError(f"cannot split the {what} {template!r} ({exc})",
                        fix="balance the quotes in the command line") from exc
    if not parts:
        raise UserError(f"the {what} is empty", fix="give a command line in the config")
    return [substitute(p, values, what) for p in parts]


def tail(path: Path, n_chars: int = 600) -> str:
    """The end of a log file on one line (lines joined with ' | ')."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    out = " | ".join(lines)
    return out if len(out) <= n_chars else "..." + out[-n_chars:]


def run(args: list[str], log_dir: Path, label: str, cwd: str | Path | None = None,
        timeout_s: float | None = None) -> None:
    """Run ``args`` (no shell); stdout/stderr go to ``log_dir/LABEL.stdout|stderr.log``. A
    failure is a UserError naming the stderr log and quoting its tail."""
    log_dir.mkdir(parents=True, exist_ok=True)
    out_path, err_path = log_dir / f"{label}.stdout.log", log_dir / f"{label}.stderr.log"
    with open(out_path, "wb") as out, open(err_path, "wb") as err:
        out.write(("$ " + shlex.join(args) + "\n").encode())
        out.flush()
        try:
            proc = subprocess.run(args, stdout=out, stderr=err, cwd=cwd, timeout=timeout_s, check=False)
        except FileNotFoundError as exc:
            raise UserError(f"{label} command: program {args[0]!r} not found", path=cwd,
                            fix="install the method or fix the config's command line") from exc
        except subprocess.TimeoutExpired as exc:
            raise UserError(f"{label} command ran past its {timeout_s:g} s timeout; stderr: {tail(err_path)}",
                            path=err_path, fix="raise timeout_s in the config") from exc
    if proc.returncode != 0:
        raise UserError(f"{label} command {args[0]!r} failed with exit status {proc.returncode}; "
                        f"stderr: {tail(err_path) or '(empty)'}", path=err_path,
                        fix="check the method's installation and the config's command line")
