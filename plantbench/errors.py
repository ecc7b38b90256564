"""One exception hierarchy. The CLI prints a UserError as one line and exits with status 2."""

from __future__ import annotations

from pathlib import Path


class PlantbenchError(Exception):
    """Base class of every error plantbench raises on purpose."""


class UserError(PlantbenchError):
    """Bad input from the user: names the offending file and how to fix it.

    ``str(err)`` is the one line the CLI prints: ``PATH: PROBLEM; FIX``.
    """

    def __init__(self, problem: str, *, path: str | Path | None = None, fix: str | None = None):
        self.path = Path(path) if path is not None else None
        self.problem = problem
        self.fix = fix
        parts = f"{self.path}: {problem}" if self.path is not None else problem
        if fix:
            parts += f"; {fix}"
        super().__init__(parts)
