"""Run records: one JSON file per (method label, scene, seed, outer iteration).

The schema lives beside this module (``run_record.schema.json``, JSON Schema draft-07); every
record is validated when it is written and when it is read. Records are written atomically
(temporary file in the same folder, then ``os.replace``), so a killed run leaves either a
complete record or none. See README, "Run records", for the fields.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import tempfile
from collections.abc import Iterable, Mapping
from functools import cache
from pathlib import Path

import numpy as np

from plantbench.errors import UserError

SCHEMA_ID = "plantbench/run-record"
SCHEMA_VERSION = 1
SCHEMA_FILE = Path(__file__).with_name("run_record.schema.json")
RECORDS_DIR = "records"


@cache
def schema() -> dict:
    """The run-record JSON Schema as a dict."""
    return json.loads(SCHEMA_FILE.read_text())


@cache
def _validator():
    """The schema compiled to Python by fastjsonschema (about 15x faster than jsonschema's
    interpreter on a 100-view record; the tests check both agree)."""
    import fastjsonschema

    return fastjsonschema.compile(schema())


def validation_errors(record: Mapping) -> list[str]:
    """Schema violations of ``record`` as 'location: message' lines (empty when valid; the
    first violation only)."""
    from fastjsonschema import JsonSchemaValueException

    try:
        _validator()(record)
    except JsonSchemaValueException as err:
        path = [str(p) for p in (err.path or [])][1:]  # drop the leading 'data'
        where = "/".join(path) or "(top level)"
        return [f"{where}: {err.message}"]
    return []


def validate(record: Mapping, path: str | Path | None = None) -> None:
    """Raise UserError naming ``path`` when ``record`` does not follow the schema."""
    errors = validation_errors(record)
    if errors:
        more = f" (+{len(errors) - 1} more)" if len(errors) > 1 else ""
        raise UserError(f"not a valid run record: {errors[0][:200]}{more}", path=path,
                        fix="delete the file and rerun `plantbench eval`, which rewrites it")


def jsonable(value):
    """Plain-JSON copy of ``value``: numpy scalars/arrays -> Python, NaN/inf -> None, paths -> str."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Path):
        return value.as_posix()
    if value is None or isinstance(value, bool | int | str):
        return value
    return str(value)


def config_hash(config: Mapping) -> str:
    """16 hex digits of the SHA-256 of the config's canonical JSON (sorted keys)."""
    text = json.dumps(jsonable(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def slug(text: str) -> str:
    """A file-name-safe form of a label or scene id ('/' becomes '__')."""
    s = re.sub(r"[^A-Za-z0-9._+=-]+", "_", text.replace("/", "__")).strip("._")
    return s or "_"


def record_path(out: str | Path, label: str, scene_id: str, seed: int, iteration: int | None = None) -> Path:
    """Where the record of one run lives: ``OUT/records/LABEL/SCENE/seedS[-iterIIII].json``."""
    name = f"seed{seed}" if iteration is None else f"seed{seed}-iter{iteration:04d}"
    return Path(out) / RECORDS_DIR / slug(label) / slug(scene_id) / f"{name}.json"


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_json_atomic(path: str | Path, data) -> Path:
    """Write ``data`` as indented JSON (no NaN) to ``path`` atomically."""
    return write_text_atomic(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def write_record(record: Mapping, path: str | Path) -> Path:
    """Validate ``record`` and write it atomically to ``path``."""
    data = jsonable(record)
    validate(data, path)
    return write_json_atomic(path, data)


def _load_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"cannot read JSON ({exc})", path=path,
                        fix="delete the file and rerun `plantbench eval`, which rewrites it") from exc


def is_record(data) -> bool:
    """Whether a parsed JSON document claims to be a run record (other JSON files are ignored)."""
    return isinstance(data, dict) and data.get("schema") == SCHEMA_ID


def read_record(path: str | Path) -> dict:
    """Read and validate one record file."""
    data = _load_json(Path(path))
    if not is_record(data):
        raise UserError(f"not a run record (its 'schema' is not {SCHEMA_ID!r})", path=path,
                        fix="pass a folder or file written by `plantbench eval`")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise UserError(f"run record schema version {data.get('schema_version')!r}; this plantbench reads "
                        f"version {SCHEMA_VERSION}", path=path, fix="rerun `plantbench eval` to rewrite it")
    validate(data, path)
    return data


def find_record_files(paths: Iterable[str | Path]) -> list[Path]:
    """Record files among ``paths`` (files, or folders searched recursively), sorted, deduplicated.

    JSON files that are not run records (``run.json``, ``fit.json``...) are left out.
    """
    found: dict[Path, None] = {}
    for p in map(Path, paths):
        if p.is_file():
            found[p.resolve()] = None
        elif p.is_dir():
            for f in sorted(p.rglob("*.json")):
                if not f.name.startswith(".") and f.is_file() and is_record(_load_json(f)):
                    found[f.resolve()] = None
        else:
            raise UserError("no such file or folder", path=p, fix="give folders written by `plantbench eval`")
    return sorted(found)


def read_records(paths: Iterable[str | Path]) -> list[dict]:
    """All records under ``paths`` (see ``find_record_files``), each validated."""
    return [read_record(f) for f in find_record_files(paths)]


def record_state(path: str | Path, *, config_hash: str, scene_checksum: str) -> str:
    """'missing', 'complete' or 'stale' (a valid record made with another config or scene data).

    A file that does not parse or validate counts as missing: it is rewritten.
    """
    path = Path(path)
    if not path.is_file():
        return "missing"
    try:
        data = read_record(path)
    except UserError:
        return "missing"
    if data["method"]["config_hash"] != config_hash or data["scene"]["checksum"] != scene_checksum:
        return "stale"
    return "complete"
