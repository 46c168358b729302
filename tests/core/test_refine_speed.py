"""The frame refinement's speed-ups give the same answers: the chunked suppression walk keeps
exactly what the one-hit-at-a-time walk keeps, and the refinement's kernels on one thread find
the same frames, cameras and scores as on two, leaving the caller's thread count as it was."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from sketchanim.core import match as M
from sketchanim.core.match import staged_search as ss
from sketchanim.storage import validation


def _walk(clip_ids, times, order, k, suppress_s):
    """The greedy walk, one numpy scalar at a time (the definition suppress must keep)."""
    kept, seen = [], {}
    for i in order:
        c, t = int(clip_ids[i]), float(times[i])
        prev = seen.setdefault(c, [])
        if any(abs(t - u) < suppress_s for u in prev):
            continue
        prev.append(t)
        kept.append(int(i))
        if len(kept) >= k:
            break
    return np.array(kept, np.int64)


@pytest.mark.parametrize("seed", range(6))
def test_suppress_keeps_what_the_plain_walk_keeps(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5000))
    n_clips = int(rng.choice([1, 3, 40, 2000]))
    clip = rng.integers(0, n_clips, n)
    # times on a coarse grid: exact ties and gaps of exactly suppress_s
    times = (rng.integers(0, 40, n) * 0.25).astype(rng.choice([np.float32, np.float64]))
    order = rng.permutation(n)
    for k in (0, 1, 10, 40, 10 ** 6):
        for s in (0.0, 0.25, 1.0, 1e9):
            want = _walk(clip, times, order, k, s)
            got = ss.suppress(clip, times, order, k, s)
            assert got.dtype == np.int64 and np.array_equal(got, want), (k, s)


def test_suppress_of_hostile_inputs_matches_the_plain_walk():
    nan = float("nan")
    clip = np.array([2.7, 2.2, -1.5, -1.0, 5.0, 5.0])  # float ids: int() truncates both ways
    times = np.array([0.0, 0.1, nan, 0.0, nan, nan])
    order = [5, 4, 3, 2, 1, 0, -1, -6]  # a list, repeats and negative positions
    for k in (0, 2, 100):
        assert np.array_equal(ss.suppress(clip, times, order, k, 1.0), _walk(clip, times, order, k, 1.0))
    assert ss.suppress(clip, times, [], 10, 1.0).tolist() == []
    assert ss.suppress([3, 3, 4], [0, 5, 0], np.array([2, 1, 0]), 10, 1.0).tolist() == [2, 1, 0]


@pytest.fixture(scope="module")
def drawn(starter_lib):
    lib = starter_lib
    clips = lib.clips()
    rng = np.random.default_rng(3)
    poses = []
    for c in clips[:4]:
        body = np.asarray(lib.body_positions(c.id), np.float64)
        f = int(rng.integers(0, len(body)))
        poses.append(validation.sketch_of(body[f], *validation.random_camera(rng), 0.02, rng)[0])
    return lib, poses


def _answer(lib, pose, reference=False):
    clips = {c.id: c for c in lib.clips()}
    m = M.search(lib._index, pose, 10, frames=lib.body_positions, fps=lambda c: clips[int(c)].fps,
                 reference=reference)
    return [np.asarray(x) for x in (m.clip_id, m.frame, m.score, m.azimuth_deg, m.elevation_deg, m.swap)]


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="one core: nothing to compare")
def test_the_refinement_on_one_thread_answers_as_on_two_and_restores_the_count(drawn):
    lib, poses = drawn
    prev = numba.get_num_threads()
    try:
        for pose in poses:
            numba.set_num_threads(2)
            two = _answer(lib, pose)
            assert numba.get_num_threads() == 2  # the caller's count, set back
            numba.set_num_threads(1)
            one = _answer(lib, pose)
            assert numba.get_num_threads() == 1
            for a, b in zip(two, one):
                assert np.array_equal(a, b)
    finally:
        numba.set_num_threads(prev)


def test_the_thread_count_is_set_back_when_the_refinement_fails(drawn, monkeypatch):
    lib, poses = drawn
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one core")

    def broken(*a, **kw):
        assert numba.get_num_threads() == 1  # the frames are searched on the calling thread
        raise RuntimeError("frame search failed")

    monkeypatch.setattr(ss, "_search_frames", broken)
    prev = numba.get_num_threads()
    numba.set_num_threads(2)
    try:
        with pytest.raises(RuntimeError, match="frame search failed"):
            _answer(lib, poses[0])
        assert numba.get_num_threads() == 2
    finally:
        numba.set_num_threads(prev)
