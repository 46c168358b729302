"""Robustness of single-pose matching: the paper's protocol (Sect. 5.2), with numbers.

Random frames at least 0.5 s from a take's ends are projected from random cameras (azimuth
uniform, elevation from -30 to 60 deg uniform on the sphere), orthographically; every 2D joint
is moved uniformly within a disc of radius ``jitter`` x the figure's height on the canvas (the
projection scale times the stature, so the noise does not depend on the view), and the left/right
labels of arms and legs are shuffled.

Two pipelines (``--pipeline``):

``library`` (default: what a user gets)
    The shared mocap takes are imported with the project's importer
    (:func:`sketchanim.storage.importer.import_paths`: mapping, units, the 15/45 degree snapshot
    rule) into a database cached under ``bench/out/robustness-<takes>.sqlite``, opened as a
    :class:`sketchanim.storage.library.Library`, and every sketch is answered by
    :meth:`Library.query` (the staged search, frame refinement on the stored full-rate motion,
    one result per clip neighbourhood). Query frames and the true poses come from
    :meth:`Library.body_positions` (the library's own body-frame normalisation).
``devdata`` (the earlier bench, for comparison)
    ``bench/_devdata.py``: the cmu-iclone takes read with bvhio, every ``--step``-th frame a
    snapshot, :func:`sketchanim.core.match.search` with refinement on those full-rate takes.

Reported per jitter level:
  take hit@1 / @10  a result among the top 1 / 10 is the same take within +-0.5 s;
  pose hit@1 / @10  a result's 3D pose is within 5 % of stature of the true pose (mean joint
                    distance after centring the pelvis and the best turn about the vertical,
                    mirror allowed).

Goals: pose hit@1 >= 0.98 at 0 %, >= 0.85 at 2 %, >= 0.70 at 5 %; pose hit@10 >= 0.97 at 5 %.
The issue's plain exhaustive search (every 4th frame, 324 fixed cameras, equal weights) reached
pose hit@1 0.95 / 0.75 / 0.53 at 0 / 2 / 5 % and pose hit@10 0.93 at 5 % (printed beside).

Held-out tuning: ``--split tune`` / ``--split test`` draw the query frames from two disjoint
halves of the eligible frames (whole one-second blocks of each take go to one half, so nearly
identical neighbouring frames never straddle the split); tune levers on one, report on the other.

Levers (for tuning; the defaults are the application's): ``--weights``, ``--reliable``,
``--length-power`` (bone weights from sketched lengths, :mod:`sketchanim.core.bone_weights`),
``--window``, ``--refine-top``, ``--suppress``, ``--keep``, ``--fine-views``, ``--fine-starts``,
``--coarse`` (fitted start cameras or coded start views).
``--dump F.npz`` saves every query's results (for offline analysis of result selection).

Result selection: the application's search reorders its refined hits by
:mod:`sketchanim.core.joint_fit` (S_p minus beta x the 2D joint residual under each result's
camera; ``match.search(fit_beta=, fit_pool=)``): ``--fit 0`` shows the ranking without it,
``--fit BETA`` / ``--fit-pool N`` other settings. ``--consensus`` then chooses among the ``--pool``
results by :mod:`sketchanim.core.consensus` (expected coverage of near-tied poses; not in the
application: it breaks score order), cut to ``--top``.
``--length-error`` (drawn bone lengths off by up to X) and ``--sketches`` (pen sketches through
core.sketchgen + core.sketch) check that the selection does not only fit the jitter model.

Harsher cases (issue 20: a person's joint conventions, bone lengths off by up to 30 %, drawing
error to 15 %, pen sketches, on every shared take at 30 fps with the same take in several
formats, optionally distractor snapshots; 95 % intervals; two variants side by side):
``--harsh`` runs ``bench/_harsh.py`` (``--harsh --help``; bench/README.md, "Harsher robustness").

Run:  python bench/robustness.py [--n 300] [--jitter 0,2,5,10,15] [--seed 1] [--split test]
      python bench/robustness.py --fit 0 --split test     (without the joint fit)
      python bench/robustness.py --pipeline devdata [--baseline]
      python bench/robustness.py --short          (n=40, jitter 0,5: a quick check)
      python bench/robustness.py --harsh [--n 200] [--split test] [--compare] [--distractors 200000]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sketchanim.core import match as M  # noqa: E402
from sketchanim.core.match import types as MT  # noqa: E402  (the module prepare_query reads)

# the pose hit criterion: mean joint distance after the best turn about +Y, mirror allowed
from sketchanim.core.consensus import turned_distance as pose_distance  # noqa: E402
from sketchanim.core.skeleton import CANONICAL_INDEX  # noqa: E402
from sketchanim.core.sketchquery import SketchQuery  # noqa: E402

# the protocol itself (frames, cameras, drawing error, hits) is the one `sketchanim validate` runs
from sketchanim.storage import validation  # noqa: E402
from sketchanim.storage.validation import CANVAS_HEIGHT, QUERY_JOINTS  # noqa: E402, F401

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "out"

TAKE_SETS = {"iclone": ("cmu-iclone",), "cmu": ("cmu-iclone", "cmu-asfamc")}
GOALS = {0.0: (0.98, None), 0.02: (0.85, None), 0.05: (0.70, 0.97)}  # pose hit@1, pose hit@10
ISSUE_BASELINE = {0.0: (0.95, None), 0.02: (0.75, None), 0.05: (0.53, 0.93)}


def eligible_frames(full, fps, split: str = "all"):
    """(clip, frame) pairs at least 0.5 s from both ends (:func:`validation.eligible_frames` of the
    takes ``full``); ``split`` tune/test keeps the frames of alternating one-second blocks."""
    takes, frames = validation.eligible_frames([len(p) for p in full], fps, split)
    return list(zip(takes.tolist(), frames.tolist()))


def make_queries(full, fps, n, rng, split: str = "all"):
    """Random (clip, frame) at least 0.5 s from both ends, uniform over eligible frames
    (:func:`validation.make_queries`)."""
    return validation.make_queries([len(p) for p in full], fps, n, rng, split)


# the drawn figure's tree (for --length-error): joint -> the joint it is drawn from
_DRAWN_PARENT = {"collar": "pelvis", "neck": "collar", "head": "neck", "l_shoulder": "collar", "r_shoulder": "collar",
                 "l_elbow": "l_shoulder", "r_elbow": "r_shoulder", "l_hand": "l_elbow", "r_hand": "r_elbow",
                 "l_hip": "pelvis", "r_hip": "pelvis", "l_knee": "l_hip", "r_knee": "r_hip", "l_foot": "l_knee",
                 "r_foot": "r_knee"}


def wrong_lengths(pts, err, rng):
    """2D joints [18, 2] with every drawn bone's length scaled by U(1-err, 1+err), directions kept
    (children follow their parent), as a person's proportions might be off."""
    out = pts.copy()
    for child, parent in _DRAWN_PARENT.items():  # parents come before children in this table
        c, p = CANONICAL_INDEX[child], CANONICAL_INDEX[parent]
        out[c] = out[p] + (pts[c] - pts[p]) * rng.uniform(1 - err, 1 + err)
    return out


def sketch_of(pose3d, az, el, jitter, rng, length_error: float = 0.0):
    """The jittered, label-shuffled 2D pose of a body-frame pose (:func:`validation.sketch_of`,
    drawn bone lengths first made wrong by up to ``length_error``); returns (Pose2D, swap code)."""
    distort = (lambda pts: wrong_lengths(pts, length_error, rng)) if length_error > 0 else None
    return validation.sketch_of(pose3d, az, el, jitter, rng, distort)


def baseline_search(vectors, pose, grid, top_k=10):
    """Plain exhaustive baseline: fixed camera grid, equal bone weights, no refinement."""
    q = MT.prepare_query(pose, weights=np.ones(M.N_BONES), reliable_length=0.0)
    best = np.full(len(vectors), np.inf)
    for a, e in grid:
        err, _ = M.errors_reference(vectors, q, np.full(len(vectors), a), np.full(len(vectors), e))
        best = np.minimum(best, err)
    return np.argsort(best)[:top_k]


# --------------------------------------------------------------------------- pipelines


def mocap_root() -> Path:
    return Path(os.environ.get("SKETCHANIM_TEST_DATA", REPO.parent / "shared" / "mocap")).resolve()


def build_database(path: Path, folders, jobs: int = 2) -> None:
    """Import ``folders`` of the shared mocap with the project's importer into ``path``."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    tmp = path.with_name(path.name + ".building")
    for p in (tmp, Path(str(tmp) + "-wal"), Path(str(tmp) + "-shm")):
        p.unlink(missing_ok=True)
    t0 = time.perf_counter()
    with Database.open(tmp) as db:
        rep = import_paths(db, [mocap_root() / f for f in folders], jobs=jobs)
        print(f"imported {len(rep.imported)} takes ({len(rep.present)} duplicates, {len(rep.failed)} failed) "
              f"in {time.perf_counter() - t0:.0f} s", flush=True)
        for o in rep.failed:
            print(f"  failed: {o.path}: {o.reason}")
        db.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    for suffix in ("-wal", "-shm"):
        Path(str(tmp) + suffix).unlink(missing_ok=True)
    os.replace(tmp, path)


def search_takes(index, pose, top_k, search_kw, full, fps):
    """match.search on an index over the takes ``full`` (refined on their frames at rates ``fps``);
    returns (take, frame, score, azimuth_deg, elevation_deg, swap) arrays, as every pipeline's query."""
    kw = dict(search_kw)
    kw.setdefault("frames", lambda k: full[k])
    kw.setdefault("fps", lambda k: fps[k])
    res = M.search(index, pose, top_k, **kw)
    return (res.clip_id.astype(np.int64), res.frame.astype(np.int64), res.score, res.azimuth_deg,
            res.elevation_deg, res.swap.astype(np.int64))


class LibraryPipeline:
    """Queries through :meth:`sketchanim.storage.library.Library.query`."""

    def __init__(self, db: Path, search_kw: dict):
        from sketchanim.storage.library import Library

        self.lib = Library(db)
        self.infos = self.lib.clips()
        self.ids = [c.id for c in self.infos]
        self.pos_of = {cid: k for k, cid in enumerate(self.ids)}
        self.full = [np.asarray(self.lib.body_positions(c), np.float64) for c in self.ids]
        self.fps = [c.fps for c in self.infos]
        self.search_kw = search_kw
        n_frames = sum(len(f) for f in self.full)
        self.describe = (f"library {db.name}: {len(self.ids)} takes, {n_frames} frames, {self.lib.n_snapshots} "
                         f"snapshots (importer's 15/45 deg rule, {n_frames / max(1, self.lib.n_snapshots):.1f} "
                         f"frames per snapshot); Library.query with {search_kw or 'its defaults'}")

    def densify(self, step: int) -> None:
        """Diagnosis only: replace the library's snapshots by every ``step``-th stored frame (the
        same full-rate motion and normalisation), queried with :func:`match.search`."""
        pos = np.concatenate([f[::step] for f in self.full]).astype(np.float32)
        cid = np.concatenate([np.full(len(f[::step]), k) for k, f in enumerate(self.full)])
        frm = np.concatenate([np.arange(0, len(f), step) for f in self.full])
        self.dense = M.SnapshotIndex.build(pos, cid, frm, np.asarray(self.fps)[cid])
        self.describe += f"; DIAGNOSIS: snapshots replaced by every {step}th frame ({self.dense.n} snapshots)"

    def query(self, pose, top_k):
        if getattr(self, "dense", None) is not None:
            return search_takes(self.dense, pose, top_k, self.search_kw, self.full, self.fps)
        out = self.lib.query(SketchQuery.of_pose(pose, top_k), **self.search_kw)
        r = out.results
        return (np.array([self.pos_of[x.clip_id] for x in r], np.int64), np.array([x.frame for x in r], np.int64),
                np.array([x.score for x in r]), np.array([x.azimuth_deg for x in r]),
                np.array([x.elevation_deg for x in r]), np.array([M.SWAP_NAMES.index(x.swap) for x in r]))


class DevPipeline:
    """The earlier bench: bvhio positions, every ``step``-th frame, :func:`match.search`."""

    def __init__(self, step: int, search_kw: dict):
        import _devdata

        clips = _devdata.load_iclone()
        pos, cid, frm, fps, full = _devdata.pseudo_db(clips, step)
        self.index = M.SnapshotIndex.build(pos, cid, frm, fps[cid])
        self.full = [np.asarray(f, np.float64) for f in full]
        self.fps = list(fps)
        self.snap = (pos, cid, frm)
        self.search_kw = search_kw
        self.describe = (f"devdata: {len(clips)} takes, {sum(len(f) for f in full)} frames, {self.index.n} "
                         f"snapshots (every {step}th frame); match.search with {search_kw or 'its defaults'}")

    def query(self, pose, top_k):
        return search_takes(self.index, pose, top_k, self.search_kw, self.full, self.fps)


# --------------------------------------------------------------------------- main


def _table(rows, n, seed, split, query="jittered exact projections"):
    lines = [f"n = {n} queries per level, seed {seed}, split {split}; queries: {query}", "",
             "| jitter | take hit@1 | take hit@10 | pose hit@1 | pose hit@10 | goal pose@1 / @10 | issue's plain exhaustive pose@1 / @10 |",
             "|---|---|---|---|---|---|---|"]
    for jit, h in rows:
        g = GOALS.get(jit, (None, None))
        b = ISSUE_BASELINE.get(jit, (None, None))
        fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
        lines.append(f"| {jit * 100:.0f}% | {h[0]:.3f} | {h[1]:.3f} | {h[2]:.3f} | {h[3]:.3f} | "
                     f"{fmt(g[0])} / {fmt(g[1])} | {fmt(b[0])} / {fmt(b[1])} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--harsh" in argv:  # the harsher cases of issue 20: bench/_harsh.py
        import _harsh

        return _harsh.main([a for a in argv if a != "--harsh"])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pipeline", choices=("library", "devdata"), default="library")
    ap.add_argument("--takes", choices=sorted(TAKE_SETS), default="iclone",
                    help="library pipeline: iclone = the 61 cmu-iclone takes (as devdata), cmu = also cmu-asfamc")
    ap.add_argument("--db", type=Path, default=None, help="database (default bench/out/robustness-<takes>.sqlite)")
    ap.add_argument("--rebuild", action="store_true", help="re-import the database")
    ap.add_argument("--n", type=int, default=300, help="queries per jitter level")
    ap.add_argument("--jitter", default="0,2,5,10,15", help="percent of figure height")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--split", choices=("all", "tune", "test"), default="all")
    ap.add_argument("--short", action="store_true", help="quick check: n=40, jitter 0,5")
    ap.add_argument("--top", type=int, default=10, help="results asked for (hit@10 uses the first 10)")
    ap.add_argument("--step", type=int, default=4, help="devdata: snapshot = every STEP-th frame")
    ap.add_argument("--dense-step", type=int, default=0,
                    help="library, diagnosis: snapshots = every K-th stored frame instead of the 15/45 rule")
    ap.add_argument("--baseline", action="store_true", help="devdata: also run the plain exhaustive baseline")
    ap.add_argument("--exhaustive", action="store_true", help="refine every snapshot (no staging)")
    ap.add_argument("--no-frames", action="store_true", help="no full-rate frame refinement")
    ap.add_argument("--fine-views", default=None)
    ap.add_argument("--fine-starts", type=int, default=None)
    ap.add_argument("--keep", type=float, default=None, help="fraction kept by the coarse pass")
    ap.add_argument("--min-keep", type=int, default=None)
    ap.add_argument("--coarse", choices=("fit", "coded"), default=None,
                    help="the coarse pass: fitted start cameras (the default for sketches of 10 bones or more) "
                         "or the coded start views (SearchPlan.fit_start False)")
    ap.add_argument("--window", type=float, default=None, help="frame refinement half window (s)")
    ap.add_argument("--refine-top", type=int, default=None, help="hits refined on full-rate frames")
    ap.add_argument("--suppress", type=float, default=None, help="one result per this many seconds of a clip")
    ap.add_argument("--reliable", type=float, default=None, help="override match.RELIABLE_LENGTH")
    ap.add_argument("--weights", default="", help="override kind weights, e.g. shoulder=0.3,hip=0.3")
    ap.add_argument("--length-power", type=float, default=None,
                    help="bone weights x min(length / (knee x size), 1)^P (core.bone_weights.length_factor; knee = --reliable)")
    ap.add_argument("--fit", type=float, default=None, metavar="BETA",
                    help="match.search's joint-fit weight fit_beta (default core.joint_fit.DEFAULT_BETA, "
                         "the application's; 0: angle scores only, the ranking before the fit)")
    ap.add_argument("--fit-pool", type=int, default=None, help="match.search's fit_pool (hits refined and refitted)")
    ap.add_argument("--length-error", type=float, default=0.0, metavar="X",
                    help="robustness of --fit: every drawn bone's length x U(1-X, 1+X) (directions kept) before the jitter")
    ap.add_argument("--sketches", action="store_true",
                    help="queries are synthetic pen sketches (core.sketchgen) reconstructed by core.sketch "
                         "(jitter levels then ignored: one level)")
    ap.add_argument("--consensus", action="store_true",
                    help="order the results by core.consensus.select (expected coverage of the near-tied poses)")
    ap.add_argument("--pool", type=int, default=20,
                    help="--consensus: results (all refined on full-rate frames) it chooses from")
    ap.add_argument("--tau", type=float, default=None, help="--consensus: score temperature")
    ap.add_argument("--radius", type=float, default=None, help="--consensus: same-pose radius (stature)")
    ap.add_argument("--self-weight", type=float, default=None, help="--consensus: extra weight of a candidate's own score")
    ap.add_argument("--dump", type=Path, default=None, help="save every query's results to this .npz")
    args = ap.parse_args(argv)
    if args.short:
        args.n, args.jitter = 40, "0,5"

    # levers: module constants read by match.prepare_query at call time (in match.types)
    if args.reliable is not None:
        MT.RELIABLE_LENGTH = args.reliable
    for item in filter(None, args.weights.split(",")):
        kind, val = item.split("=")
        hit = [i for i, name in enumerate(M.BONE_NAMES) if name == kind or name[2:] == kind]
        if not hit:
            ap.error(f"--weights: no bone kind {kind!r} (kinds: {', '.join(k[0] for k in M.BONE_KINDS)})")
        M.BONE_WEIGHT[hit] = float(val)
    if args.length_power is not None:
        from sketchanim.core import bone_weights

        base_prepare = MT.prepare_query
        knee = MT.RELIABLE_LENGTH if args.reliable is None else args.reliable

        def prepare(pose, weights=None, reliable_length=None):
            w = M.BONE_WEIGHT if weights is None else np.asarray(weights, np.float64)
            length, size = bone_weights.sketched_lengths(pose.points, pose.present, M.BONE_FROM, M.BONE_TO)
            f = bone_weights.length_factor(length, size, knee=knee, power=args.length_power)
            return base_prepare(pose, weights=w * f, reliable_length=0.0)

        MT.prepare_query = prepare  # match.types._as_query calls it by module name

    plan_kw = {k: v for k, v in (("fine_views", args.fine_views), ("fine_starts", args.fine_starts),
                                  ("keep_fraction", args.keep), ("min_keep", args.min_keep)) if v is not None}
    if args.exhaustive:
        plan_kw["exhaustive"] = True
    if args.coarse:
        plan_kw["fit_start"] = args.coarse == "fit"
    search_kw = dict(plan_kw)
    for k, v in (("window_s", args.window), ("refine_top", args.refine_top), ("suppress_s", args.suppress),
                 ("fit_beta", args.fit), ("fit_pool", args.fit_pool)):
        if v is not None:
            search_kw[k] = v
    if args.no_frames:
        search_kw["frames"] = None

    if args.consensus:
        search_kw.setdefault("refine_top", args.pool)
    t0 = time.perf_counter()
    if args.pipeline == "library":
        db = args.db or OUT / f"robustness-{args.takes}.sqlite"
        OUT.mkdir(parents=True, exist_ok=True)
        if args.rebuild or not db.exists():
            print(f"importing {', '.join(TAKE_SETS[args.takes])} into {db} ...", flush=True)
            build_database(db, TAKE_SETS[args.takes])
        pipe = LibraryPipeline(db, search_kw)
        if args.dense_step:
            pipe.densify(args.dense_step)
    else:
        pipe = DevPipeline(args.step, search_kw)
    print(pipe.describe)
    full, fps = pipe.full, pipe.fps
    print(f"plan: {dataclasses.replace(M.DEFAULT_PLAN, **plan_kw) if plan_kw else M.DEFAULT_PLAN}")
    kinds = {n[2:] if n[:2] in ("l_", "r_") else n: float(w) for n, w in zip(M.BONE_NAMES, M.BONE_WEIGHT)}
    if args.consensus:
        from sketchanim.core import consensus

        ckw = {k: v for k, v in (("tau", args.tau), ("radius", args.radius), ("self_weight", args.self_weight))
               if v is not None}
        print(f"consensus: results chosen by core.consensus.select among {args.pool} refined results "
              f"(tau {ckw.get('tau', consensus.DEFAULT_TAU)}, radius {ckw.get('radius', consensus.DEFAULT_RADIUS)}, "
              f"self_weight {ckw.get('self_weight', consensus.DEFAULT_SELF_WEIGHT)})")
        base_query = pipe.query

        def chosen(pose, top_k):
            res = base_query(pose, max(args.pool, top_k))
            if not len(res[0]):
                return res
            poses = np.stack([full[k][f] for k, f in zip(res[0], res[1])])
            score = np.asarray(res[2], np.float64)
            order = consensus.select(score, consensus.pose_distances(poses), top_k, **ckw)
            return tuple(np.asarray(a)[order] for a in res)

        pipe.query = chosen
    print(f"weights: {kinds}; reliable_length={MT.RELIABLE_LENGTH}"
          + (f"; length power {args.length_power}" if args.length_power is not None else "")
          + f"  (set up in {time.perf_counter() - t0:.1f} s)", flush=True)
    grid = [(math.radians(a), math.radians(e)) for a in range(-180, 180, 20) for e in range(-85, 90, 10)]
    flat = pipe.index.flat_vectors() if args.baseline and args.pipeline == "devdata" else None
    rows, dump = [], {}
    if args.sketches:
        args.jitter = "0"
        from sketch_matching import sketch_camera
        from sketchanim.core.sketch import SketchError, reconstruct
        from sketchanim.core.sketchgen import generate_sketch

        def pen_sketch(pose3d, az, el, rng):
            g = generate_sketch(pose3d, rng, camera=sketch_camera(pose3d, az, el, rng))
            try:
                return reconstruct(g.sketch).to_pose2d()
            except SketchError:
                return None
    R = max(args.top, 10)
    for jit in [float(j) / 100 for j in args.jitter.split(",")]:
        rng = np.random.default_rng(args.seed)
        qs = make_queries(full, fps, args.n, rng, args.split)
        hits = np.zeros(4)
        bhits = np.zeros(4)
        times = []
        rec_fail = 0
        rec = {k: [] for k in ("clip", "frame", "az", "el", "swap_true", "points", "r_clip", "r_frame", "r_score",
                               "r_az", "r_el", "r_swap", "r_dist")}
        for c, f in qs:
            az, el = validation.random_camera(rng)
            if args.sketches:
                pose, sw_true = pen_sketch(full[c][f], az, el, rng), -1
                if pose is None:
                    rec_fail += 1
                    continue
            else:
                pose, sw_true = sketch_of(full[c][f], az, el, jit, rng, args.length_error)
            t1 = time.perf_counter()
            rc, rf, rs, ra, re_, rw = pipe.query(pose, args.top)
            times.append(time.perf_counter() - t1)
            poses = np.stack([full[k][fr] for k, fr in zip(rc, rf)]) if len(rc) else np.zeros((0, 18, 3))
            hits += validation.score_results(rc, rf, poses, c, f, fps[c], full[c][f])
            dist = pose_distance(poses, full[c][f]) if len(rc) else np.zeros(0)
            if args.dump is not None:
                pad = lambda a, v: np.r_[a, np.full(R - len(a), v)][:R]  # noqa: E731
                for k, v in (("clip", c), ("frame", f), ("az", az), ("el", el), ("swap_true", sw_true),
                             ("points", pose.points), ("r_clip", pad(rc, -1)), ("r_frame", pad(rf, -1)),
                             ("r_score", pad(rs, np.nan)), ("r_az", pad(ra, np.nan)), ("r_el", pad(re_, np.nan)),
                             ("r_swap", pad(rw, -1)), ("r_dist", pad(dist, np.inf))):
                    rec[k].append(v)
            if flat is not None:
                pos, cid, frm = pipe.snap
                top = baseline_search(flat, pose, grid)
                bsame = (cid[top] == c) & (np.abs(frm[top] - f) / fps[c] <= 0.5)
                bclose = pose_distance(pos[top], full[c][f]) <= 0.05
                bhits += [bsame[:1].any(), bsame.any(), bclose[:1].any(), bclose.any()]
        hits /= len(qs)  # a sketch that fails to reconstruct counts as a miss
        bhits /= len(qs)
        if rec_fail:
            print(f"  {rec_fail} sketches failed to reconstruct (counted as misses)")
        rows.append((jit, hits))
        if args.dump is not None:
            for k, v in rec.items():
                dump[f"j{round(jit * 100)}_{k}"] = np.asarray(v)
        print(f"jitter {jit * 100:4.0f}%: take@1 {hits[0]:.3f} take@10 {hits[1]:.3f} "
              f"pose@1 {hits[2]:.3f} pose@10 {hits[3]:.3f}  (median {np.median(times) * 1e3:.0f} ms/query)"
              + (f"  | plain exhaustive here: take@1 {bhits[0]:.3f} take@10 {bhits[1]:.3f} pose@1 {bhits[2]:.3f} "
                 f"pose@10 {bhits[3]:.3f}" if flat is not None else ""), flush=True)
    print()
    query = ("synthetic pen sketches (core.sketchgen), reconstructed (core.sketch); the jitter column is 0"
             if args.sketches else "jittered exact projections"
             + (f", bone lengths x U(1 -+ {args.length_error})" if args.length_error else ""))
    print(_table(rows, args.n, args.seed, args.split, query))
    if args.dump is not None:
        np.savez_compressed(args.dump, **dump)
        print(f"results saved to {args.dump}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
