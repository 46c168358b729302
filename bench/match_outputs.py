"""Every output of the matcher on fixed random data, saved, or compared byte for byte with a saved run.

For a change to the matcher that must not change its results (a refactoring of the kernels or of
their arguments): save the outputs of the tree before it, then compare the tree after it::

    PYTHONPATH=<tree before> python bench/match_outputs.py --save /tmp/before.npz
    python bench/match_outputs.py --save /tmp/after.npz --compare /tmp/before.npz

Saved (20 000 random body-frame poses in 40 clips; four queries: every bone, left and right
swapped, the legs missing, and four bones only): ``score_all`` with the fitted start, the coded
start views, the projected start views (an index without codes), the exhaustive search and left
and right known; ``search`` with and without frame refinement; the three kernel runs
(``_run_kernel`` from start views and from given cameras, ``_run_coarse_full`` with stage B and
the late start and with three starts, ``_run_fit`` with stage B); the index's angle codes,
``gather_blocks`` and the numpy reference. Exit status 1 when a compared array differs.
"""

from __future__ import annotations

import argparse

import numpy as np

from sketchanim.core import camera as cam
from sketchanim.core import match as M
from sketchanim.core.pose2d import from_points


def outputs() -> dict[str, np.ndarray]:
    out = {}
    rng = np.random.default_rng(42)
    pos = rng.normal(size=(20000, 18, 3)).astype(np.float32)
    idx = M.SnapshotIndex.build(pos, clip_ids=np.arange(20000) // 500, frames=np.arange(20000) % 500, fps=30.0)
    small = M.SnapshotIndex.build(pos[:3000])
    nocode = M.SnapshotIndex.build(pos[:9000], code_views=None)
    out["codes"] = idx.codes
    out["gather"] = M.gather_blocks(idx.vectors, np.sort(rng.choice(20000, 777, replace=False)).astype(np.int64))

    def pose(i, az, el, drop=(), jit=0.02, swap=False):
        p = cam.project(pos[i], az, el)
        p = p + jit * rng.normal(size=p.shape)
        p[list(drop)] = np.nan
        q = from_points(p)
        return q.swapped(swap, False) if swap else q

    queries = {
        "full": pose(5, 0.3, 0.2),
        "full2": pose(123, -2.0, 0.6, swap=True),
        "partial": pose(77, 1.0, -0.3, drop=(10, 11, 12, 13)),
        "few": pose(999, 0.5, 0.1, drop=tuple(range(6, 18))),
    }
    R = lambda d: np.radians(np.asarray(d, np.float64))  # noqa: E731
    for name, p in queries.items():
        q = M.prepare_query(p)
        for iname, ix in (("idx", idx), ("small", small), ("nocode", nocode)):
            c = M.score_all(ix, q)
            for f in ("snapshot", "score", "az", "el", "swap"):
                out[f"{name}.{iname}.{f}"] = getattr(c, f)
        c = M.score_all(small, q, exhaustive=True)
        out[f"{name}.exh.score"], out[f"{name}.exh.az"] = c.score, c.az
        c = M.score_all(idx, q, fit_start=False)
        out[f"{name}.coded.score"], out[f"{name}.coded.snap"] = c.score, c.snapshot
        out[f"{name}.known.score"] = M.score_all(idx, M.Query(q.dirs, q.weights, True, q.vecs)).score
        m = M.search(idx, p, top_k=5, frames=lambda cid: pos[cid * 500:(cid + 1) * 500], fps=30.0)
        for f in ("snapshot", "clip_id", "frame", "time", "score", "azimuth_deg", "elevation_deg", "swap"):
            out[f"{name}.search.{f}"] = getattr(m, f)
        out[f"{name}.search0.score"] = M.search(idx, p, top_k=5).score
        thr = float(np.pi * q.weight_sum * 0.2)
        runs = {
            "rk": M._run_kernel(idx.vectors, q, R([15, 7.5]), views=cam.view_set("dense"), nstart=2),
            "rk_init": M._run_kernel(idx.vectors, q, R([15, 7.5]), az=np.full(20000, 0.4), el=np.full(20000, 0.1)),
            "rc": M._run_coarse_full(idx.vectors, idx.codes, q, R([30.0]), "cube", nstart=1, thr=thr,
                                     steps_b=R([15.0]), late=True),
            "rc3": M._run_coarse_full(idx.vectors, idx.codes, q, R([30.0, 15]), "cube", nstart=3),
        }
        if q.vecs is not None:
            runs["rf"] = M._run_fit(idx.vectors, q, R([7.5]), thr=thr, steps_b=R([7.5]))
        for run, arrays in runs.items():
            for k, v in enumerate(arrays):
                out[f"{name}.{run}.{k}"] = v
        s = M.score_all_reference(small, q)
        out[f"{name}.ref.score"], out[f"{name}.ref.snapshot"] = s.score, s.snapshot
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--save", help="write the outputs to this .npz")
    ap.add_argument("--compare", help="compare the outputs with this saved .npz")
    args = ap.parse_args(argv)
    out = outputs()
    print(f"{len(out)} arrays from {M.__file__}")
    if args.save:
        np.savez(args.save, **out)
    if args.compare:
        ref = np.load(args.compare)
        missing = sorted(set(ref.files) ^ set(out))
        bad = [k for k in ref.files if k in out and (ref[k].dtype != out[k].dtype or ref[k].shape != out[k].shape
                                                     or ref[k].tobytes() != out[k].tobytes())]
        print(f"{len(ref.files)} arrays compared with {args.compare}: {len(bad)} differ {bad[:20]}, "
              f"{len(missing)} in one run only {missing[:20]}")
        return 1 if bad or missing else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
