"""How many clips a query's frame refinement reads, and what that costs on a library larger
than the clip cache (issue 20).

The refinement (:attr:`sketchanim.core.match.SearchPlan.refine_margin`, :mod:`sketchanim.core.
match.coverage`) searches the full-rate frames of the gaps around every candidate within 0.06 of
the best, up to 5000 frames, reading each clip through the library's clip cache
(:meth:`Library.body_positions`: a miss reads the clip's positions from SQLite, checks its
``motion_sha256`` and normalises it to the body frame).

The library: ``bench/out/harsh-30fps-d200000.sqlite`` (:mod:`_heldout`: the shared takes at 30
fps with 200k distractor snapshots; 889 clips). Queries: random frames of its real takes seen
from random cameras (:mod:`sketchanim.storage.validation`'s protocol) at ``--jitter`` drawing
error, answered by :meth:`Library.query`. Printed per cache setting, the same queries:

* distinct clips the query asked for, and clips read from the database (cache misses);
* the query's wall time (median, p90), and the time spent inside the clip reads;
* frame@1 / frame@10: the first / a top-10 result is the source clip within +-1 frame.

Settings: ``warm`` (the default 256 MB cache, prefetched whole: the window's state once its
prefetch is done), ``cold`` (the cache emptied before every query), ``evicting`` (a
``--small-mb`` cache, prefetched, so reads evict each other), and each ``--variant k=v,...``
(``Library.query`` keywords, e.g. ``refine_clips=64``) in the cold setting.

Run:  python bench/clip_reads.py [--n 60] [--jitter 0.02] [--small-mb 16] [--variant refine_clips=64]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harsh import setting_value  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DB = REPO / "bench" / "out" / "harsh-30fps-d200000.sqlite"


class Counting:
    """Wraps a library's ``body_positions``: the distinct clips asked for and the time in it."""

    def __init__(self, lib):
        self.lib = lib
        self.real = lib.body_positions
        self.asked: set[int] = set()
        self.seconds = 0.0
        lib.body_positions = self

    def __call__(self, clip_id):
        t = time.perf_counter()
        try:
            return self.real(clip_id)
        finally:
            self.seconds += time.perf_counter() - t
            self.asked.add(int(clip_id))

    def reset(self):
        self.asked, self.seconds = set(), 0.0


def run(lib, queries, setting: str, kw: dict) -> np.ndarray:
    """Rows [n, 6]: wall ms, distinct clips asked, clips read, ms in the reads, frame@1, frame@10."""
    cnt = Counting(lib)
    rows = []
    try:
        for pose, clip, frame in queries:
            if setting == "cold":
                lib.clear_cache()
            cnt.reset()
            loads = lib.n_clip_loads
            t0 = time.perf_counter()
            out = lib.query(pose, 10, **kw)
            ms = (time.perf_counter() - t0) * 1e3
            ok = [r.clip_id == clip and abs(r.frame - frame) <= 1 for r in out.results]
            rows.append((ms, len(cnt.asked), lib.n_clip_loads - loads, cnt.seconds * 1e3,
                         bool(ok and ok[0]), any(ok)))
    finally:
        lib.body_positions = cnt.real
    return np.array(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", type=Path, default=DB)
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--jitter", type=float, default=0.02)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--small-mb", type=float, default=16.0)
    ap.add_argument("--variant", action="append", default=[], metavar="KW")
    ap.add_argument("--all-settings", action="store_true", help="run the variants in every setting, not only cold")
    args = ap.parse_args(argv)
    from sketchanim.storage import validation
    from sketchanim.storage.library import Library

    variants = {"default": {}}
    for spec in args.variant:
        variants[spec] = {k: setting_value(v) for k, v in (item.split("=", 1) for item in spec.split(",") if item)}
    lib = Library(args.db)
    real = [c for c in lib.clips() if "#" not in c.source]
    rng = np.random.default_rng(args.seed)
    body = {c.id: np.asarray(lib.body_positions(c.id), np.float64) for c in real}
    qs = validation.make_queries([c.n_frames for c in real], [c.fps for c in real], args.n, rng, "all")
    queries = [(validation.sketch_of(body[real[t].id][f], *validation.random_camera(rng), args.jitter, rng)[0],
                 real[t].id, f) for t, f in qs]
    lib.warm_up()
    print(f"{args.db.name}: {lib.n_clips} clips, {lib.n_snapshots:,} snapshots; {len(queries)} queries at "
          f"{args.jitter * 100:g} % drawing error; clips' positions {sum(c.n_frames for c in lib.clips()) * 432 / 2**20:.0f} MiB "
          f"(world + body frame)")
    print("| setting | variant | distinct clips asked (median / p90 / max) | clips read (median / max) | "
          "query ms median | p90 | in clip reads ms median | frame@1 | frame@10 |")
    print("|---|---|---|---|---|---|---|---|---|")
    small = Library(args.db, cache_mb=args.small_mb, state=None)
    small.warm_up()
    for setting, L in (("warm", lib), ("cold", lib), (f"evicting ({args.small_mb:g} MB)", small)):
        for name, kw in variants.items():
            if setting != "cold" and name != "default" and not args.all_settings:
                continue
            if setting != "cold":
                L.clear_cache()
                while L.prefetch(1.0):
                    pass
            r = run(L, queries, "cold" if setting == "cold" else setting, kw)
            print(f"| {setting} | {name} | {np.median(r[:, 1]):.0f} / {np.percentile(r[:, 1], 90):.0f} / {r[:, 1].max():.0f} "
                  f"| {np.median(r[:, 2]):.0f} / {r[:, 2].max():.0f} | {np.median(r[:, 0]):.1f} | "
                  f"{np.percentile(r[:, 0], 90):.1f} | {np.median(r[:, 3]):.1f} | {r[:, 4].mean():.3f} | "
                  f"{r[:, 5].mean():.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
