"""Tuning the joint-fit rerank (:mod:`sketchanim.core.joint_fit`) on recorded candidate pools.

The rerank only reorders the refined hits of a query, so its settings can be measured without
asking the library again: ``record`` runs ``bench/_harsh.py``'s trials (the same frames,
cameras, drawings) through :meth:`Library.query` with a large ``fit_pool`` and saves what the
rerank saw for every trial (the drawing, every pooled hit's body-frame pose, its two cameras and
their angle scores, clip and time, its distance to the true pose); ``evaluate`` reranks those
pools under settings of :func:`sketchanim.core.joint_fit.residuals` and prints pose hit@1 / @10
and take hit@1 per case and level. A pool of ``fit_pool = K`` is the first K pooled hits (they
are picked by angle score before the fit, and the refinement does not depend on the pool).

Run:  python bench/joint_scoring.py record --split tune --n 150 --out bench/out/jf-tune.npz
      python bench/joint_scoring.py evaluate bench/out/jf-tune.npz --variant "" --variant "conventions=1"
      python bench/joint_scoring.py live --split test --n 150 --variant "conventions=0,loss=mean" --variant ""

``eh.NAME=value`` items of ``evaluate`` set :mod:`sketchanim.core.expected_hits` settings (``eh.ON=0``: the
joint-fit order alone); ``cr.NAME=value`` items set :mod:`sketchanim.core.camera_refit` settings of a
loose drawing's camera refit (``cr.TOP``, ``cr.CAMERAS``, ``cr.OBJECTIVE``, ``cr.STEPS=6/3/1.5``; ``cr.ON=0``: no
refit, default ``joint_fit.CAMERA_REFIT``), as the search applies it; its pose distances between
pooled hits are computed once and cached beside the recording (``<file>.dist.npy``).

``live`` asks the library for every trial under both variants in turn (module settings of
joint_fit patched around each query: Library.query passes only ``fit_beta`` / ``fit_pool``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _harsh
import _heldout
from sketchanim.core import camera_refit as CR
from sketchanim.core import expected_hits as EH
from sketchanim.core import joint_fit as JF
from sketchanim.core.consensus import pose_distances, turned_distance
from sketchanim.core.match import staged_search as SS
from sketchanim.core.sketchquery import SketchQuery

REPO = Path(__file__).resolve().parents[1]


class _Recorder:
    """Patches joint_fit.residuals / rerank_scores and staged_search.suppress to keep what the
    rerank of the covered search saw (two cameras per hit, then the final suppression)."""

    def __init__(self):
        self.calls = []
        self.last_suppress = None
        self._res, self._rr, self._sup = JF.residuals, JF.rerank_scores, SS.suppress

    def __enter__(self):
        rec = self

        def residuals(points, present, poses, az, el, lr_known=False, **kw):
            rec.calls.append({"points": np.array(points), "present": np.array(present), "body": np.array(poses),
                              "az": np.array(az), "el": np.array(el), "lr": bool(lr_known)})
            return rec._res(points, present, poses, az, el, lr_known, **kw)

        def rerank_scores(scores, residual, beta=JF.DEFAULT_BETA):
            if rec.calls:
                rec.calls[-1]["score"] = np.array(scores, np.float64)
            return rec._rr(scores, residual, beta)

        def suppress(clip_ids, times, order, k, suppress_s):
            rec.last_suppress = (np.array(clip_ids), np.array(times))
            return rec._sup(clip_ids, times, order, k, suppress_s)

        JF.residuals, JF.rerank_scores, SS.suppress = residuals, rerank_scores, suppress
        return self

    def __exit__(self, *exc):
        JF.residuals, JF.rerank_scores, SS.suppress = self._res, self._rr, self._sup


def record(args) -> None:
    from sketchanim.storage.library import Library

    db = args.db or _heldout.default_path(_harsh.OUT, args.fps, 0)
    lib = Library(db)
    trials = _heldout.Trials(lib, args.n, args.seed, args.split)
    lib.warm_up()
    cases = args.cases.split(",")
    levels = [float(j) / 100 for j in args.jitter.split(",")]
    out: dict[str, list] = {k: [] for k in ("case", "level", "trial", "points", "present", "lr", "n", "body", "az1",
                                            "el1", "s1", "az2", "el2", "s2", "clip", "time", "dist", "same")}
    t0 = time.perf_counter()
    P = args.pool
    for case in cases:
        for level in levels:
            for i, (cid, f, az, el) in enumerate(trials.trials):
                pose = _harsh.drawing(case, trials.pose(cid, f), az, el, level, args.seed, i)
                rec = None
                if pose is not None:
                    with _Recorder() as rec:
                        lib.query(SketchQuery.of_pose(pose, 10), fit_pool=P)
                ok = rec is not None and len(rec.calls) >= 2 and rec.last_suppress is not None
                body = np.zeros((P, 18, 3))
                cols = {k: np.full(P, np.nan) for k in ("az1", "el1", "s1", "az2", "el2", "s2", "time", "dist")}
                clip, same, n = np.full(P, -1), np.zeros(P, bool), 0
                if ok:
                    a, b = rec.calls[-2], rec.calls[-1]
                    n = len(a["body"])
                    body[:n] = a["body"]
                    for k, c, key in (("az1", a, "az"), ("el1", a, "el"), ("s1", a, "score"), ("az2", b, "az"),
                                      ("el2", b, "el"), ("s2", b, "score")):
                        cols[k][:n] = c[key]
                    cl, tm = rec.last_suppress
                    clip[:n], cols["time"][:n] = cl, tm
                    cols["dist"][:n] = turned_distance(a["body"], trials.pose(cid, f))
                    same[:n] = (cl == cid) & (np.abs(tm - f / trials.fps[cid]) <= 0.5)
                    pts, pres, lr = a["points"], a["present"], a["lr"]
                else:
                    pts, pres, lr = np.full((18, 2), np.nan), np.zeros(18, bool), False
                for k, v in (("case", case), ("level", level), ("trial", i), ("points", pts), ("present", pres),
                             ("lr", lr), ("n", n), ("body", body), ("clip", clip), ("same", same), *cols.items()):
                    out[k].append(v)
            print(f"{case} {level:.2f} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    np.savez_compressed(args.out, **{k: np.asarray(v) for k, v in out.items()})
    print(f"saved {args.out}")


def parse(spec: str) -> dict:
    kw = {}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        k, v = item.split("=", 1)
        kw[k.strip()] = _harsh.setting_value(v.strip())
    return kw


_FIT_CACHE: dict = {}


def pool_distances(d: dict, path: Path | None = None) -> np.ndarray:
    """Pairwise pose distances of every recorded pool ([trials, P, P] float16, units of stature;
    :func:`sketchanim.core.consensus.pose_distances`), cached beside the recording as
    ``<file>.dist.npy``."""
    cache = None if path is None else path.with_suffix(".dist.npy")
    if cache is not None and cache.exists():
        out = np.load(cache)
        if out.shape[:2] == d["body"].shape[:2]:
            return out
    P = d["body"].shape[1]
    out = np.zeros((len(d["n"]), P, P), np.float16)
    for i, n in enumerate(d["n"]):
        if n:
            out[i, :n, :n] = pose_distances(d["body"][i][:n])
    if cache is not None:
        np.save(cache, out)
    return out


def rerank_hits(d: dict, i: int, kw: dict) -> np.ndarray:
    """pose@1, pose@10, take@1 of recorded trial ``i`` reranked with ``kw`` (``beta``, ``pool``,
    :func:`JF.residuals` keywords, ``cr.NAME`` settings of the camera refit (:func:`_refit`; applied
    where 1 - the best fit score >= ``EH.GATE``) and ``eh.NAME`` settings of
    :mod:`sketchanim.core.expected_hits`: with ``eh.ON`` true the pool is put in :func:`EH.rank`
    order, given the joint residual of each hit's chosen camera, which needs ``d["pair"]`` from
    :func:`pool_distances`)."""
    kw = dict(kw)
    eh = {k[3:]: kw.pop(k) for k in list(kw) if k.startswith("eh.")}
    cr = {k[3:]: kw.pop(k) for k in list(kw) if k.startswith("cr.")}
    beta = float(kw.pop("beta", JF.DEFAULT_BETA))
    pool = int(kw.pop("pool", SS.FIT_POOL))
    n = min(int(d["n"][i]), pool)
    if n == 0:
        return np.zeros(3)
    key = (i, n, beta, tuple(sorted(kw.items())), tuple(sorted(cr.items())))
    cached = _FIT_CACHE.get(key)
    if cached is None:
        body = d["body"][i][:n]
        fs, rs = [], []
        for c in ("1", "2"):
            r = JF.residuals(d["points"][i], d["present"][i], body, d["az" + c][i][:n], d["el" + c][i][:n],
                             bool(d["lr"][i]), **kw)
            rs.append(r)
            fs.append(np.clip(JF.rerank_scores(d["s" + c][i][:n], r, beta), 0, 1))
        # as the search: of the two cameras the one whose joints land better, and its residual
        second = fs[1] > fs[0]
        score, resid = np.where(second, fs[1], fs[0]), np.where(second, rs[1], rs[0])
        if cr.get("ON", JF.CAMERA_REFIT) and EH.loose(score):
            # a loose drawing: as the search, every pooled hit's cameras refitted to the drawn joints
            score, r2, done = _refit(d, i, n, fs, beta, {k: v for k, v in cr.items() if k != "ON"})
            resid = np.where(done, r2, resid)
        cached = _FIT_CACHE[key] = (score, resid)
    score, resid = cached
    order = np.lexsort((d["time"][i][:n], d["clip"][i][:n], -score))
    if eh.pop("ON", EH.ON):
        pair = d["pair"][i][:n, :n].astype(np.float64)[np.ix_(order, order)]
        saved = {k: getattr(EH, k) for k in eh}
        try:
            for k, v in eh.items():
                setattr(EH, k, v)
            order = order[EH.rank(score[order], pair, 10, resid=resid[order])]
        finally:
            for k, v in saved.items():
                setattr(EH, k, v)
    close = d["dist"][i][:n][order] <= 0.05
    return np.array([close[:1].any(), close[:10].any(), d["same"][i][:n][order][:1].any()], float)


def _refit(d: dict, i: int, n: int, fs, beta: float, cr: dict):
    """Fit scores and residuals [n] of trial ``i``'s pool after :func:`CR.refit_pool` (``cr``: its
    keywords ``top``, ``cameras``, ``objective``, ``steps``: ``cr.STEPS=6/3/1.5``), given the two
    cameras' fit scores ``fs``; also which hits were refitted (their residual is the refit's)."""
    from sketchanim.core.match.types import prepare_query
    from sketchanim.core.pose2d import Pose2D

    pts, pres, lr = d["points"][i], d["present"][i].astype(bool), bool(d["lr"][i])
    q = prepare_query(Pose2D(np.where(pres[:, None], pts, np.nan), pres, lr))
    zero = np.zeros(n, np.int64)
    cams = [(fs[j], d["az" + c][i][:n], d["el" + c][i][:n], zero) for j, c in enumerate("12")]
    kw = {k.lower(): v for k, v in cr.items()}
    if "steps" in kw and not isinstance(kw["steps"], (tuple, list)):
        kw["steps"] = tuple(float(x) for x in str(kw["steps"]).split("/"))
    score, _, _, resid, _, done = CR.refit_pool(pts, pres, d["body"][i][:n], cams, lr, q, beta, **kw)
    return score, resid, done


def evaluate(args) -> None:
    d = dict(np.load(args.file))
    variants = args.variant or [""]
    if any("eh." in v for v in variants) or EH.ON:
        d["pair"] = pool_distances(d, args.file)
    cases = list(dict.fromkeys(d["case"].tolist()))
    levels = sorted(set(d["level"].tolist()))
    res = {}
    t0 = time.perf_counter()
    for spec in variants:
        kw = parse(spec)
        for case in cases:
            for level in levels:
                idx = np.nonzero((d["case"] == case) & (d["level"] == level))[0]
                res[(spec, case, level)] = np.array([rerank_hits(d, i, kw) for i in idx])
    ms = (time.perf_counter() - t0) * 1e3 / max(1, len(variants) * len(d["case"]))
    head = "| case | error | " + " | ".join(f"`{v or 'default'}`" for v in variants) + " |"
    print(f"pose hit@1 (pose hit@10, take hit@1); rerank {ms:.2f} ms per trial (two cameras)\n")
    print(head + "\n|---|---|" + "---|" * len(variants))
    tot = {v: [] for v in variants}
    for case in cases:
        for level in levels:
            cells = []
            for v in variants:
                h = res[(v, case, level)]
                tot[v].append(h)
                cells.append(f"{h[:, 0].mean():.3f} ({h[:, 1].mean():.3f}, {h[:, 2].mean():.3f})")
            print(f"| {case} | {level * 100:.0f} % | " + " | ".join(cells) + " |")
    print("| all | | " + " | ".join(f"{np.concatenate(tot[v])[:, 0].mean():.4f} "
                                     f"({np.concatenate(tot[v])[:, 1].mean():.4f})" for v in variants) + " |")
    if len(variants) == 2:
        a, b = (np.concatenate(tot[v])[:, 0] > 0 for v in variants)
        print(f"pose@1 only A / only B: {int((a & ~b).sum())} / {int((b & ~a).sum())}")


_SETTING_NAMES = {"conventions": "CONVENTIONS", "head_shift": "HEAD_SHIFT", "choice": "CONVENTION_CHOICE",
                  "loss": "LOSS", "loss_scale": "LOSS_SCALE", "fit_iters": "FIT_ITERS",
                  "foreshortening": "FORESHORTENING", "foreshortening_tol": "FORESHORTENING_TOL", "bones": "BONES"}
"""live variants' keys -> the joint_fit module settings they set (the rest go to Library.query)."""


class _Settings:
    """joint_fit module settings patched around one query (``live``)."""

    def __init__(self, kw: dict):
        self.kw = {_SETTING_NAMES[k]: v for k, v in kw.items() if k in _SETTING_NAMES}
        self.query_kw = {k: v for k, v in kw.items() if k not in _SETTING_NAMES}
        if "beta" in self.query_kw:
            self.query_kw["fit_beta"] = self.query_kw.pop("beta")
        if "pool" in self.query_kw:
            self.query_kw["fit_pool"] = self.query_kw.pop("pool")

    def __enter__(self):
        self.old = {k: getattr(JF, k) for k in self.kw}
        for k, v in self.kw.items():
            setattr(JF, k, v)

    def __exit__(self, *exc):
        for k, v in self.old.items():
            setattr(JF, k, v)


def live(args) -> None:
    from sketchanim.storage.library import Library

    db = args.db or _heldout.default_path(_harsh.OUT, args.fps, 0)
    lib = Library(db)
    trials = _heldout.Trials(lib, args.n, args.seed, args.split)
    lib.warm_up()
    variants = args.variant or ["", ""]
    sets = [_Settings(parse(v)) for v in variants]
    cases = args.cases.split(",")
    levels = [float(j) / 100 for j in args.jitter.split(",")]
    print(f"{db.name}: {len(trials.trials)} trials per level, split {args.split}, seed {args.seed}; "
          f"A = `{variants[0] or 'default'}`, B = `{variants[1] or 'default'}`\n")
    print("| case | error | pose@1 A / B (only A / only B) | pose@10 A / B | take@1 A / B | ms A / B |")
    print("|---|---|---|---|---|---|")
    for case in cases:
        for level in levels:
            hits = [[], []]
            ms = [[], []]
            for i, (cid, f, az, el) in enumerate(trials.trials):
                pose = _harsh.drawing(case, trials.pose(cid, f), az, el, level, args.seed, i)
                for j, s in enumerate(sets):
                    t1 = time.perf_counter()
                    with s:
                        res = [] if pose is None else list(lib.query(SketchQuery.of_pose(pose, 10),
                                                                     **s.query_kw).results)
                    ms[j].append((time.perf_counter() - t1) * 1e3)
                    hits[j].append(trials.hits(res, cid, f))
            a, b = (np.array(h) for h in hits)
            x, y = a[:, 0] > 0, b[:, 0] > 0
            print(f"| {case} | {level * 100:.0f} % | {x.mean():.3f} / {y.mean():.3f} ({int((x & ~y).sum())} / "
                  f"{int((y & ~x).sum())}) | {a[:, 1].mean():.3f} / {b[:, 1].mean():.3f} | {a[:, 2].mean():.3f} / "
                  f"{b[:, 2].mean():.3f} | {np.median(ms[0]):.0f} / {np.median(ms[1]):.0f} |", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("record", "live"):
        p = sub.add_parser(name)
        p.add_argument("--n", type=int, default=150)
        p.add_argument("--seed", type=int, default=1)
        p.add_argument("--split", choices=("all", "tune", "test"), default="tune")
        p.add_argument("--cases", default="exact,harsh,pen-harsh")
        p.add_argument("--jitter", default="0,2,5,10")
        p.add_argument("--fps", type=float, default=_heldout.DEFAULT_FPS)
        p.add_argument("--db", type=Path, default=None)
        if name == "record":
            p.add_argument("--pool", type=int, default=100, help="fit_pool recorded")
            p.add_argument("--out", type=Path, required=True)
        else:
            p.add_argument("--variant", action="append", default=None)
    p = sub.add_parser("evaluate")
    p.add_argument("file", type=Path)
    p.add_argument("--variant", action="append", default=None)
    args = ap.parse_args(argv)
    {"record": record, "evaluate": evaluate, "live": live}[args.cmd](args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
