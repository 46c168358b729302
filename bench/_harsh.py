"""Harsher robustness (issue 20): loose drawings with a person's joints, on a held-out-like library.

Run as ``python bench/robustness.py --harsh [options]`` (``--harsh --help`` lists them). The
library is :mod:`_heldout`'s (every shared take at 30 fps, one movement in several formats,
optionally distractor copies); every drawing is asked through
:meth:`sketchanim.storage.library.Library.query` with :meth:`SketchQuery.of_pose`, the window's
path.

Trials: ``--n`` frames per level drawn uniformly from the real takes' frames at least 0.5 s from
their ends (:func:`sketchanim.storage.validation.make_queries`, ``--split tune|test`` its
held-out halves), each with a random camera (:func:`validation.random_camera`). Every case and
level asks about the same frames from the same cameras, and each trial's random draws
(drawing-error directions, label shuffle, bone lengths, pen strokes) come from its own seeded
stream, the same at every level: levels differ only by the size of the drawing error, cases
only by what they distort (paired comparisons).

Cases (``--cases``), each at every drawing error of ``--jitter`` (percent of figure height):

``exact``        the paper's protocol: the library's own joints, projected, every joint moved
                 uniformly within a disc of radius level x stature, left/right labels shuffled;
``conventions``  the joints a person draws (:func:`drawn_joints`): the head at the centre of the
                 head circle (``--head-shift`` x stature further along neck -> head than the
                 library's skull-base joint), the collar where the arms leave the trunk (the
                 shoulders' midpoint), the legs starting at the pelvis point (both hips there);
``harsh``        the conventions and every drawn bone's length x U(1 - L, 1 + L)
                 (``--length-error``, default 0.3; :func:`scale_bones`, directions kept);
``pen``          synthetic pen sketches (:mod:`sketchanim.core.sketchgen`: six strokes, wobble,
                 rounded corners, hooks, overshoot) of the library's joints from the same camera,
                 reconstructed by :func:`sketchanim.core.sketch.reconstruct`, the drawing error
                 as the pen's placement error (:func:`pen_drawing`); a sketch that does not
                 reconstruct is a miss;
``pen-harsh``    the same pen sketches of the ``harsh`` figure;
``head``, ``collar``, ``hips``, ``lengths``  one distortion at a time (diagnosis, not by default).

Reported per case and level (95 % Wilson intervals): pose hit@1 / @10 (a result within 5 % of
stature of the true pose, :func:`validation.score_results`), take hit@1 (the same clip within
0.5 s) and take* hit@1 (the same CMU take in any of its formats within 0.5 s,
:func:`_heldout.twin_key`), and the median query time.

Variants (``--variant SPEC``, at most two; ``--compare`` is shorthand for ``--variant default
--variant refine-wide``): each SPEC is a preset name of :data:`PRESETS` or ``key=value`` items
(passed to :meth:`Library.query`, numbers parsed; a field of
:class:`~sketchanim.core.match.SearchPlan` goes in as ``plan=`` the default plan with it changed,
e.g. ``refine_margin=none``), joined with ``,``; ``pool=K`` asks for K
results and scores the first 10 (the search refines more hits when asked for more);
``distinct`` (a preset, or ``distinct=1``) scores the grid of distinct answers of
:func:`sketchanim.storage.results.with_groups` instead of the ranked list (its first 10 tiles'
representatives, from a pool of ``pool`` results, default 30: ``--variant pool=30 --variant
distinct`` isolates the grouping); ``jf.NAME=value`` / ``eh.NAME=value`` set a module setting of
:mod:`sketchanim.core.joint_fit` / :mod:`sketchanim.core.expected_hits` around each query
(``eh.ON=false``, or the preset ``fit-order``: results in joint-fit order, the pool of 40 before
the expected-hit ranking). With two variants every trial is asked both ways in turn, and
each figure is printed side by side with the number of trials only one of them hit.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _heldout
from sketchanim.core.skeleton import CANONICAL_INDEX as CI
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.storage import validation

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "out"

HEAD_SHIFT = 0.05  # stature: skull base -> centre of the drawn head circle (about half a head)
LENGTH_ERROR = 0.3
CASES = {  # name: (drawn conventions: h head, c collar, p hips at the pelvis; bone length error, pen sketch)
    "exact": ("", 0.0, False),
    "conventions": ("hcp", 0.0, False),
    "harsh": ("hcp", None, False),  # None: --length-error
    "pen": ("", 0.0, True),
    "pen-harsh": ("hcp", None, True),
    # one convention at a time (diagnosis; not in the default --cases)
    "head": ("h", 0.0, False),
    "collar": ("c", 0.0, False),
    "hips": ("p", 0.0, False),
    "lengths": ("", None, False),
}
DEFAULT_CASES = ("exact", "conventions", "harsh", "pen", "pen-harsh")
#: Named variants: keyword arguments of Library.query, and ``distinct`` / ``pool`` for the grid.
PRESETS: dict[str, dict] = {
    "default": {},
    "refine200": {"refine_top": 200},
    "refine-wide": {"refine_top": 1000, "window_s": 1.0},  # the probe
    "distinct": {"distinct": 1},
    # the matcher before issue 20's changes: the windowed refinement, the joint fit on the
    # library's own joints only, without the bone term, over 40 hits in fit order, and the pen
    # sketches read by the spine-relative limb rules
    "old": {"refine_margin": None, "jf.CONVENTIONS": False, "jf.BONES": 0.0, "fit_pool": 40, "eh.ON": False,
            "sk.FIGURE_SCALE": 0.0, "sk.SHOULDER_MAX_FRACTION_TWO": 0.42, "sk.DRAW_OUTWARDS_MARGIN": 0.0,
            "sk.SHOULDER_SYMMETRY": 0},
    # the order of the joint-fit score alone (no expected-hit ranking), its pool before that ranking
    "fit-order": {"fit_pool": 40, "eh.ON": False},
}
#: Issue 20's goals with the harsher conventions on: level -> (pose hit@1, pose hit@10).
GOALS = {0.0: (0.98, None), 0.02: (0.95, None), 0.05: (0.80, 0.98), 0.10: (0.50, 0.90)}
PEN_GOAL = 0.95  # pen sketches' pose hit@1 >= this x the pose input's
METRIC_NAMES = ("pose@1", "pose@10", "take@1", "take*@1")


# --------------------------------------------------------------------------- the drawn figure

# joint -> the joint it is drawn from (a person's stick figure: the spine straight to the collar)
DRAWN_PARENT = {"collar": "pelvis", "neck": "collar", "head": "neck", "l_shoulder": "collar", "r_shoulder": "collar",
                "l_elbow": "l_shoulder", "r_elbow": "r_shoulder", "l_hand": "l_elbow", "r_hand": "r_elbow",
                "l_hip": "pelvis", "r_hip": "pelvis", "l_knee": "l_hip", "r_knee": "r_hip", "l_foot": "l_knee",
                "r_foot": "r_knee"}


def head_centre(pose: np.ndarray, shift: float = HEAD_SHIFT) -> np.ndarray:
    """``pose [18, 3]`` (units of stature) with the head moved ``shift`` further along the
    neck -> head direction: the centre of a drawn head circle instead of the skull-base joint."""
    out = np.array(pose, np.float64)
    d = out[CI["head"]] - out[CI["neck"]]
    out[CI["head"]] += shift * d / max(float(np.linalg.norm(d)), 1e-9)
    return out


def collar_at_shoulders(pose: np.ndarray) -> np.ndarray:
    """``pose`` with the collar at the shoulders' midpoint: where a drawn figure's arms leave the
    trunk."""
    out = np.array(pose, np.float64)
    out[CI["collar"]] = 0.5 * (out[CI["l_shoulder"]] + out[CI["r_shoulder"]])
    return out


def hips_at_pelvis(pose: np.ndarray) -> np.ndarray:
    """``pose`` with both hips at the pelvis point: legs drawn from the pelvis."""
    out = np.array(pose, np.float64)
    out[[CI["l_hip"], CI["r_hip"]]] = out[CI["pelvis"]]
    return out


def drawn_joints(pose: np.ndarray, head_shift: float = HEAD_SHIFT, which: str = "hcp") -> np.ndarray:
    """The joints a person draws of a library pose ``[18, 3]``: ``which`` of :func:`head_centre`
    (``h``), :func:`collar_at_shoulders` (``c``) and :func:`hips_at_pelvis` (``p``)."""
    out = np.array(pose, np.float64)
    if "h" in which:
        out = head_centre(out, head_shift)
    if "c" in which:
        out = collar_at_shoulders(out)
    if "p" in which:
        out = hips_at_pelvis(out)
    return out


def scale_bones(pose: np.ndarray, err: float, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, float]]:
    """``pose [18, 3]`` with every bone of :data:`DRAWN_PARENT` scaled by its own U(1-err, 1+err),
    its direction kept (children follow their parent): proportions off as a person draws them.
    Under orthographic projection each drawn 2D bone is off by the same factor.

    Returns
    -------
    pose : float64 [18, 3]
    factors : dict joint name -> the factor of the bone ending at that joint
    """
    src = np.asarray(pose, np.float64)
    out = src.copy()
    factors = {}
    for child, parent in DRAWN_PARENT.items():  # parents come before children in this table
        c, p = CI[child], CI[parent]
        factors[child] = float(rng.uniform(1 - err, 1 + err))
        out[c] = out[p] + (src[c] - src[p]) * factors[child]
    return out, factors


def pose_drawing(pose3d, az, el, level, rng):
    """The protocol's drawing (:func:`validation.sketch_of`): a Pose2D, labels shuffled."""
    return validation.sketch_of(pose3d, az, el, level, rng)[0]


def pen_drawing(pose3d, az, el, level, rng):
    """A synthetic pen sketch of ``pose3d`` from the camera (az, el) radians, reconstructed; None
    when it does not reconstruct.

    The drawing error ``level`` (fraction of stature) is the pen's placement error: sketchgen's
    per-axis standard deviation ``hypot(0.004, level / 2 / figure height)`` of its figure height,
    which puts the same mean squared displacement on every joint as the protocol's uniform disc
    of radius ``level`` x stature (``r^2 / 2 = 2 sigma^2``).
    """
    from sketchanim.core.sketch import SketchError, reconstruct
    from sketchanim.core.sketchgen import CANVAS, Camera, figure_height, generate_sketch

    fh = figure_height(pose3d)
    scale = rng.uniform(350.0, 650.0) / max(fh, 1e-9)
    c = Camera(math.degrees(az), math.degrees(el), float(scale), (0.0, 0.0))
    target = np.array(CANVAS, float) / 2 + rng.normal(0, 30, 2)
    cam = Camera(c.azimuth_deg, c.elevation_deg, c.scale, tuple(target - c.project(pose3d).mean(0)))
    g = generate_sketch(pose3d, rng, camera=cam, place_sigma=math.hypot(0.004, level / 2 / max(fh, 1e-9)))
    try:
        return reconstruct(g.sketch).to_pose2d()
    except SketchError:
        return None


def drawing(case: str, pose3d, az, el, level, seed: int, trial: int, head_shift=HEAD_SHIFT,
            length_error=LENGTH_ERROR):
    """The Pose2D (or None: not reconstructed) of ``case`` for one trial; its random draws come
    from the streams ``(seed, trial, k)`` alone, so every level and case shares them."""
    conv, err, pen = CASES[case]
    err = length_error if err is None else err
    p = drawn_joints(pose3d, head_shift, conv)
    if err:
        p = scale_bones(p, err, np.random.default_rng([seed, trial, 1]))[0]
    if pen:
        return pen_drawing(p, az, el, level, np.random.default_rng([seed, trial, 2]))
    return pose_drawing(p, az, el, level, np.random.default_rng([seed, trial, 0]))


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval of ``k`` hits out of ``n``."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


# --------------------------------------------------------------------------- variants


@dataclasses.dataclass
class Variant:
    """How a drawing is asked: ``query_kw`` for :meth:`Library.query`; ``distinct``: the grid of
    distinct answers from a pool of ``pool`` results."""

    name: str
    query_kw: dict = dataclasses.field(default_factory=dict)
    distinct: bool = False
    pool: int | None = None  # results asked for (None: 30 for the grid, else the top 10)
    shown: dict = dataclasses.field(default_factory=dict)  # the settings as given (plan fields by name)
    joint_fit: dict = dataclasses.field(default_factory=dict)  # core.joint_fit settings (``jf.NAME``)
    expected_hits: dict = dataclasses.field(default_factory=dict)  # core.expected_hits settings (``eh.NAME``)
    sketch: dict = dataclasses.field(default_factory=dict)  # core.sketch_reconstruct settings (``sk.NAME``, pen cases)


def setting_value(v: str):
    """A ``key=value`` setting's value: an int, a float, ``true`` / ``false`` / ``none``, else the text."""
    for t in (int, float):
        try:
            return t(v)
        except ValueError:
            pass
    return {"true": True, "false": False, "none": None}.get(v.lower(), v)


def parse_variant(spec: str) -> Variant:
    """A :class:`Variant` from ``preset`` names and ``key=value`` items joined by ``,``."""
    kw: dict = {}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        if "=" in item:
            k, v = item.split("=", 1)
            kw[k.strip()] = setting_value(v.strip())
        elif item in PRESETS:
            kw.update(PRESETS[item])
        else:
            raise ValueError(f"--variant {spec!r}: {item!r} is neither a preset ({', '.join(PRESETS)}) nor key=value")
    distinct = bool(kw.pop("distinct", False))
    pool = kw.pop("pool", None)
    # jf.NAME=value: a module setting of core.joint_fit (CONVENTIONS, LOSS, BONES...), set
    # around each query: the joint fit is called inside the search with the module's settings;
    # sk.NAME: a core.sketch_reconstruct setting, set while the pen sketches are reconstructed
    from sketchanim.core import expected_hits as _eh
    from sketchanim.core import joint_fit as _jf
    from sketchanim.core import sketch_reconstruct as _sk

    jf = {k[3:]: kw.pop(k) for k in list(kw) if k.startswith("jf.")}
    eh = {k[3:]: kw.pop(k) for k in list(kw) if k.startswith("eh.")}
    sk = {k[3:]: kw.pop(k) for k in list(kw) if k.startswith("sk.")}
    for mod, name, given in ((_jf, "joint_fit", jf), (_eh, "expected_hits", eh), (_sk, "sketch_reconstruct", sk)):
        for k in given:
            if not hasattr(mod, k):
                raise ValueError(f"--variant {spec!r}: core.{name} has no setting {k!r}")
    from sketchanim.core import match as _m

    fields = {f.name for f in dataclasses.fields(_m.SearchPlan)}
    plan = {k: kw.pop(k) for k in list(kw) if k in fields}
    shown = {**kw, **plan, **{f"jf.{k}": v for k, v in jf.items()}, **{f"eh.{k}": v for k, v in eh.items()},
             **{f"sk.{k}": v for k, v in sk.items()}}
    if plan:  # SearchPlan fields: a plan of the default's with these changed
        kw["plan"] = dataclasses.replace(_m.DEFAULT_PLAN, **plan)
    return Variant(spec, kw, distinct, None if pool is None else int(pool), shown, jf, eh, sk)


def ask(lib, pose, variant: Variant, top: int = validation.TOP_K):
    """The results (MatchResult list, best first) of one drawing under ``variant``."""
    pool = variant.pool if variant.pool is not None else (30 if variant.distinct else top)
    from sketchanim.core import expected_hits as _eh
    from sketchanim.core import joint_fit as _jf

    sets = [(m, k, v) for m, given in ((_jf, variant.joint_fit), (_eh, variant.expected_hits)) for k, v in given.items()]
    saved = [(m, k, getattr(m, k)) for m, k, _ in sets]
    try:
        for m, k, v in sets:
            setattr(m, k, v)
        out = lib.query(SketchQuery.of_pose(pose, max(top, pool)), **variant.query_kw)
    finally:
        for m, k, v in saved:
            setattr(m, k, v)
    if not variant.distinct:
        return list(out.results)[:top]
    from sketchanim.storage.results import with_groups

    grouped = with_groups(out, lib.body_positions)
    return [out.results[g[0]] for g in grouped.tiles()][:top]


# --------------------------------------------------------------------------- the run


def run(lib, trials: _heldout.Trials, cases, levels, variants, args, log=print) -> dict:
    """Every (case, level, variant): hits [n, 4], times (ms) and failed reconstructions."""
    out = {}
    for case in cases:
        for level in levels:
            rec = {v.name: ([], []) for v in variants}
            failed = 0
            for i, (cid, f, az, el) in enumerate(trials.trials):
                pose = drawing(case, trials.pose(cid, f), az, el, level, args.seed, i, args.head_shift,
                               args.length_error)
                if pose is None:
                    failed += 1
                for v in variants:  # in turn, trial by trial: the same load on both
                    pv = pose
                    if v.sketch and CASES[case][2]:  # this variant's reconstruction of the same pen strokes
                        from sketchanim.core import sketch_reconstruct as _sk

                        saved = {k: getattr(_sk, k) for k in v.sketch}
                        try:
                            for k, x in v.sketch.items():
                                setattr(_sk, k, x)
                            pv = drawing(case, trials.pose(cid, f), az, el, level, args.seed, i, args.head_shift,
                                         args.length_error)
                        finally:
                            for k, x in saved.items():
                                setattr(_sk, k, x)
                    t0 = time.perf_counter()
                    res = [] if pv is None else ask(lib, pv, v)
                    rec[v.name][1].append((time.perf_counter() - t0) * 1e3)
                    rec[v.name][0].append(trials.hits(res, cid, f))
            for v in variants:
                h, ms = np.array(rec[v.name][0]), np.array(rec[v.name][1])
                out[(case, level, v.name)] = (h, ms, failed)
                log(f"{case:11s} {level * 100:4.0f}%  {v.name:14s} " + "  ".join(
                    f"{m} {x:.3f}" for m, x in zip(METRIC_NAMES, h.mean(0))) + f"  ({np.median(ms):.0f} ms/query"
                    + (f"; {failed} not reconstructed" if failed else "") + ")")
    return out


def _ci(h: np.ndarray) -> str:
    k, n = int(h.sum()), len(h)
    lo, hi = wilson(k, n)
    return f"{k / max(n, 1):.3f} [{lo:.2f}, {hi:.2f}]"


def table(res: dict, cases, levels, variant: str) -> str:
    """The markdown table of one variant (95 % Wilson intervals)."""
    lines = ["| case | error | pose hit@1 | pose hit@10 | take hit@1 | take* hit@1 | goal @1 / @10 | ms |",
             "|---|---|---|---|---|---|---|---|"]
    fmt = lambda v: "-" if v is None else f"{v:.2f}"
    for case in cases:
        for level in levels:
            h, ms, _ = res[(case, level, variant)]
            g = GOALS.get(round(level, 4), (None, None)) if CASES[case][0] == "hcp" else (None, None)
            lines.append(f"| {case} | {level * 100:.0f} % | " + " | ".join(_ci(h[:, m]) for m in range(4))
                         + f" | {fmt(g[0])} / {fmt(g[1])} | {np.median(ms):.0f} |")
    return "\n".join(lines)


def pen_ratios(res: dict, cases, levels, variant: str) -> list[str]:
    """Pen sketches' pose hit@1 over the pose input's (goal >= PEN_GOAL)."""
    out = []
    for pen, pose in (("pen", "exact"), ("pen-harsh", "harsh")):
        if pen in cases and pose in cases:
            r = []
            for level in levels:
                a, b = res[(pen, level, variant)][0][:, 0].mean(), res[(pose, level, variant)][0][:, 0].mean()
                r.append(f"{level * 100:.0f} %: {a / b:.2f}" if b else f"{level * 100:.0f} %: -")
            out.append(f"pen / pose input pose hit@1 ({pen} / {pose}; goal >= {PEN_GOAL}): " + ", ".join(r))
    return out


def comparison(res: dict, cases, levels, a: str, b: str) -> str:
    """Side by side: A | B | B - A, and the trials only A / only B hit, per metric."""
    head = " | ".join(f"{m} A | {m} B | only A / only B" for m in METRIC_NAMES[:3])
    lines = [f"A = {a}, B = {b}", "", f"| case | error | {head} | ms A / B |",
             "|---|---|" + "---|" * 9 + "---|"]
    for case in cases:
        for level in levels:
            ha, ma, _ = res[(case, level, a)]
            hb, mb, _ = res[(case, level, b)]
            cells = []
            for m in range(3):
                x, y = ha[:, m] > 0, hb[:, m] > 0
                cells += [f"{x.mean():.3f}", f"{y.mean():.3f}", f"{int((x & ~y).sum())} / {int((y & ~x).sum())}"]
            lines.append(f"| {case} | {level * 100:.0f} % | " + " | ".join(cells)
                         + f" | {np.median(ma):.0f} / {np.median(mb):.0f} |")
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="robustness.py --harsh", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200, help="trials per level (default 200)")
    ap.add_argument("--jitter", default="0,2,5,10,15", help="drawing errors, percent of stature")
    ap.add_argument("--cases", default=",".join(DEFAULT_CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--split", choices=("all", "tune", "test"), default="all")
    ap.add_argument("--fps", type=float, default=_heldout.DEFAULT_FPS, help="the library's takes resampled to this")
    ap.add_argument("--distractors", type=int, default=0, metavar="N",
                    help="add N distractor snapshots (positions-only copies of the takes; 200000 as the latency bench)")
    ap.add_argument("--db", type=Path, default=None,
                    help="database (default bench/out/harsh-<fps>fps[-d<N>].sqlite, built when missing)")
    ap.add_argument("--rebuild", action="store_true", help="build the database again")
    ap.add_argument("--head-shift", type=float, default=HEAD_SHIFT, help="conventions: head shift, stature")
    ap.add_argument("--length-error", type=float, default=LENGTH_ERROR, help="harsh cases: bone lengths x U(1 -+ X)")
    ap.add_argument("--variant", action="append", default=None, metavar="SPEC",
                    help=f"presets ({', '.join(PRESETS)}) or key=value items for Library.query; twice: compare")
    ap.add_argument("--compare", action="store_true", help="--variant default --variant refine-wide")
    ap.add_argument("--refine-coverage", default=None, metavar="KW",
                    help="compare the default against Library.query(**KW) (key=value items)")
    ap.add_argument("--distinct", action="store_true",
                    help="compare the ranked list (of a pool of 30) against the distinct grid")
    return ap


def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    specs = list(args.variant or [])
    if args.compare or args.refine_coverage is not None or args.distinct:
        new = [s for s in ((args.refine_coverage or ("refine-wide" if args.compare else "")),
                           "distinct" if args.distinct else "") if s]
        specs = (specs or (["pool=30"] if args.distinct else ["default"]))[:1] + [",".join(new)]
    specs = specs or ["default"]
    if len(specs) > 2:
        ap.error("at most two variants")
    try:
        variants = [parse_variant(s) for s in specs]
        cases = [c for c in args.cases.split(",") if c]
        levels = [float(j) / 100 for j in args.jitter.split(",")]
    except ValueError as exc:
        ap.error(str(exc))
    bad = [c for c in cases if c not in CASES]
    if bad:
        ap.error(f"--cases: unknown {', '.join(bad)} (cases: {', '.join(CASES)})")
    if len({v.name for v in variants}) < len(variants):
        variants[1].name += " (B)"
    from sketchanim.storage.library import Library

    db = args.db or _heldout.default_path(OUT, args.fps, args.distractors)
    OUT.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.rebuild or not db.exists():
        print(f"building {db} ...", flush=True)
        _heldout.build_heldout(db, _heldout.mocap_root(), args.fps, distractors=args.distractors)
    lib = Library(db)
    trials = _heldout.Trials(lib, args.n, args.seed, args.split)
    frames = sum(c.n_frames for c in trials.real)
    print(f"library {db.name}: {len(trials.real)} takes ({frames:,} frames at {args.fps:g} fps), {lib.n_clips} clips, "
          f"{lib.n_snapshots:,} snapshots; {len(trials.trials)} trials per level, seed {args.seed}, split "
          f"{args.split}; head shift {args.head_shift:g}, length error {args.length_error:g}; variants: "
          + "; ".join(f"{v.name} = {v.shown or 'defaults'}{' + distinct grid' if v.distinct else ''}"
                      for v in variants), flush=True)
    print(f"kernels ready in {lib.warm_up():.1f} s (set up {time.perf_counter() - t0:.1f} s)", flush=True)
    t1 = time.perf_counter()
    res = run(lib, trials, cases, levels, variants, args)
    print(f"\n{len(trials.trials)} trials per level, {time.perf_counter() - t1:.0f} s")
    for v in variants:
        print(f"\nvariant {v.name}:\n" + table(res, cases, levels, v.name))
        for line in pen_ratios(res, cases, levels, v.name):
            print(line)
    if len(variants) == 2:
        print("\n" + comparison(res, cases, levels, variants[0].name, variants[1].name))
    return 0

