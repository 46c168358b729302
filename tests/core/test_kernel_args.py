"""The search kernel's arguments are packed by name (match.staged_search.kernel_args), and every
kind of run gives numba the same argument type: one compilation serves them all."""

from __future__ import annotations

import numpy as np
from numba import typeof

from sketchanim.core import camera as cam
from sketchanim.core import match as M
from sketchanim.core.pose2d import from_points


def _index_and_query():
    pos = np.random.default_rng(4).normal(size=(700, 18, 3)).astype(np.float32)
    return M.SnapshotIndex.build(pos), M.prepare_query(from_points(cam.project(pos[9], 0.4, 0.1)))


def test_every_kind_of_run_has_one_argument_type():
    index, q = _index_and_query()
    steps = np.radians([15.0, 7.5])
    runs = {
        "projected start views": M.kernel_args(index.vectors, q, steps, views=cam.view_set("dense"), n_starts=2),
        "from given cameras": M.kernel_args(index.vectors, q, steps, cameras=(np.full(700, 0.3), np.zeros(700))),
        "coded start views, stage B": M.kernel_args(index.vectors, q, steps, code_views="cube", codes=index.codes,
                                                    threshold=1.0, steps_b=steps, late=True),
        "fitted start": M.kernel_args(index.vectors, q, steps, fit=True, threshold=1.0, steps_b=steps),
    }
    types = {name: typeof(a) for name, a in runs.items()}
    assert len(set(types.values())) == 1, types
    assert runs["from given cameras"].from_views is False and runs["fitted start"].view_az.shape == (0,)
    assert runs["coded start views, stage B"].late is True  # one start: the late second start applies


def test_arguments_have_names_not_letters_and_the_kernel_writes_its_outputs():
    assert len(M.SearchArgs._fields) == 24
    assert all(len(name) > 1 for name in M.SearchArgs._fields), M.SearchArgs._fields  # no single letters
    index, q = _index_and_query()
    a = M.kernel_args(index.vectors, q, np.radians([15.0]), views=cam.view_set("cube"))
    a.err[:] = np.nan
    M._refine_kernel(a)
    flat = a.err.reshape(-1)[: index.n]
    assert np.isfinite(flat).all() and (flat >= 0).all()
    # the same run through the positional runner the passes use
    err, az, el, sw = M._run_kernel(index.vectors, q, np.radians([15.0]), views=cam.view_set("cube"))
    assert err.tobytes() == a.err.reshape(-1).tobytes() and sw.tobytes() == a.swap.reshape(-1).tobytes()
