"""What a person waits for after a single pose: :meth:`Library.query`, stage by stage (issue 20).

``bench/latency.py`` times :func:`sketchanim.core.match.search` on the snapshots alone; a query
through the library also searches the full-rate frames of the gaps between snapshots
(:mod:`sketchanim.core.match.coverage`), reads the clips' positions (the clip cache), runs the
joint fit and builds the results. This bench times that whole path on two libraries:

* ``bench/out/harsh-30fps-d200000.sqlite`` (:mod:`_heldout`: the shared takes at 30 fps with
  200k distractor snapshots; 889 clips, 204,046 snapshots);
* ``bench/out/window-10x.sqlite`` (:func:`window_memory.build_copies`: ten copies of it, 8,890
  clips, 2,040,460 snapshots).

Queries: random frames of the real takes (not the copies) seen from random cameras
(:mod:`sketchanim.storage.validation`'s protocol, as ``bench/clip_reads.py``) at each
``--jitter`` drawing error, a pose only, ``Library.query(pose, 10, threads=--threads)`` on a
library whose clip cache was prefetched (the window's state). Printed per library and level:
median / p90 wall and process CPU time (every thread) per query, and the median time per stage
(exclusive, ``time.perf_counter`` around the functions, a query's stages summing to its wall):

``score_all``      the staged search over every snapshot (:func:`staged_search.score_all`);
``spans``          choosing and gathering the covered gaps' frames (:mod:`.coverage`), clip
                   reads that hit the cache included;
``clip reads``     clips read from the database on the query's thread (cache misses: positions,
                   motion check, body frame);
``bone vectors``   the gathered frames' blocked bone vectors (``_blocked_bones``);
``frame search``   the staged search over the gathered frames (``_search_frames``);
``fitted cams``    their best frames refined from their own fitted cameras (``_fit_refined``);
``joint fit``      the joint-fit rerank (:func:`sketchanim.core.joint_fit.residuals`);
``hit order``      the expected-hit order (``sketchanim.core.expected_hits.rerank``, where present);
``results``        :func:`sketchanim.storage.results.results_from_records`;
``rest``           the wall time not in those (ranking, suppression, the engine's glue).

``--baseline``: a second worker process runs the committed tree (``git archive HEAD`` unpacked
into ``--head``, ``/tmp/head`` by default, as bench/README.md runs HEAD; with ``--revert
FILE,...`` the working tree with only those files from HEAD, with ``--revert-patch PATCH`` the
working tree with that diff taken back) on the same queries,
the two alternating query by query (which goes first alternates too), so old and new times come
from the same run; every result of every query (clip, frame, camera, swap; score within 1e-9)
is compared and the number of queries whose answers differ printed (a stage the old tree lacks
reads 0).

Run:  python bench/query_latency.py [--baseline | --revert F,... | --revert-patch PATCH] [--n 40]
      [--n-2m 12] [--jitter 0.02,0.05] [--libs 200k,2m] [--threads 2] [--profile OUT.prof] [--show-diff]
"""

from __future__ import annotations

import argparse
import os
import pickle
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
LIBS = {"200k": REPO / "bench" / "out" / "harsh-30fps-d200000.sqlite",
        "2m": REPO / "bench" / "out" / "window-10x.sqlite"}
STAGES = ("score_all", "spans", "clip reads", "bone vectors", "frame search", "fitted cams", "joint fit",
          "hit order", "results", "rest")
SCORE_TOL = 1e-9
CAMERA_TOL = 1e-6  # degrees: the same float32 kernel camera, printed through float64


# ---------------------------------------------------------------------------------------------
# The worker: one library, one tree, answering queries sent on stdin


class _Timer:
    """Exclusive time per stage: a wrapped function's time less that of the wrapped functions it
    calls, on the thread that runs the query (a second thread's work overlaps it: not counted)."""

    def __init__(self):
        self.stack: list[list] = []  # [label, start, child seconds]
        self.acc: dict[str, float] = {}
        self.thread = threading.get_ident()

    def wrap(self, obj, name: str, label):
        real = getattr(obj, name, None)
        if real is None:
            return
        timer = self

        def wrapped(*a, **kw):
            if threading.get_ident() != timer.thread:
                return real(*a, **kw)
            lab = label(timer.stack) if callable(label) else label
            timer.stack.append([lab, time.perf_counter(), 0.0])
            try:
                return real(*a, **kw)
            finally:
                lab, t0, child = timer.stack.pop()
                dt = time.perf_counter() - t0
                timer.acc[lab] = timer.acc.get(lab, 0.0) + dt - child
                if timer.stack:
                    timer.stack[-1][2] += dt

        setattr(obj, name, wrapped)


def _inside_frames(stack) -> str:
    return "frame search" if any(s[0] in ("frame search", "fitted cams") for s in stack) else "score_all"


def _instrument(lib) -> _Timer:
    import sketchanim.core.joint_fit as jf
    import sketchanim.core.match.coverage as cov
    import sketchanim.core.match.staged_search as ss
    import sketchanim.storage.library as libmod

    t = _Timer()
    t.wrap(ss, "score_all", _inside_frames)
    t.wrap(ss, "score_all_reference", _inside_frames)
    for name in ("covered_spans", "gather_spans", "around", "gather_span_frames"):
        t.wrap(cov, name, "spans")
    t.wrap(ss, "_blocked_bones", "bone vectors")
    t.wrap(ss, "_search_frames", "frame search")
    t.wrap(ss, "_fit_refined", "fitted cams")
    t.wrap(jf, "residuals", "joint fit")
    t.wrap(jf, "rerank_scores", "joint fit")
    t.wrap(libmod, "results_from_records", "results")
    try:
        import sketchanim.core.expected_hits as eh  # the expected-hit order (not in every tree)
        t.wrap(eh, "rerank", "hit order")
    except ImportError:
        pass
    t.wrap(lib, "_load_clip", "clip reads")
    return t


def _answers(outcome) -> list[tuple]:
    return [(r.clip_id, r.frame, r.azimuth_deg, r.elevation_deg, r.swap, r.score) for r in outcome.results]


def worker(db: Path, threads: int | None, profile: str | None) -> int:
    """Serve requests (pickled on stdin, answers pickled on stdout) for one library."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # anything printed goes to stderr, the protocol keeps stdout
    from sketchanim.core import match
    from sketchanim.core.pose2d import Pose2D
    from sketchanim.storage import validation
    from sketchanim.storage.library import Library

    t0 = time.perf_counter()
    lib = Library(db)
    lib.warm_up()
    while lib.prefetch(1.0):
        pass
    hello = {"where": str(Path(match.__file__).resolve().parent), "open_s": time.perf_counter() - t0,
             "n": lib.n_snapshots, "clips": lib.n_clips, "cache_mb": lib.cache_bytes / 1e6}
    pickle.dump(hello, out)
    out.flush()
    timer = _instrument(lib)
    prof = None
    if profile:
        import cProfile
        prof = cProfile.Profile()
    while True:
        try:
            kind, payload = pickle.load(sys.stdin.buffer)
        except EOFError:
            break
        if kind == "queries":
            n, jitter, seed = payload
            real = [c for c in lib.clips() if "#" not in c.source]
            rng = np.random.default_rng(seed)
            qs = validation.make_queries([c.n_frames for c in real], [c.fps for c in real], n, rng, "all")
            res = []
            for t, f in qs:
                body = np.asarray(lib.body_positions(real[t].id), np.float64)
                pose = validation.sketch_of(body[f], *validation.random_camera(rng), jitter, rng)[0]
                res.append((np.asarray(pose.points), np.asarray(pose.present), bool(pose.lr_known),
                            real[t].id, int(f)))
            reply = res
        elif kind == "query":
            points, present, lr = payload
            pose = Pose2D(points, present, lr)
            timer.acc = {}
            c0, w0 = time.process_time(), time.perf_counter()
            if prof is not None:
                prof.enable()
            o = lib.query(pose, 10, threads=threads)
            if prof is not None:
                prof.disable()
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            reply = {"wall": wall, "cpu": cpu, "stages": dict(timer.acc), "answers": _answers(o)}
        elif kind == "quit":
            break
        else:
            reply = None
        pickle.dump(reply, out)
        out.flush()
    if prof is not None:
        prof.dump_stats(profile)
    return 0


# ---------------------------------------------------------------------------------------------
# The parent: queries made once, sent to each tree's worker in turn


class Worker:
    def __init__(self, db: Path, threads, pythonpath: str | None, profile: str | None):
        env = dict(os.environ)
        if pythonpath:
            env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--db", str(db)]
        if threads is not None:
            cmd += ["--threads", str(threads)]
        if profile:
            cmd += ["--profile", profile]
        self.p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, cwd=str(REPO))
        self.hello = pickle.load(self.p.stdout)

    def ask(self, kind, payload=None):
        pickle.dump((kind, payload), self.p.stdin)
        self.p.stdin.flush()
        return pickle.load(self.p.stdout)

    def close(self):
        try:
            pickle.dump(("quit", None), self.p.stdin)
            self.p.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        self.p.wait(timeout=60)


def same_answers(a: list[tuple], b: list[tuple]) -> bool:
    """Whether two queries' results agree: clip, frame, swap equal, camera within
    :data:`CAMERA_TOL` degrees, score within :data:`SCORE_TOL`."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if x[0] != y[0] or x[1] != y[1] or x[4] != y[4]:
            return False
        if abs(x[2] - y[2]) > CAMERA_TOL or abs(x[3] - y[3]) > CAMERA_TOL or abs(x[5] - y[5]) > SCORE_TOL:
            return False
    return True


PACKAGE_DIRS = ("sketchanim", "core", "storage", "app", "assets")


def make_head(head: Path, revert: list[str] | None = None, patch: Path | None = None) -> None:
    """The package unpacked into ``head`` as an importable ``sketchanim``: ``git archive HEAD``;
    with ``revert``, the working tree (tracked and untracked files) with only the files
    ``revert`` (paths in the repository) taken from HEAD, so that the two trees differ by those
    files alone (other people's uncommitted changes on both sides); with ``patch`` (a unified
    diff, paths ``a/...``), the working tree with that diff taken back (``patch -R``): the two
    trees differ by those hunks alone."""
    if patch is not None and revert is None:
        revert = []
    shutil.rmtree(head, ignore_errors=True)
    (head / "x").mkdir(parents=True)
    if revert is None:
        arch = subprocess.run(["git", "archive", "HEAD", *PACKAGE_DIRS], cwd=REPO, check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(head / "x")], input=arch, check=True)
    else:
        files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", *PACKAGE_DIRS], cwd=REPO,
                               check=True, capture_output=True, text=True).stdout.split()
        for f in files:
            if (REPO / f).is_file():
                (head / "x" / f).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(REPO / f, head / "x" / f)  # mtimes kept: numba's cache of an unchanged file stays valid
        for f in revert:
            old = subprocess.run(["git", "show", f"HEAD:{f}"], cwd=REPO, capture_output=True, check=False).stdout
            target = head / "x" / f
            if old:
                target.write_bytes(old)
            elif target.exists():  # a file HEAD lacks
                target.unlink()
    if patch is not None:
        subprocess.run(["patch", "-R", "-p1", "-s", "-d", str(head / "x"), "-i", str(Path(patch).resolve())], check=True)
    (head / "x" / "sketchanim").rename(head / "sketchanim")
    for d in PACKAGE_DIRS[1:]:
        (head / "x" / d).rename(head / "sketchanim" / d)
    shutil.rmtree(head / "x")


def _row(name: str, rows: list[dict]) -> str:
    wall = np.array([r["wall"] for r in rows]) * 1e3
    cpu = np.array([r["cpu"] for r in rows]) * 1e3
    st = []
    for s in STAGES:
        if s == "rest":
            v = [r["wall"] - sum(r["stages"].values()) for r in rows]
        else:
            v = [r["stages"].get(s, 0.0) for r in rows]
        st.append(f"{np.median(v) * 1e3:.1f}")
    return (f"| {name} | {np.median(wall):.1f} | {np.percentile(wall, 90):.1f} | {np.median(cpu):.1f} | "
            f"{np.percentile(cpu, 90):.1f} | " + " | ".join(st) + " |")


def run_library(label: str, db: Path, n: int, jitters, args) -> None:
    trees = [("new", None)]
    if args.baseline:
        trees.insert(0, ("old", str(args.head)))
    workers = {}
    try:
        for name, pp in trees:
            prof = None if not args.profile or name != "new" else f"{args.profile}.{label}"
            workers[name] = Worker(db, args.threads, pp, prof)
        new = workers["new"]
        h = new.hello
        print(f"\n{label}: {db.name}, {h['clips']:,} clips, {h['n']:,} snapshots, clip cache {h['cache_mb']:.0f} MB "
              f"prefetched; " + "; ".join(f"{k}: {w.hello['where']} (open + warm-up {w.hello['open_s']:.1f} s)"
                                         for k, w in workers.items()), flush=True)
        for jitter in jitters:
            queries = new.ask("queries", (n, jitter, args.seed))
            for w in workers.values():  # an untimed first query each (first-call costs)
                w.ask("query", queries[0][:3])
            rows: dict[str, list] = {k: [] for k in workers}
            differ = 0
            for i, q in enumerate(queries):
                names = list(workers) if i % 2 == 0 else list(workers)[::-1]
                got = {k: workers[k].ask("query", q[:3]) for k in names}
                for k, r in got.items():
                    rows[k].append(r)
                if args.baseline and not same_answers(got["old"]["answers"], got["new"]["answers"]):
                    differ += 1
                    if args.show_diff:
                        print(f"query {i} (clip {q[3]}, frame {q[4]}) differs:", file=sys.stderr)
                        for a, b in zip(got["old"]["answers"], got["new"]["answers"]):
                            print(f"  old {a}\n  new {b}", file=sys.stderr)
            print(f"\n{label}, {jitter * 100:g} % drawing error, {len(queries)} queries, threads={args.threads or 'auto'}, "
                  f"load average {os.getloadavg()[0]:.1f}; ms per query (stages: medians)")
            print("| tree | wall median | wall p90 | CPU median | CPU p90 | " + " | ".join(STAGES) + " |")
            print("|---|" + "---|" * (4 + len(STAGES)))
            for k in workers:
                print(_row(k, rows[k]))
            if args.baseline:
                print(f"queries whose answers differ (old vs new): {differ} of {len(queries)}", flush=True)
    finally:
        for w in workers.values():
            w.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--db", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--baseline", action="store_true", help="interleave the committed tree (git archive HEAD)")
    ap.add_argument("--head", type=Path, default=Path("/tmp/head"), help="where the committed tree is unpacked")
    ap.add_argument("--keep-head", action="store_true", help="use --head as it is (do not unpack HEAD again)")
    ap.add_argument("--revert", help="FILE,...: the old tree is the working tree with these files from HEAD "
                                     "(implies --baseline)")
    ap.add_argument("--revert-patch", type=Path, help="PATCH: the old tree is the working tree with this diff "
                                                      "taken back (implies --baseline)")
    ap.add_argument("--libs", default="200k,2m")
    ap.add_argument("--n", type=int, default=40, help="queries per level at 200k")
    ap.add_argument("--n-2m", type=int, default=12, help="queries per level at 2M")
    ap.add_argument("--jitter", default="0.02,0.05")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--threads", type=int, default=2, help="numba threads (0: the library's own choice)")
    ap.add_argument("--show-diff", action="store_true", help="print the answers of queries that differ")
    ap.add_argument("--profile", help="cProfile of the new tree's queries to PROFILE.<lib>")
    args = ap.parse_args(argv)
    if args.threads == 0:
        args.threads = None
    if args.worker:
        return worker(args.db, args.threads, args.profile)
    if args.revert or args.revert_patch:
        args.baseline = True
    if args.baseline and not args.keep_head:
        make_head(args.head, args.revert.split(",") if args.revert else None, args.revert_patch)
    jitters = [float(x) for x in args.jitter.split(",") if x]
    for label in args.libs.split(","):
        db = LIBS[label]
        if not db.exists():
            print(f"{db}: missing (bench/_heldout.py builds the 200k library, window_memory.build_copies the 2M one)")
            continue
        run_library(label, db, args.n_2m if label == "2m" else args.n, jitters, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
