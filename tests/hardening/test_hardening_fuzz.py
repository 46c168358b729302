"""Fuzzing the file readers with mutated real files (hypothesis, derandomized, bounded).

Seeds: the real files of ../shared/mocap cut to a few frames (see _mutate.py) and the
project's own fixtures and documents. Mutations: truncation, bit flips, deleted, duplicated
and moved lines, swapped tokens, hostile numbers (huge, NaN, inf, 400 digits), changed
channel and frame counts, junk bytes, other encodings and line endings. Every reader must give
a sensible document or its typed ValueError naming the file (and a line inside the file), within
the hypothesis deadline and a memory bound (see _oracles.py). The longer run is
bench/fuzz_long.py. Run with ``-s`` to see how many inputs each fuzzer tried.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _mutate import (  # noqa: E402  (tests/hardening on sys.path)
    N_OPS,
    POSE2D_DOC,
    PROJECT_DOC,
    SKETCH_DOC,
    asf_amc_seeds,
    bvh_seeds,
    json_mutate,
    mutate,
)
from _oracles import check_amc, check_asf, check_bvh, check_json, check_load  # noqa: E402
from _testdata import mocap_root  # noqa: E402  (tests/ on sys.path via tests/conftest.py)

_root = mocap_root()
MOCAP = _root if (_root / "MANIFEST.tsv").is_file() else None
BVH = bvh_seeds(MOCAP)
ASF_AMC = asf_amc_seeds(MOCAP)
JSON_DOCS = {"sketch": SKETCH_DOC, "pose2d": POSE2D_DOC, "pose2d_dict": POSE2D_DOC, "project": PROJECT_DOC}

TALLY: dict[str, Counter] = {}

ops = st.lists(
    st.tuples(st.integers(0, N_OPS - 1), st.integers(0, 1 << 20), st.integers(0, 1 << 20)), min_size=1, max_size=4
)


def fuzz(n: int):
    """Derandomized (the same inputs every run), bounded, with a deadline that shows hangs."""
    return settings(
        max_examples=n,
        derandomize=True,
        database=None,
        deadline=timedelta(seconds=10),
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    from sketchanim.storage.bvh import read_bvh

    # Warm the compiled MOTION scanner (its cache load would count against the first deadline).
    read_bvh(Path(__file__).resolve().parents[1] / "data" / "synthetic" / "bvh_chain.bvh")
    yield tmp_path_factory.mktemp("fuzz")
    if TALLY:
        print("\nfuzz inputs tried: " + "; ".join(f"{k}: {sum(v.values())} ({dict(v)})" for k, v in TALLY.items()))


def _tally(name: str, outcome: str) -> None:
    TALLY.setdefault(name, Counter())[outcome] += 1


def test_seeds_are_read(work):
    """The unmutated seeds are valid files (else the fuzzers would only test refusals)."""
    assert len(BVH) >= 20
    for name, d in BVH:  # the bvh_err_* fixtures are refused by design
        assert check_bvh(_write(work, "seed.bvh", d), d) == ("refused" if name.startswith("bvh_err_") else "ok"), name
    for name, asf, amc in ASF_AMC:
        status, skel = check_asf(_write(work, "seed.asf", asf), asf)
        assert status == "ok", name
        if amc is not None:
            assert check_amc(_write(work, "seed.amc", amc), amc, skel) == "ok", name


def _write(folder: Path, name: str, data: bytes) -> Path:
    p = folder / name
    p.write_bytes(data)
    return p


@fuzz(400)
@given(seed=st.integers(0, len(BVH) - 1), ops=ops)
def test_bvh_reader_mutations(work, seed, ops):
    data = mutate(BVH[seed][1], ops)
    _tally("bvh read_bvh", check_bvh(_write(work, "m.bvh", data), data))


# Real human figures (the synthetic chains are refused by the mapping before anything else).
HUMAN = [d for name, d in BVH if "/" in name] or [d for _, d in BVH]


@fuzz(40)
@given(seed=st.integers(0, len(HUMAN) - 1), ops=ops)
def test_bvh_loader_mutations(work, seed, ops):
    """Through mapping, unit detection and retargeting, as an import worker runs it."""
    data = mutate(HUMAN[seed], ops)
    _tally("bvh load_clip", check_load(_write(work, "l.bvh", data), data))


@fuzz(250)
@given(seed=st.integers(0, len(ASF_AMC) - 1), ops=ops)
def test_asf_reader_mutations(work, seed, ops):
    data = mutate(ASF_AMC[seed][1], ops)
    status, _ = check_asf(_write(work, "m.asf", data), data)
    _tally("asf read_asf", status)


AMC = [(n, a, m) for n, a, m in ASF_AMC if m is not None]


@pytest.fixture(scope="module")
def amc_skeletons(work):
    from sketchanim.storage.asfamc import read_asf

    return [read_asf(_write(work, f"s{k}.asf", a)) for k, (_, a, _) in enumerate(AMC)]


@fuzz(250)
@given(seed=st.integers(0, len(AMC) - 1), ops=ops, asf_ops=st.one_of(st.none(), ops))
def test_amc_reader_mutations(work, amc_skeletons, seed, ops, asf_ops):
    """A mutated AMC on its intact skeleton, or on a mutated ASF given by path."""
    data = mutate(AMC[seed][2], ops)
    path = _write(work, "m.amc", data)
    if asf_ops is None:
        _tally("amc read_amc", check_amc(path, data, amc_skeletons[seed]))
        return
    asf_data = mutate(AMC[seed][1], asf_ops)
    asf_path = _write(work, "m_skel.asf", asf_data)
    from sketchanim.storage.asfamc import AsfAmcError

    try:
        check_amc(path, data, asf_path)
        _tally("amc read_amc (mutated asf)", "ran")
    except AsfAmcError as exc:  # the ASF refused: it must be named
        assert str(asf_path) in str(exc)
        _tally("amc read_amc (mutated asf)", "refused")


@pytest.mark.parametrize("kind", sorted(JSON_DOCS))
def test_json_documents_seed_ok(work, kind):
    data = json.dumps(JSON_DOCS[kind]).encode()
    expected = {"project": "ok", "sketch": "ok", "pose2d": "ok", "pose2d_dict": "ok"}[kind]
    assert check_json(kind, _write(work, f"seed.{kind}", data), data) == expected


json_ops = st.lists(
    st.tuples(st.integers(0, 15), st.integers(0, 1 << 20), st.integers(0, 1 << 20)), min_size=1, max_size=4
)


@pytest.mark.parametrize("kind", sorted(JSON_DOCS))
def test_json_document_mutations(work, kind):
    @fuzz(120)
    @given(ops=json_ops)
    def run(ops):
        # ops 0-3 replace values in the document tree, the others mutate its text.
        if kind == "pose2d_dict":  # values only: from_dict takes decoded JSON
            ops = [(op % 4, a, b) for op, a, b in ops]
        data = json_mutate(JSON_DOCS[kind], ops)
        _tally(f"json {kind}", check_json(kind, _write(work, f"m.{kind}", data), data))

    run()


# --------------------------------------------------------------------------- sketch points
# Faults put into one point of a well-formed sketch: a non-finite or huge coordinate, time,
# pressure or tilt, a time earlier than the point before, a pressure outside 0..1. The reader
# must refuse exactly the faults the format forbids, naming the stroke (index and role) and the
# first bad point; what it accepts must reconstruct or fail with a SketchError, never crash.


def _figure_doc() -> dict:
    def seg(pts, t0=0.0):
        out = []
        for k, (x, y) in enumerate(pts):
            out.append([float(x), float(y), round(t0 + 0.01 * k, 3), 0.8])
        return out

    def line(a, b, n=12):
        return [(a[0] + (b[0] - a[0]) * k / (n - 1), a[1] + (b[1] - a[1]) * k / (n - 1)) for k in range(n)]

    head = [(400 + 20 * math.cos(a), 110 + 20 * math.sin(a)) for a in np.linspace(0, 2 * np.pi, 16)]
    strokes = [
        {"role": "spine", "points": seg(line((400, 300), (400, 160)))},
        {"role": "head", "points": seg(head)},
        {"role": "arm", "points": seg(line((430, 165), (460, 220)) + line((460, 220), (480, 270))[1:])},
        {"role": "arm", "points": seg(line((370, 165), (340, 220)) + line((340, 220), (320, 270))[1:])},
        {"role": "leg", "points": seg(line((420, 305), (430, 380)) + line((430, 380), (435, 460))[1:])},
        {"role": "leg", "points": seg(line((380, 305), (370, 380)) + line((370, 380), (365, 460))[1:])},
        {"role": "motion", "joint": "l_hand", "points": seg(line((480, 270), (560, 220)))},
    ]
    for s in strokes:
        s["tilt"] = [[10.0, -5.0] for _ in s["points"]]
    return {"format": "sketchanim.sketch/1", "canvas": [800, 600], "strokes": strokes}


FIGURE = _figure_doc()
POINT_VALUES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e30, -0.0, 0.0, 0.5, 1.0, 1.5, -1.0, -1e-9, 1e9]
FIELDS = ("x", "y", "t", "pressure", "x_tilt", "y_tilt", "t_before_previous")


def _first_bad(points, tilts):
    """The oracle, written out point by point: (k, reasons) of the first point with a forbidden
    value (any of ``reasons`` may be the one reported), or None."""
    for k, p in enumerate(points):
        why = []
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            why.append("non-finite coordinate")
        elif max(abs(p[0]), abs(p[1])) > 1e9:
            why.append("coordinate beyond")
        if not math.isfinite(p[2]):
            why.append("non-finite time")
        if not math.isfinite(p[3]):
            why.append("non-finite pressure")
        elif not 0.0 <= p[3] <= 1.0:
            why.append("outside 0..1")
        if k and math.isfinite(p[2]) and math.isfinite(points[k - 1][2]) and p[2] < points[k - 1][2]:
            why.append("must not decrease")
        if why:
            return k, why
    for k, v in enumerate(tilts):  # tilt is checked after the points
        if not all(math.isfinite(c) for c in v):
            return k, ["tilt"]
    return None


@fuzz(300)
@given(stroke=st.integers(0, len(FIGURE["strokes"]) - 1), where=st.integers(0, 1 << 16),
       field=st.sampled_from(FIELDS), value=st.sampled_from(POINT_VALUES) | st.floats(allow_nan=True),
       second=st.none() | st.tuples(st.integers(0, 1 << 16), st.sampled_from(FIELDS), st.sampled_from(POINT_VALUES)))
def test_sketch_point_faults(work, stroke, where, field, value, second):
    import copy

    from sketchanim.core.sketch import SketchError, reconstruct
    from sketchanim.storage.sketchfile import SketchFileError, load_sketches

    doc = copy.deepcopy(FIGURE)
    s = doc["strokes"][stroke]
    for k, f, v in [(where, field, value)] + ([second] if second else []):
        k %= len(s["points"])
        p = s["points"][k]
        if f == "t_before_previous":
            if k == 0:
                k = 1
                p = s["points"][1]
            p[2] = s["points"][k - 1][2] - (abs(v) if math.isfinite(v) and v else 0.005)
        elif f in ("x_tilt", "y_tilt"):
            s["tilt"][k][f == "y_tilt"] = v
        else:
            p[{"x": 0, "y": 1, "t": 2, "pressure": 3}[f]] = v
    expected = _first_bad(s["points"], s["tilt"])
    data = json.dumps(doc, allow_nan=True).encode()
    path = _write(work, "points.json", data)
    try:
        sketches = bounded_read(load_sketches, path, len(data))
    except SketchFileError as exc:
        msg = str(exc)
        assert expected is not None, f"refused a valid sketch: {msg}"
        assert msg.startswith(f"{path}: stroke {stroke} ({s['role']}): point {expected[0]} "), msg
        assert any(w in msg for w in expected[1]) and exc.index == stroke and exc.role == s["role"], (expected, msg)
        _tally("sketch point faults", "refused")
        return
    assert expected is None, f"accepted a sketch whose stroke {stroke} point {expected[0]} has a bad {expected[1]}"
    from _oracles import check_sketch_points

    check_sketch_points(sketches[0])
    try:
        reconstruct(sketches[0].strokes, allow_partial=True)
        _tally("sketch point faults", "ok")
    except SketchError as exc:  # e.g. a 1e308 coordinate: an unusable figure, said so
        assert "stroke" in str(exc), str(exc)
        _tally("sketch point faults", "ok, not reconstructed")


def bounded_read(read, path, size):
    from _oracles import bounded

    return bounded(lambda: read(path), size)
