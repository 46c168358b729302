"""Frame coverage of the full-rate frame refinement: does the exact source frame come back first?

Issue 20, "never lose a frame the library holds": with no drawing error the source frame must be
the first result whenever the library holds it. The shared CMU Acclaim takes (120 fps) are
written as BVH at 120, 60 and 30 fps (every 1st, 2nd, 4th frame; ``bench/out/refine-coverage/``,
gitignored) and imported with the project's importer (the 15/45 deg snapshot rule), one library
per rate. Queries: random frames at least 0.5 s from a take's ends, seen from random cameras
(the protocol of :mod:`sketchanim.storage.validation`), projected exactly (or with ``--jitter``
drawing error), left/right labels shuffled, answered by :meth:`Library.query`.

Printed per rate and variant (the application's default and each ``--variant NAME=k=v,...``
of ``Library.query`` keywords, e.g. ``old=refine_margin=None`` for the windows of the best
hits; run interleaved query by query, the same queries):

* frame@1 / frame@10: the first / a top-10 result is the source take within +-1 frame;
* pose hit@1 / @10: a result's pose within 5 % of stature of the source's (bench/robustness.py);
* the median and 90th percentile query time (ms, wall).

``--latency N``: the same for :func:`match.search` with frames on N snapshots, the 30 fps
library and turned (half mirrored) copies of it as distractors (any copy's source frame counts:
it draws the same figure from a turned camera), at 0 % and 2 %.

Run:  python bench/refine_coverage.py [--n 200] [--rates 30,60,120] [--seed 1] [--split test]
      python bench/refine_coverage.py --jitter 0.05 --variant old=refine_margin=None
      python bench/refine_coverage.py --rates 30 --n 10 --latency 200000 --variant old=refine_margin=None
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harsh import setting_value  # noqa: E402

from robustness import build_database, mocap_root  # noqa: E402

from sketchanim.core.skeleton import MIRROR_INDEX, Motion, Skeleton  # noqa: E402
from sketchanim.core.sketchquery import SketchQuery  # noqa: E402
from sketchanim.storage import validation  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "out" / "refine-coverage"
MOCAP_FOLDER = "cmu-asfamc"


def _depth_first(sk: Skeleton) -> np.ndarray:
    """The joint order of ``sk`` depth first (BVH needs it; an ASF lists bones in any order)."""
    kids = {j: [] for j in range(sk.n_joints)}
    for j, p in enumerate(sk.parents):
        if p >= 0:
            kids[int(p)].append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(kids[j]))
    return np.array(order, np.int64)


def write_resampled(root: Path, rates=(120, 60, 30)) -> dict[int, Path]:
    """BVH copies of every AMC take under ``root`` at each rate of ``rates`` (120 divided by a
    whole number: every k-th frame); returns rate -> folder. Existing files are kept."""
    from sketchanim.storage.asfamc import load_amc
    from sketchanim.storage.bvh_writer import write_bvh

    folders = {r: OUT / f"bvh{r}" for r in rates}
    amcs = sorted(p for p in (root / MOCAP_FOLDER).rglob("*.amc") if "crlf" not in str(p))
    for amc in amcs:
        todo = [r for r in rates if not (folders[r] / f"{amc.stem}.bvh").exists()]
        if not todo:
            continue
        try:
            doc = load_amc(amc)
        except (OSError, ValueError) as exc:
            print(f"  skipped {amc.name}: {exc}")
            continue
        sk, m = doc.skeleton, doc.motion
        o = _depth_first(sk)
        inv = np.empty_like(o)
        inv[o] = np.arange(len(o))
        parents = np.array([-1 if sk.parents[j] < 0 else inv[sk.parents[j]] for j in o], np.int64)
        sk2 = Skeleton(tuple(sk.names[j] for j in o), parents, sk.offsets[o],
                       tuple(sk.orders[j] for j in o) if sk.orders else ())
        for r in todo:
            k = int(round(m.fps / r))
            tr = None if m.translations is None else m.translations[::k][:, o]
            mk = Motion(sk2, m.rotations[::k][:, o], m.root_positions[::k], m.fps / k, tr)
            folders[r].mkdir(parents=True, exist_ok=True)
            write_bvh(folders[r] / f"{amc.stem}.bvh", sk2, mk)
    return folders


def library_for(rate: int, folder: Path, rebuild: bool = False):
    """The library of the takes of ``folder`` (imported into ``bench/out/refine-coverage/cmuRATE.sqlite``
    the first time, or again with ``rebuild``)."""
    from sketchanim.storage.library import Library

    db = OUT / f"cmu{rate}.sqlite"
    if rebuild or not db.exists():
        build_database(db, [folder.resolve()], jobs=2)
    return Library(db)


VARIANTS = {
    "default": {},
}


def run_rate(lib, n: int, rng, variants: dict, top: int = 10, jitter: float = 0.0, split: str = "all"):
    """Queries of random frames of ``lib`` drawn with ``jitter`` drawing error, every variant
    interleaved; returns (hits [n, 4] per variant: frame@1, frame@10, pose@1, pose@10; times
    per variant; misses per variant; snapshots; frames; takes)."""
    from sketchanim.core.consensus import turned_distance

    infos = lib.clips()
    ids = [c.id for c in infos]
    full = [np.asarray(lib.body_positions(c), np.float64) for c in ids]
    pos_of = {c: k for k, c in enumerate(ids)}
    fps = [c.fps for c in infos]
    queries = validation.make_queries([len(p) for p in full], fps, n, rng, split)
    cams = [validation.random_camera(rng) for _ in queries]
    hits = {v: np.zeros((len(queries), 4), bool) for v in variants}
    times = {v: [] for v in variants}
    misses = {v: [] for v in variants}
    lib.query(SketchQuery.of_pose(validation.sketch_of(full[0][len(full[0]) // 2], 0.3, 0.2, 0.0, rng)[0], top))
    for i, (take, frame) in enumerate(queries):
        az, el = cams[i]
        pose, _ = validation.sketch_of(full[take][frame], az, el, jitter, rng)
        order = list(variants)
        if i % 2:
            order.reverse()  # interleaved: neither variant always runs on a warm cache
        for v in order:
            t0 = time.perf_counter()
            out = lib.query(SketchQuery.of_pose(pose, top), **variants[v])
            times[v].append((time.perf_counter() - t0) * 1e3)
            r = out.results
            ok = [x.clip_id == ids[take] and abs(x.frame - frame) <= 1 for x in r[:top]]
            near = [turned_distance(full[pos_of[x.clip_id]][x.frame], full[take][frame]) < 0.05 for x in r[:top]]
            hits[v][i] = (bool(ok and ok[0]), any(ok), bool(near and near[0]), any(near))
            if not ok or not ok[0]:
                misses[v].append((ids[take], frame, r[0].clip_id if r else -1, r[0].frame if r else -1,
                                  r[0].score if r else float("nan")))
    return hits, times, misses, lib.n_snapshots, sum(len(f) for f in full), len(ids)


def _turn(p: np.ndarray, yaw: float, mirror: bool) -> np.ndarray:
    """Body-frame poses [..., 18, 3] mirrored (left for right) when ``mirror``, then turned by ``yaw``
    about +Y (bench/latency.py's augmentation: another pose to the matcher)."""
    if mirror:
        p = p[..., MIRROR_INDEX, :] * np.array([-1.0, 1.0, 1.0], np.float32)
    c, s = np.cos(yaw), np.sin(yaw)
    out = p.astype(np.float32, copy=True)
    out[..., 0], out[..., 2] = c * p[..., 0] + s * p[..., 2], -s * p[..., 0] + c * p[..., 2]
    return out


class Augmented:
    """A library's snapshots and full-rate clips, with turned (half of them mirrored) copies of
    every clip as distractors up to ``n`` snapshots; copy 0 is the library itself."""

    def __init__(self, lib, n: int, rng):
        from sketchanim.core import match as M

        idx = lib._index
        infos = lib.clips()
        self.base = {c.id: np.asarray(lib.body_positions(c.id), np.float32) for c in infos}
        self.rate = {c.id: float(c.fps) for c in infos}
        self.stride = max(self.base) + 1
        copies = -(-n // idx.n)
        pos = np.stack([self.base[int(c)][int(f)] for c, f in zip(idx.clip_ids[:idx.n], idx.frames[:idx.n])])
        self.turns = [(0.0, False)] + [(float(rng.uniform(-np.pi, np.pi)), bool(r % 2)) for r in range(1, copies)]
        parts, cids, frames, fps = [], [], [], []
        for r, (yaw, mirror) in enumerate(self.turns):
            parts.append(pos if r == 0 else _turn(pos, yaw, mirror))
            cids.append(idx.clip_ids[:idx.n] + r * self.stride)
            frames.append(idx.frames[:idx.n])
            fps.append(np.array([self.rate[int(c)] for c in idx.clip_ids[:idx.n]]))
        self.index = M.SnapshotIndex.build(np.concatenate(parts)[:n], np.concatenate(cids)[:n],
                                           np.concatenate(frames)[:n], np.concatenate(fps)[:n])
        self._cache: dict[int, np.ndarray] = {}
        for c in np.unique(self.index.clip_ids).tolist():  # turned once here, not inside a timed query
            self.frames(c)

    def frames(self, clip: int) -> np.ndarray:
        got = self._cache.get(clip)
        if got is None:
            r, c = divmod(int(clip), self.stride)
            yaw, mirror = self.turns[r]
            got = self._cache[clip] = self.base[c] if r == 0 else _turn(self.base[c], yaw, mirror)
        return got

    def fps(self, clip: int) -> float:
        return self.rate[int(clip) % self.stride]


def run_latency(lib, n_snap: int, n: int, rng, variants: dict, jitter: float, top: int = 10):
    """``match.search`` with frame refinement on ``n_snap`` snapshots (the library and its turned
    copies), the variants interleaved; returns (hits [n, 2] per variant, times per variant)."""
    from sketchanim.core import match as M

    aug = Augmented(lib, n_snap, rng)
    ids = sorted(aug.base)
    full = [aug.base[c] for c in ids]
    queries = validation.make_queries([len(p) for p in full], [aug.rate[c] for c in ids], n, rng, "all")
    cams = [validation.random_camera(rng) for _ in queries]
    hits = {v: np.zeros((len(queries), 2), bool) for v in variants}
    times = {v: [] for v in variants}
    M.search(aug.index, validation.sketch_of(full[0][len(full[0]) // 2], 0.3, 0.2, 0.0, rng)[0], top,
             frames=aug.frames, fps=aug.fps)
    for i, (take, frame) in enumerate(queries):
        pose, _ = validation.sketch_of(full[take][frame], *cams[i], jitter, rng)
        order = list(variants)
        if i % 2:
            order.reverse()
        for v in order:
            t0 = time.perf_counter()
            m = M.search(aug.index, pose, top, frames=aug.frames, fps=aug.fps, **variants[v])
            times[v].append((time.perf_counter() - t0) * 1e3)
            # a turned or mirrored copy of the source clip seen from the turned camera draws the
            # same figure: any copy's source frame counts
            ok = (m.clip_id % aug.stride == ids[take]) & (np.abs(m.frame - frame) <= 1)
            hits[v][i] = (bool(len(ok) and ok[0]), bool(ok.any()))
    return hits, times, aug.index.n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200, help="queries per rate")
    ap.add_argument("--rates", default="30,60,120")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rebuild", action="store_true")
    ap.add_argument("--jitter", type=float, default=0.0, help="drawing error (fraction of figure height)")
    ap.add_argument("--split", choices=("all", "tune", "test"), default="all",
                    help="query frames from one half of the one-second blocks (tune levers on one, report the other)")
    ap.add_argument("--show-misses", action="store_true")
    ap.add_argument("--latency", type=int, default=0, metavar="N",
                    help="also time match.search with frames on N snapshots (the 30 fps library and turned copies)")
    ap.add_argument("--latency-queries", type=int, default=60)
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=KW",
                    help="another setting run beside the default, e.g. wide=refine_top=1000,window_s=1.0")
    args = ap.parse_args(argv)
    for spec in args.variant:
        name, _, kw = spec.partition("=")
        VARIANTS[name] = {k: setting_value(v) for k, v in (item.split("=", 1) for item in kw.split(",") if item)}
    rates = [int(r) for r in args.rates.split(",")]
    root = mocap_root()
    folders = write_resampled(root, tuple(sorted(set(rates) | {120}, reverse=True)))
    for rate in rates:
        lib = library_for(rate, folders[rate], args.rebuild)
        rng = np.random.default_rng(args.seed)
        hits, times, misses, n_snap, n_frames, n_takes = run_rate(lib, args.n, rng, VARIANTS, jitter=args.jitter,
                                                                  split=args.split)
        print(f"\n{rate} fps: {n_takes} takes, {n_frames} frames, {n_snap} snapshots "
              f"({n_frames / max(1, n_snap):.1f} frames per snapshot), {len(hits['default'])} queries at "
              f"{args.jitter * 100:g} % drawing error, split {args.split}, seed {args.seed}")
        print("| variant | frame@1 | frame@10 | pose hit@1 | pose hit@10 | median ms | p90 ms |")
        print("|---|---|---|---|---|---|---|")
        for v in VARIANTS:
            h, t = hits[v], np.asarray(times[v])
            print(f"| {v} | {h[:, 0].mean():.3f} | {h[:, 1].mean():.3f} | {h[:, 2].mean():.3f} | {h[:, 3].mean():.3f} "
                  f"| {np.median(t):.1f} | {np.percentile(t, 90):.1f} |")
            if args.show_misses:
                for mm in misses[v]:
                    print("   miss", v, mm)
        sys.stdout.flush()
    if args.latency:
        lib = library_for(30, folders[30])
        for jitter in (0.0, 0.02):
            rng = np.random.default_rng(args.seed)
            hits, times, n_snap = run_latency(lib, args.latency, args.latency_queries, rng, VARIANTS, jitter)
            print(f"\nmatch.search with frames on {n_snap} snapshots (the 30 fps library and turned, half mirrored "
                  f"copies), {args.latency_queries} queries at {jitter * 100:g} % drawing error, seed {args.seed}")
            print("| variant | frame@1 | frame@10 | median ms | p90 ms |")
            print("|---|---|---|---|---|")
            for v in VARIANTS:
                h, t = hits[v], np.asarray(times[v])
                print(f"| {v} | {h[:, 0].mean():.3f} | {h[:, 1].mean():.3f} | {np.median(t):.1f} | "
                      f"{np.percentile(t, 90):.1f} |")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
