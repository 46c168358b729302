"""LiveQuery: key poses to the query thread, the newest answer to the results, the log and the audit.

The library here is a stand-in that answers on the query thread with real QueryOutcome values
(and can be held by a gate); the key poses, results model and query log are the real ones.
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from sketchanim.app.models.keypose_model import KeyPoseSet  # noqa: E402
from sketchanim.app.models.query_log import QueryLog  # noqa: E402
from sketchanim.app.models.results_model import ResultsModel  # noqa: E402
from sketchanim.app.models.sketch_model import SketchModel  # noqa: E402
from sketchanim.core.match import MatchError  # noqa: E402
from sketchanim.storage.results import MatchResult, QueryOutcome  # noqa: E402


def answer(query, n: int = 4) -> QueryOutcome:
    """A ranked answer whose first clip id says how many key poses and curves were asked."""
    tag = 100 * len(query.poses) + 10 * query.n_curves
    rs = tuple(MatchResult(rank=i, clip_id=tag + i, source=f"/m/{tag + i}.bvh", name=f"c{tag + i}", frame=5 * i,
                           time=5 * i / 30.0, score=0.9 - 0.1 * i, azimuth_deg=0.0, elevation_deg=0.0, swap="none",
                           fps=30.0, n_frames=200, stature=1.7) for i in range(n))
    return QueryOutcome(rs, 3.0, 500)


class FakeLibrary:
    def __init__(self):
        self.asked = []
        self.gate = threading.Event()
        self.gate.set()
        self.fail: Exception | None = None  # raised by every query
        self.fails: list = []  # raised by the next queries, one each (None: answer)

    def query(self, query):
        self.gate.wait(10)
        self.asked.append(query)
        exc = self.fails.pop(0) if self.fails else self.fail
        if exc is not None:
            raise exc
        return answer(query)


def figure_strokes(seed: int = 0):
    from sketchanim.core.skeleton import CANONICAL
    from sketchanim.core.sketchgen import generate_sketch

    return [s.points for s in generate_sketch(CANONICAL.rest_positions(), np.random.default_rng(seed),
                                              canvas=(800, 600)).sketch.strokes]


@pytest.fixture
def live(qtbot):
    from sketchanim.app.controllers.live_query import LiveQuery

    lib = FakeLibrary()
    keyposes = KeyPoseSet(SketchModel((800, 600)))
    audit = []
    lq = LiveQuery(lib, keyposes, ResultsModel(), QueryLog(), lambda a, p: audit.append((a, p)), top_k=4)
    lq.fake, lq.audit_log = lib, audit
    lq.results_model.results_changed.connect(lq.previews_rendered)  # the previews "render" at once
    yield lq
    lq.stop()


def wait_shown(qtbot, lq):
    gen = lq.results_model.generation
    qtbot.waitUntil(lambda: lq.results_model.shown_generation == gen and not lq.runner.busy, timeout=10000)
    return gen


def test_no_pose_clears_with_the_prompt_and_asks_nothing(live):
    from sketchanim.app.controllers.live_query import DRAW_PROMPT

    assert live.request() is None
    assert live.results_model.message == DRAW_PROMPT and not live.fake.asked and not live.runner.busy


def test_every_stroke_asks_and_only_the_newest_answer_is_shown_logged_and_audited(qtbot, live):
    shown = []
    live.results_shown.connect(lambda g, ms: shown.append((g, ms)))
    live.fake.gate.clear()  # hold the query thread: the strokes pile up behind the first
    page = live.keyposes.current_model
    for pts in figure_strokes():
        page.add_stroke(pts)
    n_asked = live.results_model.generation
    assert n_asked >= 5  # one per stroke once the spine gives a pose
    live.fake.gate.set()
    gen = wait_shown(qtbot, live)
    assert gen == n_asked
    # the first (running when the others came) and the last were answered; those between were superseded
    assert len(live.fake.asked) == 2 and live.runner.n_superseded == n_asked - 2
    assert [g for g, _ in shown] == [gen]
    q = live.fake.asked[-1]
    assert q.top_k == 4 and len(q.poses) == 1 and q.sketches == tuple(live.keyposes.to_dicts(posed_only=True))
    assert live.outcome is not None and live.results_model.results == live.outcome.results
    # the log holds what was shown (the first answer was stale: a newer query had started)
    assert len(live.log) == 1 and live.log.sketches_of(0) == list(q.sketches)
    assert live.log.queries[0]["matches"] == live.outcome.document(0)
    (action, params), = live.audit_log
    assert action == "query.run" and params["generation"] == gen and params["query"] == 0
    assert params["n_results"] == 4 and params["top"] == live.outcome.results[0].record()
    assert "pelvis" in params["joints"] and params["n_curves"] == 0 and "poses" not in params
    st = live.last_latency_stamps
    assert st["pen_up"] <= st["submitted"] <= st["answered"] <= st["shown"]
    assert live.last_latency_ms == pytest.approx((st["shown"] - st["pen_up"]) * 1e3)


def test_a_curve_re_ranks_when_drawn_and_a_second_pose_makes_a_multipose_query(qtbot, live):
    page = live.keyposes.current_model
    for pts in figure_strokes():
        page.add_stroke(pts)
    wait_shown(qtbot, live)
    assert live.results_model.results[0].clip_id == 100
    page.set_curve_mode("motion")
    t = np.linspace(0, 0.3, 20)
    page.add_stroke(np.c_[350 + 150 * t, 200 - 80 * np.sin(6 * t), t, np.full_like(t, 0.5)])
    wait_shown(qtbot, live)
    assert live.fake.asked[-1].n_curves == 1 and live.results_model.results[0].clip_id == 110
    assert live.log.queries[-1]["curves"] == 1

    live.keyposes.add_pose(1.5)  # an empty page: the query is still the first pose's
    for pts in figure_strokes(5):
        live.keyposes.current_model.add_stroke(pts)
    wait_shown(qtbot, live)
    q = live.fake.asked[-1]
    assert [k.time for k in q.poses] == [0.0, 1.5] and live.results_model.results[0].clip_id == 210
    params = live.audit_log[-1][1]
    assert [p["time"] for p in params["poses"]] == [0.0, 1.5] and [p["curves"] for p in params["poses"]] == [1, 0]
    i = params["query"]
    assert [d["time"] for d in live.log.sketches_of(i)] == [0.0, 1.5]
    # the first page's sketch was stored once, though three queries named it
    assert live.log.queries[i]["sketches"][0] == live.log.queries[i - 1]["sketches"][0]


def test_link_names_the_logged_query_and_rank(qtbot, live):
    page = live.keyposes.current_model
    for pts in figure_strokes():
        page.add_stroke(pts)
    wait_shown(qtbot, live)
    first = live.results_model.results
    page.set_curve_mode("rotation")
    t = np.linspace(0, 0.3, 20)
    page.add_stroke(np.c_[400 + 40 * np.cos(9 * t), 300 + 40 * np.sin(9 * t), t, np.full_like(t, 0.5)])
    wait_shown(qtbot, live)
    n = len(live.log)
    assert live.link(live.results_model.results[2]) == {"query": n - 1, "result": 2}
    assert live.link(first[1]) == {"query": n - 2, "result": 1}  # the pose panel may still show an older one
    stranger = MatchResult(0, 999, "/x.bvh", "x", 0, 0.0, 0.5, 0.0, 0.0, "none", 30.0, 10, 1.7)
    assert live.link(stranger) is None


def test_failures_clear_or_report_and_stale_failures_are_ignored(qtbot, live):
    messages, errors = [], []
    live.message.connect(messages.append)
    live.error.connect(errors.append)
    page = live.keyposes.current_model
    live.fake.fail = MatchError("the pose has no bone to match")
    for pts in figure_strokes()[:1]:
        page.add_stroke(pts)
    qtbot.waitUntil(lambda: not live.runner.busy, timeout=10000)
    assert live.results_model.message == "No results yet: the pose has no bone to match"
    assert messages == ["the pose has no bone to match"] and errors == []
    live.fake.fail = RuntimeError("disk gone")
    live.request()
    qtbot.waitUntil(lambda: bool(errors), timeout=10000)
    assert errors == ["the query failed: RuntimeError: disk gone"]
    # a failure of a query a newer one has replaced says nothing
    live.fake.fail = None
    live.fake.fails = [RuntimeError("stale"), None]
    live.fake.gate.clear()
    live.request()
    gen = live.request()
    live.fake.gate.set()
    qtbot.waitUntil(lambda: live.results_model.shown_generation == gen and not live.runner.busy, timeout=10000)
    assert len(errors) == 1 and len(live.log) == 1


def test_a_page_the_reconstruction_refuses_clears_with_its_reason(qtbot, live, monkeypatch):
    from sketchanim.core.sketchquery import SketchQueryError

    def refuse(*a, **k):
        raise SketchQueryError("sketch 1: stroke 0 (spine): too short")

    monkeypatch.setattr(live.keyposes, "query", refuse)
    assert live.request() is None
    assert live.results_model.message == "No results yet: sketch 1: stroke 0 (spine): too short"
    assert not live.fake.asked


def test_each_page_is_reconstructed_once_per_stroke_and_the_query_is_as_built_from_scratch(qtbot, live,
                                                                                              monkeypatch):
    """At pen-up the page's model reconstructs its body (to draw the pose); the query asked
    right after finds that body (core.sketchquery keeps it) instead of reconstructing every
    page again on the UI thread, and is what a query built from the documents alone is."""
    import sketchanim.core.sketch as sk
    from sketchanim.core import sketchquery

    real, calls = sk.reconstruct, []

    def counted(strokes, **kw):
        calls.append(len(list(strokes)))
        return real(strokes, **kw)

    monkeypatch.setattr(sk, "reconstruct", counted)
    first = live.keyposes.current_model
    for pts in figure_strokes():
        first.add_stroke(pts)
    live.keyposes.add_pose(1.0)
    second = live.keyposes.current_model
    strokes = figure_strokes(4)
    for pts in strokes[:-1]:
        second.add_stroke(pts)
    wait_shown(qtbot, live)
    calls.clear()
    second.add_stroke(strokes[-1])  # pen-up on page 2 of 2: one reconstruction, the model's
    assert calls == [6], calls
    first.set_curve_mode("motion")
    t = np.linspace(0, 0.3, 20)
    first.add_stroke(np.c_[350 + 150 * t, 200 - 80 * np.sin(6 * t), t, np.full_like(t, 0.5)])
    assert calls == [6], calls  # a curve: no body is reconstructed, only the curve's features
    wait_shown(qtbot, live)
    asked = live.fake.asked[-1]
    assert len(asked.poses) == 2 and asked.n_curves == 1
    # the same as a query built from the documents with nothing kept
    monkeypatch.setattr(sketchquery, "_BODIES", sketchquery._Bodies(0))
    fresh = sketchquery.SketchQuery.from_sketches(live.keyposes.to_dicts(posed_only=True), 4)
    assert fresh.sketches == asked.sketches and [k.time for k in fresh.poses] == [k.time for k in asked.poses]
    for a, b in zip(asked.poses, fresh.poses):
        assert a.pose.to_dict() == b.pose.to_dict()
        assert len(a.motion) == len(b.motion) and len(a.rotation) == len(b.rotation)
        for ca, cb in zip(a.motion + a.rotation, b.motion + b.rotation):
            for f in dataclasses.fields(ca):
                x, y = getattr(ca, f.name), getattr(cb, f.name)
                assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y, f.name
    assert len(calls) == 3  # with nothing kept: both pages reconstructed again


def test_no_query_while_a_stroke_is_drawn(live):
    page = live.keyposes.current_model
    for pts in figure_strokes()[:3]:
        page.add_stroke(pts)
    g = live.results_model.generation
    page.begin_stroke(10.0, 10.0, 0.0)
    assert live.request() is None and live.results_model.generation == g
    page.cancel_stroke()
