"""Pretrained weight files the metrics and RAFT need: where each goes, where it comes from,
and a check of what is present. Nothing here downloads unless ``download`` is called.

Every file name follows the torch hub convention ``name-<hex>.ext``: ``<hex>`` is the first
hex digits of the file's SHA-256. ``verify`` checks exactly that prefix, as
``torch.hub.download_url_to_file(..., hash_prefix=...)`` does under ``check_hash=True``;
the full digests are not published, so no full hash is claimed here.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

from plantbench.errors import UserError

# torch.hub.HASH_REGEX (a test checks that the two agree).
HASH_REGEX = re.compile(r"-([a-f0-9]*)\.")


@dataclass(frozen=True)
class WeightFile:
    """One pretrained file: ``key`` names it in plantbench, ``used_by`` says what needs it."""

    key: str
    used_by: str
    filename: str
    url: str
    size_mb: float | None  # as torchvision's weight metadata states it; None where unpublished

    @property
    def sha256_prefix(self) -> str:
        """The SHA-256 prefix embedded in the file name (torch hub convention)."""
        match = HASH_REGEX.search(self.filename)
        return match.group(1) if match else ""


WEIGHTS: dict[str, WeightFile] = {w.key: w for w in (
    WeightFile("lpips-alex", "LPIPS (alex backbone, default)", "alexnet-owt-7be5be79.pth",
               "https://download.pytorch.org/models/alexnet-owt-7be5be79.pth", 233.1),
    WeightFile("lpips-vgg", "LPIPS (vgg backbone)", "vgg16-397923af.pth",
               "https://download.pytorch.org/models/vgg16-397923af.pth", 527.8),
    WeightFile("lpips-squeeze", "LPIPS (squeeze backbone)", "squeezenet1_1-b8a52dc0.pth",
               "https://download.pytorch.org/models/squeezenet1_1-b8a52dc0.pth", 4.7),
    WeightFile("inception", "FID and KID (Inception-v3, 2048 features)",
               "weights-inception-2015-12-05-6726825d.pth",
               "https://github.com/toshas/torch-fidelity/releases/download/v0.2.0/"
               "weights-inception-2015-12-05-6726825d.pth", None),
    WeightFile("raft-large", "RAFT optical flow (raft_large C_T_V1, the port of raft-things)",
               "raft_large_C_T_V1-22a6c225.pth",
               "https://download.pytorch.org/models/raft_large_C_T_V1-22a6c225.pth", 20.1),
)}

LPIPS_KEYS = {"alex": "lpips-alex", "vgg": "lpips-vgg", "squeeze": "lpips-squeeze"}


class MissingWeightsError(UserError):
    """A weight file is absent (or fails its check); the message names file, folder and URL."""

    def __init__(self, entry: WeightFile, path: Path, problem: str | None = None):
        self.entry = entry
        self.problem = problem or f"missing weights for {entry.used_by}"
        super().__init__(
            self.problem,
            path=path,
            fix=f"download {entry.url} into {path.parent} (or run `plantbench weights --download "
                f"--only {entry.key}`, or pass --weights-dir)",
        )

    @property
    def reason(self) -> str:
        """One line for run records: names the file and its URL, not this machine's folder."""
        return (f"{self.problem}: {self.entry.filename} (from {self.entry.url}) is not usable in the weights "
                f"folder; `plantbench weights` shows the folder, `plantbench weights --download --only "
                f"{self.entry.key}` fetches it")


def torch_hub_checkpoints() -> Path:
    """``$TORCH_HOME/hub/checkpoints`` with torch's fallbacks (``$XDG_CACHE_HOME/torch``,
    ``~/.cache/torch``), computed without importing torch."""
    home = os.environ.get("TORCH_HOME")
    if not home:
        home = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "torch")
    return Path(os.path.expanduser(home)) / "hub" / "checkpoints"


def weights_folder(weights_dir: str | Path | None = None) -> Path:
    """The folder weights are read from and downloaded to: ``weights_dir`` if given, else
    the torch hub checkpoint folder."""
    return Path(weights_dir) if weights_dir is not None else torch_hub_checkpoints()


def expected_path(key: str, weights_dir: str | Path | None = None) -> Path:
    """Where the file of ``key`` is looked for."""
    return weights_folder(weights_dir) / entry_of(key).filename


def entry_of(key: str) -> WeightFile:
    if key not in WEIGHTS:
        raise UserError(f"unknown weights {key!r}", fix=f"use one of {', '.join(WEIGHTS)}")
    return WEIGHTS[key]


def sha256_of(path: Path, chunk: int = 1 << 22) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


_VERIFIED: dict[tuple[str, int, int], bool] = {}


def verify(key: str, path: Path) -> bool:
    """True when ``path`` exists and its SHA-256 starts with the prefix in the file name.
    Results are cached per process by (path, size, mtime)."""
    entry = entry_of(key)
    if not path.is_file():
        return False
    st = path.stat()
    cache_key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if cache_key not in _VERIFIED:
        _VERIFIED[cache_key] = sha256_of(path).startswith(entry.sha256_prefix)
    return _VERIFIED[cache_key]


def require(key: str, weights_dir: str | Path | None = None) -> Path:
    """The verified path of ``key``'s file, or MissingWeightsError (never downloads)."""
    entry = entry_of(key)
    path = expected_path(key, weights_dir)
    if not path.is_file():
        raise MissingWeightsError(entry, path)
    if not verify(key, path):
        raise MissingWeightsError(
            entry, path, f"SHA-256 of the file does not start with {entry.sha256_prefix} (corrupt or wrong file)")
    return path


@dataclass(frozen=True)
class WeightStatus:
    entry: WeightFile
    path: Path
    state: str  # "ok" | "missing" | "bad-hash"


def status(weights_dir: str | Path | None = None, keys: list[str] | None = None) -> list[WeightStatus]:
    """The state of each weight file (hashing the ones present)."""
    rows = []
    for key in keys or list(WEIGHTS):
        entry = entry_of(key)
        path = expected_path(key, weights_dir)
        state = "missing" if not path.is_file() else ("ok" if verify(key, path) else "bad-hash")
        rows.append(WeightStatus(entry, path, state))
    return rows


def download(key: str, weights_dir: str | Path | None = None, *, url: str | None = None,
             timeout_s: float = 60.0) -> Path:
    """Fetch ``key``'s file with urllib into the weights folder: stream to a temporary name in
    the same folder, check the SHA-256 prefix, then rename atomically. ``url`` overrides the
    registry's address (a mirror, or a ``file://`` URL)."""
    import urllib.error
    import urllib.request

    entry = entry_of(key)
    dest = expected_path(key, weights_dir)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.part-{os.getpid()}")
    source = url or entry.url
    h = hashlib.sha256()
    try:
        try:
            with urllib.request.urlopen(source, timeout=timeout_s) as resp, open(tmp, "wb") as out:
                while block := resp.read(1 << 20):
                    h.update(block)
                    out.write(block)
        except (urllib.error.URLError, OSError, TimeoutError) as err:
            raise UserError(f"cannot download {source} ({err})", path=dest,
                            fix=f"fetch it on a machine with a network and copy it to {dest}") from err
        digest = h.hexdigest()
        if not digest.startswith(entry.sha256_prefix):
            raise UserError(f"downloaded file has SHA-256 {digest[:16]}..., expected prefix {entry.sha256_prefix}",
                            path=dest, fix=f"retry, or fetch {entry.url} by hand")
        os.replace(tmp, dest)
    finally:
        tmp.unlink(missing_ok=True)  # nothing half-written stays behind (a no-op after the rename)
    return dest
