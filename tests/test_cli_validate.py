"""``sketchanim validate``: measures the error rates on a library built from the shared data,
stores them, prints them (table, --json = a report's ``validation``); the report cites them,
says they are stale once the library changed, null before; bad input gets one line."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import _forensic as F
from sketchanim.cli import main
from sketchanim.storage import validation as V

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def data(tmp_path, monkeypatch):
    folder = tmp_path / "data"
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(folder))
    return folder


@pytest.fixture
def case(mocap, tmp_path):
    db, clips = F.make_library(mocap, tmp_path)
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(F.sequence_doc(clips)))
    return db, seq


def _report(seq, db, out, capsys) -> dict:
    assert main(["report", str(seq), "--db", str(db), "--out", str(out)]) == 0
    capsys.readouterr()
    return json.loads(out.read_text()) if out.suffix == ".json" else {}


def test_validate_stores_figures_that_reports_cite_then_call_stale(mocap, case, data, tmp_path, capsys):
    db, seq = case
    assert _report(seq, db, tmp_path / "r0.json", capsys)["validation"] is None  # never measured

    assert main(["validate", "--db", str(db), "--n", "15", "--json"]) == 0
    fig = json.loads(capsys.readouterr().out)
    assert fig["trials"] == 30 and fig["trials_per_level"] == 15 and fig["stale"] is False
    for m in ("pose_hit@1", "pose_hit@10", "take_hit@1"):
        assert set(fig[m]) == {"0.02", "0.05"} and all(0.0 <= p <= 1.0 for p in fig[m].values())
    assert fig["date"].endswith("Z") and len(fig["library_sha256"]) == 64
    assert (data / V.STORE_FILENAME).is_file()

    doc = _report(seq, db, tmp_path / "r1.json", capsys)
    assert fig["library_sha256"] == doc["database"]["sha256"]
    cited = doc["validation"]
    assert cited["stale"] is False and cited["database_path"] == str(Path(db).resolve())
    assert cited == fig  # the same object

    # the library changes: one more take imported; the figures are now stale
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    with Database.open(db) as opened:
        assert import_paths(opened, [mocap / "cmu-asfamc/09/09_06.amc"], jobs=1).ok
    doc = _report(seq, db, tmp_path / "r2.json", capsys)
    cited = doc["validation"]
    assert cited["stale"] is True and cited["library_sha256"] == fig["library_sha256"]
    assert cited["library_sha256_now"] == doc["database"]["sha256"] != fig["library_sha256"]
    assert cited["pose_hit@1"] == fig["pose_hit@1"]

    html = tmp_path / "r2.html"
    _report(seq, db, html, capsys)
    text = html.read_text()
    assert "Error rates" in text and "stale" in text and fig["library_sha256"] in text


def test_validate_prints_a_table_with_standard_errors(case, data, capsys):
    db, _ = case
    assert main(["validate", "--db", str(db), "--n", "8", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "16 trials (8 per level), seed 3" in out
    rows = [ln for ln in out.splitlines() if ln.endswith("  ") or "% of height" in ln]
    assert [r.split()[0] for r in rows if "% of height" in r] == ["2", "5"]
    assert out.count("±") >= 6 and f"stored in {data / V.STORE_FILENAME}" in out


def _cli(*args, env_data: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, SKETCHANIM_DATA_DIR=str(env_data))
    return subprocess.run([sys.executable, "-m", "sketchanim", "validate", *args], capture_output=True, text=True,
                          check=False, cwd=REPO, env=env, timeout=300)


def test_bad_arguments_and_databases_get_one_line(tmp_path):
    data = tmp_path / "data"
    r = _cli("--n", "0", env_data=data)
    assert r.returncode == 2 and "below 1" in r.stderr and "Traceback" not in r.stderr
    r = _cli("--n", "many", env_data=data)
    assert r.returncode == 2 and "not a whole number" in r.stderr
    missing = tmp_path / "none.sqlite"
    r = _cli("--db", str(missing), env_data=data)
    assert r.returncode == 1 and str(missing) in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not missing.exists()
    text = tmp_path / "notes.sqlite"
    text.write_text("not a database\n" * 100)
    r = _cli("--db", str(text), env_data=data)
    assert r.returncode == 1 and str(text) in r.stderr and "Traceback" not in r.stderr
    from sketchanim.storage.db import Database

    empty = tmp_path / "empty.sqlite"
    Database.open(empty).close()
    r = _cli("--db", str(empty), env_data=data)
    assert r.returncode == 1 and "no snapshots" in r.stderr and "Traceback" not in r.stderr
    assert not (data / V.STORE_FILENAME).exists()


def test_a_damaged_store_is_refused_before_measuring_and_kept(case, tmp_path):
    db, _ = case
    data = tmp_path / "data"
    data.mkdir()
    store = data / V.STORE_FILENAME
    store.write_text('{"format": "sketchanim.validation-store/1", "records": [{"trials": -4}]}')
    before = hashlib.sha256(store.read_bytes()).hexdigest()
    r = _cli("--db", str(db), "--n", "300", env_data=data)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"{store}: $.records[0].trials" in r.stderr and "move the file aside" in r.stderr
    assert "pose hit" not in r.stdout  # nothing was measured
    assert hashlib.sha256(store.read_bytes()).hexdigest() == before


def test_figures_that_cannot_be_stored_are_still_printed(case, data, monkeypatch, capsys):
    db, _ = case

    def full_disk(path, text):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(V, "atomic_write_text", full_disk)
    assert main(["validate", "--db", str(db), "--n", "5", "--json"]) == 1
    out, err = capsys.readouterr()
    assert json.loads(out)["trials"] == 10
    assert "No space left on device" in err and "were not stored" in err and len(err.strip().splitlines()) == 1
    assert not (data / V.STORE_FILENAME).exists()


def test_every_trial_is_asked_through_the_windows_query_path(case, data, monkeypatch, capsys):
    """Library.query with a one-pose SketchQuery (no curves, no clip filter, no engine levers),
    as the window asks: the figures are the window's, not a benchmark's."""
    from sketchanim.core.sketchquery import SketchQuery
    from sketchanim.storage.library import Library

    db, _ = case
    asked = []
    real = Library.query

    def spy(self, query, top_k=None, **kw):
        asked.append((query, top_k, kw))
        return real(self, query, top_k, **kw)

    monkeypatch.setattr(Library, "query", spy)
    assert main(["validate", "--db", str(db), "--n", "4", "--json"]) == 0
    capsys.readouterr()
    trials = asked[1:]  # the first is warm_up's throw-away query
    assert len(trials) == 8
    for q, top_k, kw in trials:
        assert isinstance(q, SketchQuery) and len(q.poses) == 1 and q.clip_ids is None
        assert q.top_k == V.TOP_K and top_k is None and kw == {}
        assert q.poses[0].motion == () and q.poses[0].rotation == ()
