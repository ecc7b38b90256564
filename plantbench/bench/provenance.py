"""Provenance of a run: scene checksums (cached), library versions, git revision, command line."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from plantbench.core.scene import Scene

_VERSIONED = ("plantbench", "numpy", "scipy", "torch", "torchvision", "torchmetrics", "pycolmap",
              "opencv-python-headless", "scikit-image", "pillow", "mitsuba", "pandas", "jsonschema")
_CHUNK = 1 << 20


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


class HashCache:
    """File hashes keyed by (resolved path, size, mtime_ns), kept in a JSON file between runs.

    A file whose size or modification time changed is hashed again. ``path=None`` keeps the
    cache in memory only.
    """

    def __init__(self, path: str | Path | None = None):
        self.path = Path(path) if path is not None else None
        self._entries: dict[str, list] = {}
        self._dirty = False
        if self.path is not None and self.path.is_file():
            try:
                self._entries = dict(json.loads(self.path.read_text()))
            except (OSError, ValueError, TypeError):
                self._entries = {}  # a broken cache is rebuilt, never trusted

    def sha256(self, path: Path) -> str:
        key = str(Path(path).resolve())
        st = os.stat(key)
        hit = self._entries.get(key)
        if hit is not None and hit[0] == st.st_size and hit[1] == st.st_mtime_ns:
            return hit[2]
        digest = file_sha256(Path(key))
        self._entries[key] = [st.st_size, st.st_mtime_ns, digest]
        self._dirty = True
        return digest

    def save(self) -> None:
        if self.path is None or not self._dirty:
            return
        from plantbench.bench.records import write_json_atomic

        write_json_atomic(self.path, self._entries)
        self._dirty = False


def scene_files(scene: Scene) -> list[tuple[str, Path]]:
    """(name, path) of every file a scene's scores depend on, sorted by name.

    The COLMAP model files, the images of registered views, the scene card and views.csv, and
    everything under ``gt/`` (synthetic ground truth). Names are relative to the scene folder
    (images: ``images/<view name>``).
    """
    from plantbench.data.layout import sparse_dir

    root = Path(scene.root)
    files: dict[str, Path] = {}
    sdir = sparse_dir(root)
    if sdir is not None:
        for p in sorted(sdir.iterdir()):
            if p.is_file() and p.suffix in (".bin", ".txt"):
                files[p.relative_to(root).as_posix()] = p
    for v in scene.views:
        files[f"images/{v.name}"] = scene.image_path(v)
    for extra in ("scene.toml", "views.csv"):
        if (root / extra).is_file():
            files[extra] = root / extra
    gt = root / "gt"
    if gt.is_dir():
        for p in sorted(gt.rglob("*")):
            if p.is_file():
                files[p.relative_to(root).as_posix()] = p
    return sorted(files.items())


def scene_checksum(scene: Scene, cache: HashCache | None = None) -> tuple[str, int]:
    """('sha256:<hex>', number of files) over the names and hashes of ``scene_files``."""
    cache = cache or HashCache()
    h = hashlib.sha256()
    files = scene_files(scene)
    for name, path in files:
        h.update(f"{name}\t{cache.sha256(path)}\n".encode())
    return f"sha256:{h.hexdigest()}", len(files)


def library_versions() -> dict[str, str | None]:
    """Installed versions of the libraries that shape the numbers (None: not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {"python": sys.version.split()[0]}
    for name in _VERSIONED:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def git_state(cwd: str | Path | None = None) -> dict:
    """{'revision': HEAD's hash or None, 'dirty': uncommitted changes to tracked files or None}.

    Runs ``git`` in the folder of the plantbench sources (or ``cwd``); no git, or not a
    repository, gives None values.
    """
    cwd = Path(cwd) if cwd is not None else Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                             timeout=10, check=False)
        if rev.returncode != 0:
            return {"revision": None, "dirty": None}
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                                capture_output=True, text=True, timeout=30, check=False)
        dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
        return {"revision": rev.stdout.strip(), "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return {"revision": None, "dirty": None}


def command_line(argv: list[str] | None = None) -> list[str]:
    """The command line, its program reduced to its base name (records name no machine paths)."""
    argv = list(sys.argv if argv is None else argv)
    if argv:
        argv[0] = Path(argv[0]).name
    return argv


@dataclass
class RunContext:
    """What every record of one invocation shares: command line, versions, hardware, git."""

    command: list[str]
    versions: dict
    hardware: dict
    git: dict
    started: float = field(default_factory=time.time)

    @classmethod
    def collect(cls, command: list[str] | None = None) -> RunContext:
        from plantbench.bench.method import hardware

        return cls(command=command_line(command), versions=library_versions(), hardware=hardware(),
                   git=git_state())

    def environment(self) -> dict:
        return {"versions": self.versions, "hardware": self.hardware, "git": self.git}
