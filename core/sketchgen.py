"""Synthetic "hand-drawn" stick-figure sketches of real 3D poses, with their ground truth.

A 3D canonical pose (``[18, 3]`` metres, Y up) is projected orthographically by a random
camera; the six body strokes are drawn through the projected joints the way a person would:
either direction, with or without the collar-to-shoulder and pelvis-to-hip segments, arms and
legs in random order, a loop or a short stroke for the head, with low-frequency wobble,
rounded corners, small placement errors, overshoot at the end, pen hooks, uneven speed and
varying pressure.
Used by ``bench/sketch_reconstruction.py`` and by the matcher's benchmarks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sketch import Sketch, Stroke
from .skeleton import CANONICAL_INDEX as CI

CANVAS = (1200, 900)


@dataclass(frozen=True)
class Camera:
    """Orthographic camera.

    Attributes
    ----------
    azimuth_deg : float
        Rotation of the camera about the vertical axis; 0 looks at the character's front
        (camera on +Z looking towards -Z).
    elevation_deg : float
        Camera height angle (positive looks down on the character).
    scale : float
        Pixels per metre.
    offset : (float, float)
        Image position (pixels, y down) of the world origin's projection.
    """

    azimuth_deg: float
    elevation_deg: float
    scale: float
    offset: tuple[float, float]

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Screen right, screen up and towards-the-camera unit vectors in world space."""
        az, el = np.deg2rad(self.azimuth_deg), np.deg2rad(self.elevation_deg)
        d = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
        right = np.cross([0.0, 1.0, 0.0], d)
        right /= np.linalg.norm(right)
        up = np.cross(d, right)
        return right, up, d

    def project(self, p: np.ndarray) -> np.ndarray:
        """World points ``[..., 3]`` (metres, Y up) -> image ``[..., 2]`` (pixels, y down)."""
        right, up, _ = self.basis()
        p = np.asarray(p, dtype=np.float64)
        return np.stack([self.offset[0] + self.scale * (p @ right),
                         self.offset[1] - self.scale * (p @ up)], axis=-1)


def figure_height(positions: np.ndarray) -> float:
    """Pose-independent figure height (metres): foot-to-head-joint bone chain length.

    Mean leg (hip-knee-foot) plus pelvis-spine-collar-neck-head; it is what the benchmark's
    percentages refer to (about 1.55 m for a 1.75 m adult).
    """
    p = np.asarray(positions, dtype=np.float64)

    def chain(*names):
        return sum(np.linalg.norm(p[CI[b]] - p[CI[a]]) for a, b in zip(names[:-1], names[1:]))

    legs = 0.5 * (chain("l_hip", "l_knee", "l_foot") + chain("r_hip", "r_knee", "r_foot"))
    return float(legs + chain("pelvis", "spine_lower", "spine_upper", "collar", "neck", "head"))


@dataclass(frozen=True, eq=False)
class GeneratedSketch:
    """A synthetic sketch and what it depicts.

    Attributes
    ----------
    sketch : Sketch
        Six body strokes (spine, head, arm, arm, leg, leg).
    truth : float array [18, 2]
        Projected canonical joints (pixels, y down), CANONICAL_NAMES order.
    camera : Camera
    height_px : float
        :func:`figure_height` in pixels.
    arm_order, leg_order : (int, int)
        Which true side ( ``0`` = l_, ``1`` = r_ ) each arm / leg stroke shows, in stroke order.
    options : dict
        The random choices (for failure analysis): ``spine_reversed``, ``head_loop``,
        ``limb_reversed`` [4], ``limb_anchored`` [4], ...
    """

    sketch: Sketch
    truth: np.ndarray
    camera: Camera
    height_px: float
    arm_order: tuple[int, int]
    leg_order: tuple[int, int]
    options: dict


def random_camera(rng: np.random.Generator, positions: np.ndarray, canvas=CANVAS,
                  elevation=(-15.0, 35.0), height_px=(350.0, 650.0)) -> Camera:
    """A random view: any azimuth, moderate elevation, figure 350-650 px tall, centred."""
    h = figure_height(positions)
    scale = rng.uniform(*height_px) / max(h, 1e-6)
    cam = Camera(float(rng.uniform(0, 360)), float(rng.uniform(*elevation)), float(scale), (0.0, 0.0))
    centre = cam.project(positions).mean(axis=0)
    target = np.array(canvas, float) / 2 + rng.normal(0, 30, 2)
    return Camera(cam.azimuth_deg, cam.elevation_deg, cam.scale, tuple(target - centre))


def _draw(rng: np.random.Generator, verts: np.ndarray, H: float, *, overshoot: bool,
          hook_start: bool, hook_end: bool, wobble: float = 0.01, jitter: float = 0.4,
          closed_path: bool = False, rounding: float = 0.0) -> np.ndarray:
    """Render a polyline ``[k, 2]`` (pixels) as raw tablet samples ``[n, 4]``.

    ``wobble`` is the standard deviation of each of three smooth sideways waves, as a
    fraction of the stroke's length; ``jitter`` is per-sample hand noise in pixels;
    ``rounding`` the largest share of the shorter neighbouring segment that a corner is cut
    by (a quadratic curve instead of a sharp vertex).
    """
    verts = np.asarray(verts, dtype=np.float64)
    seg = np.linalg.norm(np.diff(verts, axis=0), axis=1)
    if not closed_path:
        keep = np.concatenate([[True], seg > 1e-9])
        verts = verts[keep]
    if len(verts) < 2:
        verts = np.vstack([verts[0], verts[0] + 1e-3])
    if rounding > 0 and len(verts) > 2 and not closed_path:
        verts = _round_corners(rng, verts, rounding)
    if overshoot:
        d = verts[-1] - verts[-2]
        nd = np.linalg.norm(d)
        if nd > 0:
            verts = np.vstack([verts, verts[-1] + d / nd * rng.uniform(0.005, 0.025) * H])
    seg = np.linalg.norm(np.diff(verts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    # Uneven speed: slow at the ends, random surges in between; sampled at 120 Hz.
    duration = rng.uniform(0.25, 0.9) * max(L / (0.4 * H), 0.3)
    n = max(int(duration * 120), 12)
    tau = np.linspace(0, 1, n)
    speed = np.sin(np.pi * np.clip(tau, 0.02, 0.98)) ** 0.7 * (1 + 0.4 * np.sin(
        2 * np.pi * (rng.uniform(1, 3) * tau + rng.uniform(0, 1))))
    prog = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]))])
    u = prog / prog[-1] * L
    xy = np.stack([np.interp(u, s, verts[:, 0]), np.interp(u, s, verts[:, 1])], axis=1)
    # Wobble: smooth sideways drift (a few sine waves), zero at the ends; plus hand jitter.
    tang = np.gradient(xy, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-12)
    normal = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    off = np.zeros(n)
    for _ in range(3):
        off += rng.normal(0, wobble * L) * np.sin(np.pi * rng.integers(1, 4) * tau)
    xy = xy + normal * off[:, None] + rng.normal(0, jitter, xy.shape)
    t = tau * duration
    pres = np.clip(0.35 + 0.55 * np.sin(np.pi * tau) ** 0.5 + rng.normal(0, 0.03, n), 0, 1)
    pts = np.column_stack([xy, t, pres])

    def hook(p_end: np.ndarray, direction: np.ndarray, dt: float) -> np.ndarray:
        ang = np.deg2rad(rng.uniform(100, 160)) * rng.choice([-1, 1])
        c, sn = np.cos(ang), np.sin(ang)
        dvec = np.array([c * direction[0] - sn * direction[1], sn * direction[0] + c * direction[1]])
        length = rng.uniform(0.01, 0.03) * L
        k = 4
        return np.array([p_end + dvec * length * (j + 1) / k for j in range(k)]), dt

    if hook_end:
        d = pts[-1, :2] - pts[-4, :2]
        d /= max(np.linalg.norm(d), 1e-12)
        tail, _ = hook(pts[-1, :2], d, 0)
        tt = pts[-1, 2] + np.arange(1, len(tail) + 1) / 240
        pts = np.vstack([pts, np.column_stack([tail, tt, np.full(len(tail), pts[-1, 3])])])
    if hook_start:
        d = pts[0, :2] - pts[3, :2]
        d /= max(np.linalg.norm(d), 1e-12)
        tail, _ = hook(pts[0, :2], d, 0)
        tail = tail[::-1]
        shift = len(tail) / 240
        pts[:, 2] += shift
        tt = np.arange(len(tail)) / 240
        pts = np.vstack([np.column_stack([tail, tt, np.full(len(tail), pts[0, 3])]), pts])
    return pts


def _round_corners(rng: np.random.Generator, verts: np.ndarray, rounding: float) -> np.ndarray:
    """Replace inner vertices by quadratic Bezier arcs cutting a random share of each corner."""
    out = [verts[0]]
    for k in range(1, len(verts) - 1):
        a, v, b = verts[k - 1], verts[k], verts[k + 1]
        la, lb = np.linalg.norm(v - a), np.linalg.norm(b - v)
        r = rng.uniform(0, rounding) * min(la, lb)
        if r <= 0 or la == 0 or lb == 0:
            out.append(v)
            continue
        p0 = v + (a - v) / la * r
        p2 = v + (b - v) / lb * r
        u = np.linspace(0, 1, 9)[:, None]
        out += list((1 - u) ** 2 * p0 + 2 * u * (1 - u) * v + u ** 2 * p2)
    out.append(verts[-1])
    return np.array(out)


def generate_sketch(positions: np.ndarray, rng: np.random.Generator, camera: Camera | None = None,
                    canvas=CANVAS, place_sigma: float = 0.004, p_loop: float = 0.6,
                    p_anchor: float = 0.5, p_reverse: float = 0.35, p_hook: float = 0.25,
                    p_overshoot: float = 0.5, wobble: float = 0.01,
                    rounding: float = 0.25) -> GeneratedSketch:
    """Draw one synthetic sketch of the 3D pose ``positions`` ``[18, 3]`` (metres, Y up).

    Parameters
    ----------
    rng : numpy Generator
        All random choices come from it (reproducible with a seed).
    camera : Camera or None
        None: :func:`random_camera`.
    place_sigma : float
        Standard deviation of where the pen puts each joint, as a fraction of the figure height.
    p_loop, p_anchor, p_reverse, p_hook, p_overshoot : float
        Probabilities of a loop head, of a limb stroke including the collar/pelvis segment, of a
        stroke drawn the other way, of a pen hook at each end, of overshooting the end.
    wobble : float
        Standard deviation of each of the three smooth sideways waves of a stroke, as a
        fraction of that stroke's length (0.01: a 200 px arm drifts by about 3-4 px).
    rounding : float
        Corners (elbows, knees, shoulders) are cut by up to this share of the shorter
        neighbouring segment: people draw bends, not exact vertices.
    """
    pos = np.asarray(positions, dtype=np.float64)
    cam = camera or random_camera(rng, pos, canvas)
    truth = cam.project(pos)
    H = figure_height(pos) * cam.scale
    # Where the pen puts the joints: the truth plus a small placement error.
    drawn = truth + rng.normal(0, place_sigma * H, truth.shape)
    J = lambda n: drawn[CI[n]]  # noqa: E731
    opts: dict = {}

    def stroke(verts, **kw):
        rev = rng.random() < p_reverse
        v = np.asarray(verts)[::-1] if rev else np.asarray(verts)
        return rev, _draw(rng, v, H, overshoot=rng.random() < p_overshoot,
                          hook_start=rng.random() < p_hook, hook_end=rng.random() < p_hook,
                          wobble=wobble, rounding=rounding, **kw)

    strokes = []
    rev, pts = stroke([J("pelvis"), J("spine_lower"), J("spine_upper"), J("collar")])
    opts["spine_reversed"] = rev
    strokes.append(Stroke("spine", pts))

    loop = rng.random() < p_loop
    opts["head_loop"] = loop
    if loop:
        r = np.linalg.norm(pos[CI["head"]] - pos[CI["neck"]]) * cam.scale * rng.uniform(0.9, 1.1)
        ecc = rng.uniform(0.85, 1.0)
        a0 = rng.uniform(0, 2 * np.pi)
        sweep = 2 * np.pi * rng.uniform(1.0, 1.12) * rng.choice([-1, 1])
        th = a0 + np.linspace(0, sweep, 48)
        rot = rng.uniform(0, np.pi)
        e = np.stack([r * np.cos(th), r * ecc * np.sin(th)], axis=1)
        e = e @ np.array([[np.cos(rot), np.sin(rot)], [-np.sin(rot), np.cos(rot)]])
        pts = _draw(rng, truth[CI["head"]] + e, H, overshoot=False, hook_start=False,
                    hook_end=False, wobble=0.2 * wobble, closed_path=True)
        strokes.append(Stroke("head", pts))
    else:
        _, pts = stroke([J("neck"), J("head")])
        strokes.append(Stroke("head", pts))

    opts["limb_reversed"], opts["limb_anchored"] = [], []
    orders = []
    for role, anchor, names in (("arm", "collar", ("shoulder", "elbow", "hand")),
                                ("leg", "pelvis", ("hip", "knee", "foot"))):
        order = tuple(int(x) for x in rng.permutation(2))
        orders.append(order)
        for side in order:
            g = "lr"[side]
            verts = [J(f"{g}_{n}") for n in names]
            anchored = rng.random() < p_anchor
            if anchored:
                verts = [J(anchor) + rng.normal(0, 0.5 * place_sigma * H, 2)] + verts
            rev, pts = stroke(verts)
            opts["limb_reversed"].append(rev)
            opts["limb_anchored"].append(anchored)
            strokes.append(Stroke(role, pts))
    return GeneratedSketch(Sketch(tuple(strokes), canvas=tuple(canvas), time=None), truth, cam,
                           float(H), orders[0], orders[1], opts)


# --------------------------------------------------------------------------- evaluation helpers

EVAL_JOINTS: tuple[str, ...] = (
    "pelvis", "collar", "neck", "head",
    "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow", "r_hand",
    "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot",
)
_ARM = ("shoulder", "elbow", "hand")
_LEG = ("hip", "knee", "foot")


def best_assignment_errors(recon: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, tuple[bool, bool]]:
    """Per-joint 2D errors ``[16]`` (EVAL_JOINTS order) under the best arm and leg assignment.

    Left/right are unknown in a sketch, so the two arms (and independently the two legs) are
    matched to the truth whichever way gives the smaller summed error.

    Returns
    -------
    errors : float array [16], pixels
    swapped : (arms_swapped, legs_swapped)
    """
    rec = np.array(recon, dtype=np.float64)
    swaps = []
    for names in (_ARM, _LEG):
        li = [CI[f"l_{n}"] for n in names]
        ri = [CI[f"r_{n}"] for n in names]
        straight = np.linalg.norm(rec[li] - truth[li], axis=1).sum() + np.linalg.norm(
            rec[ri] - truth[ri], axis=1).sum()
        crossed = np.linalg.norm(rec[li] - truth[ri], axis=1).sum() + np.linalg.norm(
            rec[ri] - truth[li], axis=1).sum()
        sw = bool(crossed < straight)
        if sw:
            rec[li + ri] = rec[ri + li]
        swaps.append(sw)
    idx = [CI[n] for n in EVAL_JOINTS]
    return np.linalg.norm(rec[idx] - truth[idx], axis=1), (swaps[0], swaps[1])


def limb_side_checks(recon: np.ndarray, truth: np.ndarray, min_bend: float = 0.05):
    """Is each elbow/knee on the correct side of its limb line (shoulder-hand, hip-foot)?

    ``recon`` must already carry the best assignment (see :func:`best_assignment_errors`).
    Limbs whose true middle joint lies within ``min_bend`` x limb-line length of the line are
    straight: no side to get right, and they are skipped.

    Returns
    -------
    list of (joint_name, correct: bool)
    """
    out = []
    for g in "lr":
        for a, m, b in ((f"{g}_shoulder", f"{g}_elbow", f"{g}_hand"), (f"{g}_hip", f"{g}_knee", f"{g}_foot")):
            ta, tm, tb = truth[CI[a]], truth[CI[m]], truth[CI[b]]
            ra, rm, rb = recon[CI[a]], recon[CI[m]], recon[CI[b]]
            line = tb - ta
            ln = np.linalg.norm(line)
            if ln <= 1e-9:
                continue
            side_t = (line[0] * (tm - ta)[1] - line[1] * (tm - ta)[0]) / ln
            if abs(side_t) < min_bend * ln:
                continue
            rl = rb - ra
            side_r = rl[0] * (rm - ra)[1] - rl[1] * (rm - ra)[0]
            out.append((m, bool(np.sign(side_r) == np.sign(side_t))))
    return out


def apply_swaps(recon: np.ndarray, swapped: tuple[bool, bool]) -> np.ndarray:
    """``recon`` ``[18, 2]`` with arms and/or legs exchanged between l_ and r_."""
    rec = np.array(recon, dtype=np.float64)
    for sw, names in zip(swapped, (_ARM, _LEG)):
        if sw:
            li = [CI[f"l_{n}"] for n in names]
            ri = [CI[f"r_{n}"] for n in names]
            rec[li + ri] = rec[ri + li]
    return rec
