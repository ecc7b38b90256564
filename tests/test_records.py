"""Run records: schema, atomic JSON I/O, record states, scene checksums and provenance."""

from __future__ import annotations

import copy
import json
import math
import os

import numpy as np
import pytest
from record_samples import sample_record

from colmap_scenes import make_scene
from plantbench.bench import provenance, records
from plantbench.data.layout import load_scene
from plantbench.errors import UserError


def test_roundtrip_is_exact(tmp_path):
    rec = sample_record(scene="sugar_beet/plant03/2024-07-12", seed=3, iteration=7)
    path = records.record_path(tmp_path, rec["label"], rec["scene"]["id"], 3, 7)
    assert path == tmp_path / "records" / "GS" / "sugar_beet__plant03__2024-07-12" / "seed3-iter0007.json"
    records.write_record(rec, path)
    assert records.read_record(path) == rec
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary file left


def test_schema_file_is_a_valid_json_schema():
    from jsonschema import Draft7Validator

    Draft7Validator.check_schema(records.schema())


def reference_valid(record) -> bool:
    """The reference implementation (jsonschema) on the same schema."""
    from jsonschema import Draft7Validator

    return Draft7Validator(records.schema()).is_valid(record)


@pytest.mark.parametrize(("mutate", "where"), [
    (lambda r: r.pop("scene"), "(top level)"),
    (lambda r: r.update(schema_version=2), "schema_version"),
    (lambda r: r["scene"].update(checksum="md5:abc"), "scene/checksum"),
    (lambda r: r["splits"]["input"]["views"][0].update(psnr_warped="high"), "splits/input/views/0/psnr_warped"),
    (lambda r: r["splits"].update(test={}), "splits"),
    (lambda r: r.update(iteration=-1), "iteration"),
    (lambda r: r.update(extra=1), "(top level)"),
    (lambda r: r["splits"]["input"].update(views=[]), "splits/input/views"),
    (lambda r: r["method"].update(config_hash="XYZ"), "method/config_hash"),
    (lambda r: r["timings"].update(render_s=-1.0), "timings/render_s"),
    (lambda r: r["environment"]["git"].update(revision=3), "environment/git/revision"),
])
def test_invalid_records_are_rejected_and_not_written(tmp_path, mutate, where):
    rec = sample_record()
    assert records.validation_errors(rec) == [] and reference_valid(rec)
    mutate(rec)
    errors = records.validation_errors(rec)
    assert errors and errors[0].startswith(where), errors
    assert not reference_valid(rec)  # fastjsonschema and jsonschema agree
    path = tmp_path / "r.json"
    with pytest.raises(UserError, match="not a valid run record") as err:
        records.write_record(rec, path)
    assert str(err.value).startswith(f"{path}: ")
    assert list(tmp_path.iterdir()) == []


def test_jsonable_turns_nan_and_numpy_into_plain_json(tmp_path):
    rec = sample_record()
    rec["splits"]["input"]["views"][0]["psnr_warped"] = np.float32(math.nan)
    rec["splits"]["input"]["mean"]["psnr_direct"] = np.float64(25.5)
    rec["seed"] = np.int64(4)
    path = records.write_record(rec, tmp_path / "r.json")
    back = records.read_record(path)
    assert back["splits"]["input"]["views"][0]["psnr_warped"] is None
    assert back["splits"]["input"]["mean"]["psnr_direct"] == 25.5 and back["seed"] == 4
    assert "NaN" not in path.read_text()


def test_read_errors_name_the_file(tmp_path):
    bad = tmp_path / "seed0.json"
    bad.write_text('{"schema": "plantbench/run-record", ')
    with pytest.raises(UserError, match="cannot read JSON") as err:
        records.read_record(bad)
    assert str(err.value).startswith(str(bad))
    other = tmp_path / "other.json"
    other.write_text('{"a": 1}')
    with pytest.raises(UserError, match="not a run record"):
        records.read_record(other)
    old = tmp_path / "old.json"
    old.write_text(json.dumps({**sample_record(), "schema_version": 0}))
    with pytest.raises(UserError, match="schema version 0"):
        records.read_record(old)


def test_find_records_skips_other_json(tmp_path):
    a = records.write_record(sample_record(scene="a"), records.record_path(tmp_path, "GS", "a", 0))
    b = records.write_record(sample_record(scene="b"), records.record_path(tmp_path, "GS", "b", 1))
    records.write_json_atomic(tmp_path / "run.json", {"command": ["plantbench"]})
    records.write_json_atomic(tmp_path / "models" / "fit.json", {"complete": True})
    found = records.find_record_files([tmp_path, a])
    assert found == sorted([a.resolve(), b.resolve()])
    assert [r["scene"]["id"] for r in records.read_records([tmp_path])] == ["a", "b"]
    with pytest.raises(UserError, match="no such file or folder"):
        records.find_record_files([tmp_path / "nope"])


def test_record_state(tmp_path):
    rec = sample_record()
    path = tmp_path / "r.json"
    key = {"config_hash": rec["method"]["config_hash"], "scene_checksum": rec["scene"]["checksum"]}
    assert records.record_state(path, **key) == "missing"
    records.write_record(rec, path)
    assert records.record_state(path, **key) == "complete"
    assert records.record_state(path, **{**key, "config_hash": "f" * 16}) == "stale"
    assert records.record_state(path, **{**key, "scene_checksum": "sha256:" + "0" * 64}) == "stale"
    path.write_text(path.read_text()[:50])  # a torn file (not written by write_record) is redone
    assert records.record_state(path, **key) == "missing"


def test_config_hash_ignores_key_order():
    assert records.config_hash({"a": 1, "b": [1, 2]}) == records.config_hash({"b": [1, 2], "a": 1})
    assert records.config_hash({"a": 1}) != records.config_hash({"a": 2})
    assert len(records.config_hash({})) == 16


def test_slug():
    assert records.slug("GS+Ours") == "GS+Ours"
    assert records.slug("corn/plant 02/2024-07-12") == "corn__plant_02__2024-07-12"
    assert records.slug("../x") == "x"
    assert records.slug("") == "_"


def test_scene_checksum_is_cached_and_tracks_changes(tmp_path, monkeypatch):
    scene_dir = make_scene(tmp_path / "scene", model="PINHOLE", n_views=3, size=(64, 48), ext=".png")
    scene = load_scene(scene_dir)
    calls = []
    real = provenance.file_sha256
    monkeypatch.setattr(provenance, "file_sha256", lambda p: calls.append(p) or real(p))
    cache = provenance.HashCache(tmp_path / "cache.json")
    first, n_files = provenance.scene_checksum(scene, cache)
    model_files = [p for p in (scene_dir / "sparse" / "0").iterdir() if p.suffix == ".bin"]
    assert n_files == len(model_files) + 3 and len(calls) == n_files  # the model files + 3 images
    cache.save()
    calls.clear()
    again = provenance.scene_checksum(scene, provenance.HashCache(tmp_path / "cache.json"))
    assert again == (first, n_files) and calls == []
    img = scene_dir / "images" / "img_001.png"
    data = bytearray(img.read_bytes())
    data[-20] ^= 0xFF
    img.write_bytes(bytes(data))
    os.utime(img, ns=(1, 1))
    changed, _ = provenance.scene_checksum(scene, provenance.HashCache(tmp_path / "cache.json"))
    assert changed != first and [p.name for p in calls] == ["img_001.png"]
    (tmp_path / "cache.json").write_text("not json")
    assert provenance.scene_checksum(scene, provenance.HashCache(tmp_path / "cache.json"))[0] == changed


def test_provenance_tolerates_missing_git(tmp_path, monkeypatch):
    assert provenance.git_state(tmp_path) == {"revision": None, "dirty": None}
    monkeypatch.setenv("PATH", str(tmp_path))
    assert provenance.git_state() == {"revision": None, "dirty": None}


def test_command_line_names_no_paths():
    assert provenance.command_line(["/some/where/bin/plantbench", "eval", "gs"]) == ["plantbench", "eval", "gs"]
    versions = provenance.library_versions()
    assert versions["numpy"] == np.__version__ and versions["python"]


def test_record_copy_is_independent():
    a = sample_record()
    b = copy.deepcopy(a)
    b["splits"]["input"]["mean"]["psnr_warped"] = 0.0
    assert a != b
