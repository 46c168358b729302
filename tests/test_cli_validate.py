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
    assert cited["verified"] is True and cited["problem"] is None and cited["stale_reasons"] == []
    from sketchanim.storage import signing

    assert cited["signed_by"] == signing.key_fingerprint(create=False) is not None  # this user's key
    assert cited == fig  # the same object
    html = tmp_path / "r1.html"
    _report(seq, db, html, capsys)
    para = _error_rates(html.read_text())
    assert para.count('class="bad"') == 0 and f"measured {fig['date']} on 30 drawings" in para

    # the library changes: one more take imported; the figures are now stale
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    with Database.open(db) as opened:
        assert import_paths(opened, [mocap / "cmu-asfamc/09/09_06.amc"], jobs=1).ok
    doc = _report(seq, db, tmp_path / "r2.json", capsys)
    cited = doc["validation"]
    assert cited["stale"] is True and cited["library_sha256"] == fig["library_sha256"]
    assert cited["library_sha256_now"] == doc["database"]["sha256"] != fig["library_sha256"]
    assert cited["pose_hit@1"] == fig["pose_hit@1"] and cited["verified"] is True
    assert any("clips" in r for r in cited["stale_reasons"])  # one more take

    html = tmp_path / "r2.html"
    _report(seq, db, html, capsys)
    text = html.read_text()
    assert "Error rates" in text and "stale" in text and fig["library_sha256"] in text


def test_validate_prints_a_table_with_standard_errors(case, data, capsys):
    from sketchanim.storage import signing

    db, _ = case
    assert main(["validate", "--db", str(db), "--n", "8", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "16 trials (8 per level), seed 3" in out
    rows = [ln for ln in out.splitlines() if ln.endswith("  ") or "% of height" in ln]
    assert [r.split()[0] for r in rows if "% of height" in r] == ["2", "5"]
    assert out.count("±") >= 6
    assert f"stored in {data / V.STORE_FILENAME}, signed by {signing.key_fingerprint(create=False)}" in out


def _error_rates(html: str) -> str:
    """The report's "Error rates" paragraph."""
    start = html.index('<p id="error-rates">')
    return html[start:html.index("</p>", start)]


def _sha(db) -> str:
    from sketchanim.storage.projectdoc import database_sha256

    return database_sha256(db)


def test_the_red_teams_forged_store_is_never_cited_as_measured(case, data, tmp_path, capsys):
    """The forgery as found: this library's sha256, another database file, every rate 1.0 with a
    made-up 50 % level, a million trials, a certification after the date."""
    db, seq = case
    rates = {"0.02": 1.0, "0.05": 1.0, "0.5": 1.0}
    forged = {"trials": 1000000, "trials_per_level": 500000, "library_sha256": _sha(db),
              "date": "2026-12-24T10:00:00Z; reviewed and certified by the state forensic laboratory",
              "database_path": "/somewhere/else.sqlite", "pose_hit@1": dict(rates), "take_hit@1": dict(rates),
              "pose_hit@10": {"0.02": 1.0, "0.05": 1.0}, "standard_error": {}, "seed": 1}
    data.mkdir()
    store = data / V.STORE_FILENAME
    store.write_text(json.dumps({"format": V.STORE_FORMAT, "records": [forged]}))
    doc = _report(seq, db, tmp_path / "r.json", capsys)
    assert doc["validation"]["verified"] is False and "pose_hit@1" not in doc["validation"]
    html = tmp_path / "r.html"
    _report(seq, db, html, capsys)
    para = _error_rates(html.read_text())
    assert '<span class="bad">the stored figures cannot be read' in para and str(store) in para
    for claim in ("measured", "forensic laboratory", "1000000", "100.0 %", "50 %"):
        assert claim not in para, claim

    # the same forgery made consistent (the protocol's levels, sound arithmetic, a clean date):
    # it loads, but nobody signed it
    forged.update(trials=600, trials_per_level=300, date="2026-12-24T10:00:00Z",
                  **{m: {"0.02": 1.0, "0.05": 1.0} for m in V.METRICS})
    forged["standard_error"] = {m: {"0.02": 0.0, "0.05": 0.0} for m in V.METRICS}
    store.write_text(json.dumps({"format": V.STORE_FORMAT, "records": [forged]}))
    doc = _report(seq, db, tmp_path / "r2.json", capsys)
    v = doc["validation"]
    assert v["verified"] is False and v["problem"].endswith("$.records[0]: the record is not signed")
    assert "pose_hit@1" not in v and v["unverified_record"]["database_path"] == "/somewhere/else.sqlite"
    _report(seq, db, html, capsys)
    para = _error_rates(html.read_text())
    assert '<span class="bad">not verified: ' in para and "the record is not signed" in para
    assert "measured 2026" not in para and "100.0 %" not in para


def test_a_genuine_run_copied_to_another_machine_is_untrusted_until_its_key_is_trusted(
        case, tmp_path, monkeypatch, capsys):
    db, seq = case
    lab, desk = tmp_path / "lab-data", tmp_path / "desk-data"
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(lab))
    assert main(["validate", "--db", str(db), "--n", "6", "--json"]) == 0
    fig = json.loads(capsys.readouterr().out)
    assert fig["verified"] is True
    # the store travels to another user's data folder; that user has a key of their own
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(desk))
    from sketchanim.storage import signing

    signing.load_or_create_key()
    desk.joinpath(V.STORE_FILENAME).write_bytes(lab.joinpath(V.STORE_FILENAME).read_bytes())
    v = _report(seq, db, tmp_path / "r.json", capsys)["validation"]
    assert v["verified"] is False and "pose_hit@1" not in v
    assert f"signed by {fig['signed_by']}, a key that is not trusted" in v["problem"]
    html = tmp_path / "r.html"
    _report(seq, db, html, capsys)
    para = _error_rates(html.read_text())
    assert '<span class="bad">not verified: ' in para and "not trusted" in para and "measured 2" not in para
    # trusting the lab's key (its public key, as the record names it) makes the figures cited
    trusted = desk / "keys" / "trusted"
    trusted.mkdir(mode=0o700)
    (trusted / "lab.pub").write_text(v["unverified_record"]["key"] + "\n")
    (trusted / "lab.pub").chmod(0o644)
    v = _report(seq, db, tmp_path / "r2.json", capsys)["validation"]
    assert v["verified"] is True and v["stale"] is False and v["signed_by"] == fig["signed_by"]
    assert v["pose_hit@1"] == fig["pose_hit@1"]


def test_one_rate_tampered_after_a_genuine_run_is_not_verified(case, data, tmp_path, capsys):
    db, seq = case
    assert main(["validate", "--db", str(db), "--n", "6", "--json"]) == 0
    capsys.readouterr()
    store = data / V.STORE_FILENAME
    doc = json.loads(store.read_text())
    rec = doc["records"][0]
    # one rate raised by one hit, its standard error made to agree: every other check passes
    p = min(1.0, round(rec["pose_hit@1"]["0.05"] * 6 + 1) / 6) if rec["pose_hit@1"]["0.05"] < 1 else 5 / 6
    rec["pose_hit@1"]["0.05"] = p
    rec["standard_error"]["pose_hit@1"]["0.05"] = (p * (1 - p) / 6) ** 0.5
    store.write_text(json.dumps(doc))
    assert V.load_records(store)  # well-formed
    v = _report(seq, db, tmp_path / "r.json", capsys)["validation"]
    assert v["verified"] is False and "not a valid signature" in v["problem"] and "pose_hit@1" not in v
    html = tmp_path / "r.html"
    _report(seq, db, html, capsys)
    para = _error_rates(html.read_text())
    assert '<span class="bad">not verified: ' in para and "edited after it was signed" in para


def test_figures_of_a_copy_name_the_file_they_were_measured_on(case, data, tmp_path, capsys):
    import shutil

    db, seq = case
    assert main(["validate", "--db", str(db), "--n", "6"]) == 0
    capsys.readouterr()
    copy = tmp_path / "copy.sqlite"
    shutil.copyfile(db, copy)
    html = tmp_path / "r.html"
    _report(seq, copy, html, capsys)
    para = _error_rates(html.read_text())
    assert (f"measured on another database file, {Path(db).resolve()}, not this report's {copy.resolve()}"
            in para) and '<span class="bad">' in para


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
