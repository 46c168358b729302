"""Every stated score is the result's own fit, and the order's reason is stated.

A loose drawing (best fit below 1 - ``expected_hits.GATE``) gets its results in expected-hit
order; to keep them sorted by ``score`` the shown score is the fit capped by the result above.
Checked on the starter library with a bow drawn loosely (every joint moved by about 12 cm): the
results are sorted by score, not by fit; each ``fit_score`` is what that frame scores alone at
its stated camera; the document carries ``fit_score`` only where it differs and ``ranking`` only
for that order, loads back and saves byte for byte; hostile values give one line naming the file
and the JSON path; ``verify`` passes on the true record and names a forged ``fit_score``; the
report and the window state the fit and why a result stands first.
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from _sketch_docs import loose_doc, strokes_doc
from sketchanim.app.models.results_model import ranking_reason, score_caption
from sketchanim.core import expected_hits as eh
from sketchanim.core import joint_fit as jf
from sketchanim.core.match.reference import errors_reference
from sketchanim.core.match.types import bone_vectors, elevation_prior, prepare_query
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.audit import save_project_logged
from sketchanim.storage.library import Library, build_starter_database
from sketchanim.storage.project import (
    DatabaseRef,
    Project,
    ProjectError,
    load_project,
    save_project,
    validate_matches,
)
from sketchanim.storage.results import MatchResult

from sketchanim import cli

FORMAT_FIELDS = {"clip_id", "source", "frame", "time", "score", "camera", "swap"}


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fit-score")
    db = build_starter_database(folder / "starter.sqlite")
    lib = Library(db, read_only=True)
    doc = loose_doc(lib)
    query = SketchQuery.from_sketches([doc], top_k=10)
    outcome = lib.query(query, engine="fast")  # verify asks again on the kernels, compiled by now
    yield folder, db, lib, doc, query, outcome
    lib.close()


def _fit_alone(lib, pose, r: MatchResult) -> float:
    """The joint-fit score S_p - beta x residual of the result's frame alone, seen from its camera."""
    body = lib.body_positions(r.clip_id)[r.frame]
    q = prepare_query(pose)
    az, el = np.radians([r.azimuth_deg]), np.radians([r.elevation_deg])
    raw, _ = errors_reference(bone_vectors(body[None]), q, az, el)
    sp = 1.0 - (raw / (math.pi * q.weight_sum) + elevation_prior(el))
    resid = jf.residuals(pose.points, pose.present, body[None], az, el, bool(pose.lr_known))
    return float(np.clip(jf.rerank_scores(sp, resid), 0.0, 1.0)[0])


def test_a_loose_drawings_results_are_sorted_by_score_and_each_states_its_own_fit(case):
    _, _, lib, _, query, o = case
    rs = o.results
    assert o.ranking == "expected_hits" and len(rs) == 10
    scores = np.array([r.score for r in rs])
    fits = np.array([r.fit for r in rs])
    assert 1.0 - fits.max() >= eh.GATE  # the drawing is loose: the gate is open
    assert np.all(np.diff(scores) <= 0)  # sorted by the shown score...
    assert np.any(np.diff(fits) > 1e-4)  # ...which is not the fit order
    assert np.all(fits >= scores) and np.sum(fits > scores + 1e-4) >= 2
    np.testing.assert_array_equal(scores, np.minimum.accumulate(fits))  # each fit capped by the one above
    assert rs[0].fit_score is None and rs[0].score < fits.max()  # the first is not the best fit
    for r in rs:  # every stated fit is what the frame scores alone, at its stated camera
        assert r.fit == pytest.approx(_fit_alone(lib, query.anchor.pose, r), abs=2e-5)
    n, m = rs[0].support
    assert m == eh.POOL and n > 1 and n >= max(r.support[0] for r in rs[1:])


def test_the_record_carries_fit_score_only_where_it_differs_and_the_ranking_only_for_that_order(case):
    _, _, lib, _, _, o = case
    d = o.document(0)
    assert d["ranking"] == "expected_hits" and list(d)[-1] == "results"
    for r, rec in zip(o.results, d["results"]):
        assert set(rec) - FORMAT_FIELDS == ({"fit_score"} if r.fit != r.score else set())
        assert rec.get("fit_score", rec["score"]) == r.fit and rec["score"] == r.score
    assert sum("fit_score" in rec for rec in d["results"]) >= 2
    kick = next(c for c in lib.clips() if c.name == "kick")
    exact = lib.query(SketchQuery.from_sketches([strokes_doc(lib.clip_positions(kick.id), 26, kick.fps)], top_k=10))
    de = exact.document(0)
    assert exact.ranking == "fit" and "ranking" not in de
    assert all(set(rec) <= FORMAT_FIELDS and r.fit_score in (None, r.score) for r, rec in zip(exact.results, de["results"]))


def test_the_document_reads_back_and_a_project_saves_back_byte_for_byte(case, tmp_path):
    _, db, lib, doc, _, o = case
    d = o.document(0)
    validate_matches(copy.deepcopy(d), "$", "m.json")
    clips = {c.id: c for c in lib.clips()}
    back = [MatchResult.from_record(rec, i, clips[rec["clip_id"]], d["ranking"]) for i, rec in enumerate(d["results"])]
    assert [b.record() for b in back] == d["results"]
    assert [(b.score, b.fit) for b in back] == [(r.score, r.fit) for r in o.results]
    proj = Project(sketches=(doc,), queries=({"sketches": [0], "matches": d},), database=DatabaseRef.of(db))
    p1 = save_project(tmp_path / "a.sketchanim", proj)
    loaded = load_project(p1)
    assert loaded.queries[0]["matches"] == d
    p2 = save_project(tmp_path / "b.sketchanim", loaded)
    assert p2.read_bytes() == p1.read_bytes()


@pytest.mark.parametrize("edit, where, says", [
    (lambda d, k: d["results"][k].update(fit_score="0.9"), "fit_score", "must be a finite number, got '0.9'"),
    (lambda d, k: d["results"][k].update(fit_score=float("nan")), "fit_score", "must be a finite number, got nan"),
    (lambda d, k: d["results"][k].update(fit_score=1.5), "fit_score", "must be in [0, 1], got 1.5"),
    (lambda d, k: d["results"][k].update(fit_score=d["results"][k]["score"] - 0.01), "fit_score",
     "is below the result's score"),
    (lambda d, k: d.pop("ranking"), "fit_score", "but the results are not in expected-hit order"),
    (lambda d, k: d.update(ranking="by hand"), None, "$.queries[0].matches.ranking: must be one of fit, expected_hits"),
])
def test_a_hostile_fit_score_or_ranking_is_one_line_naming_the_file_and_place(case, tmp_path, capsys, edit, where, says):
    _, db, _, doc, _, o = case
    d = o.document(0)
    k = next(i for i, rec in enumerate(d["results"]) if "fit_score" in rec)
    edit(d, k)
    proj = Project(sketches=(doc,), queries=({"sketches": [0], "matches": o.document(0)},), database=DatabaseRef.of(db))
    path = save_project(tmp_path / "p.sketchanim", proj)
    raw = json.loads(path.read_text(encoding="utf-8"))
    raw["queries"][0]["matches"] = d
    path.write_text(json.dumps(raw), encoding="utf-8")  # NaN written as the JSON extension Python reads
    place = f"$.queries[0].matches.results[{k}].{where}" if where else ""
    with pytest.raises(ProjectError) as exc:
        load_project(path)
    assert str(exc.value).startswith(f"{path}: {place}") and says in str(exc.value)
    code = cli.main(["verify", str(path), "--db", str(db)])
    out = capsys.readouterr()
    text = out.out + out.err
    assert code != 0 and "Traceback" not in text and says in text and str(path) in text


def _added(r: MatchResult, rank: int) -> Block:
    lo, hi = r.window()
    return Block(lo, hi, 0.0, r.fps, clip_id=r.clip_id, source=r.source, n_source_frames=r.n_frames,
                 info={"match_frame": r.frame, "query": 0, "result": rank})


@pytest.fixture(scope="module")
def signed_case(case, tmp_path_factory):
    """A project whose block was added from a result whose shown score is capped (its fit above it)."""
    _, db, _, doc, _, o = case
    rank = next(i for i, r in enumerate(o.results) if r.fit != r.score)
    proj = Project(sketches=(doc,), queries=({"sketches": [0], "matches": o.document(0)},), database=DatabaseRef.of(db))
    folder = tmp_path_factory.mktemp("fit-signed")
    path = save_project(folder / "base.sketchanim", proj.with_timeline(Timeline((_added(o.results[rank], rank),))))
    raw = json.loads(path.read_text(encoding="utf-8"))
    raw["database"]["path"] = str(db)
    return raw, rank


def _signed(tmp_path, raw):
    path = tmp_path / "p.sketchanim"
    path.write_text(json.dumps(raw), encoding="utf-8")
    save_project_logged(path, load_project(path))
    return path


def test_verify_passes_on_the_true_fit_and_names_a_forged_one(case, signed_case, tmp_path, capsys):
    _, db, *_ = case
    raw, rank = signed_case
    code = cli.main(["verify", str(_signed(tmp_path, raw)), "--db", str(db)])
    text = "".join(capsys.readouterr())
    assert code == 0, text
    evil = copy.deepcopy(raw)
    rec = evil["queries"][0]["matches"]["results"][rank]
    was = rec["fit_score"]
    rec["fit_score"] = min(1.0, was + 0.02)  # still above the shown score: only asking again shows it
    code = cli.main(["verify", str(_signed(tmp_path, evil)), "--db", str(db)])
    text = "".join(capsys.readouterr())
    assert code == 3 and "Traceback" not in text
    assert (f"query 0 does not reproduce: rank {rank} was clip {rec['clip_id']} frame {rec['frame']} "
            f"S={rec['score']:.3f} fit S={rec['fit_score']:.3f}, now fit S={was:.3f} "
            "(the recorded fit_score is not that frame's fit)") in text


def test_the_report_states_the_fit_and_the_order(case, signed_case, tmp_path, capsys):
    _, db, _, _, _, o = case
    raw, rank = signed_case
    path = _signed(tmp_path, raw)
    r = o.results[rank]
    for out in ("r.json", "r.html"):
        code = cli.main(["report", str(path), "--db", str(db), "--out", str(tmp_path / out), "--no-render"])
        text = "".join(capsys.readouterr())
        assert code == 0 and "Traceback" not in text, text
    fb = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))["blocks"][0]["found_by"]
    assert (fb["rank"], fb["score"], fb["fit_score"], fb["ranking"]) == (rank, r.score, r.fit, "expected_hits")
    assert [c.get("fit_score") for c in fb["candidates"]] == [x.fit_score if x.fit != x.score else None
                                                              for i, x in enumerate(o.results) if i != rank]
    page = (tmp_path / "r.html").read_text(encoding="utf-8").replace("&#61;", "=")
    nd = 3 if f"{r.fit:.3f}" != f"{r.score:.3f}" else 5  # enough digits to read the cap
    assert (f"result rank {rank} of 10 (0 = first in expected-hit order), fit S = {r.fit:.{nd}f} "
            f"(shown S = {r.score:.{nd}f}, capped by the result ranked above it)") in page
    assert f"q0#{rank} f{r.frame} fit S={r.fit:.{nd}f} (shown S={r.score:.{nd}f}" in page
    assert page.count("Query 0's results are in expected-hit order, not best fit first") == 1
    assert "<th>fit S</th><th>shown S</th>" in page


def test_the_window_shows_the_fit_and_says_why_a_result_stands_first(case):
    *_, o = case
    first, capped = o.results[0], next(r for r in o.results if r.fit != r.score)
    assert score_caption(capped) == f"fit S {capped.fit:.3f}" and capped.fit > capped.score
    n, m = first.support
    assert ranking_reason(first, o.ranking) == (
        f"Ranked by agreement: {n} of the {m} best-fitting matches lie within 4 % of stature of this pose "
        f"(its own fit S {first.fit:.3f}).")
    nd = 3 if f"{capped.fit:.3f}" != f"{capped.score:.3f}" else 5
    assert (f"(its own fit S {capped.fit:.{nd}f}; listed at S {capped.score:.{nd}f}, capped by the result ranked "
            "above it).") in ranking_reason(capped, o.ranking)
    assert ranking_reason(first, "fit") == ""
    stored = MatchResult.from_record(capped.record(), capped.rank, None, "expected_hits")  # a project's: no support
    assert stored.support is None and ranking_reason(stored, "expected_hits").startswith(
        "Ranked by agreement of the close matches (within 4 % of stature), not by best fit")


def test_the_query_table_names_the_order_and_gives_each_fit(case):
    from sketchanim.commands import query_table

    _, _, _, _, _, o = case
    text = query_table.render(o.document(0), o).splitlines()
    assert text[1].startswith("ordered by agreement")
    cols = text[2].split()
    assert cols[:3] == ["rank", "score", "fit"]
    for line, r in zip(text[3:], o.results):
        rank, score, fit = line.split()[:3]
        assert (int(rank), float(score), float(fit)) == (r.rank + 1, round(r.score, 3), round(r.fit, 3))


def test_a_query_the_reference_answered_verifies_on_the_reference(case, tmp_path, capsys):
    # the reference's float64 cameras put this loose drawing's near ties the other way round
    # from the kernels': asked again on the kernels it would "not reproduce"
    _, db, lib, doc, query, fast = case
    ref = lib.query(query, engine="reference")
    assert [(r.clip_id, r.frame) for r in ref.results[:1]] != [(r.clip_id, r.frame) for r in fast.results[:1]]
    d = ref.document(0)
    assert d["engine"] == "reference" and "engine" not in fast.document(0)
    proj = Project(sketches=(doc,), queries=({"sketches": [0], "matches": d},), database=DatabaseRef.of(db))
    path = save_project(tmp_path / "base.sketchanim", proj.with_timeline(Timeline((_added(ref.results[0], 0),))))
    raw = json.loads(path.read_text(encoding="utf-8"))
    raw["database"]["path"] = str(db)
    code = cli.main(["verify", str(_signed(tmp_path, raw)), "--db", str(db)])
    text = "".join(capsys.readouterr())
    assert code == 0, text
    raw["queries"][0]["matches"]["engine"] = "gpu"
    bad = tmp_path / "bad.sketchanim"
    bad.write_text(json.dumps(raw), encoding="utf-8")
    with pytest.raises(ProjectError, match=r"queries\[0\]\.matches\.engine.*must be fast or reference"):
        load_project(bad)
