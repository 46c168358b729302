"""Analytic stick-figure strokes shared by the sketch tests (image pixels, y down)."""

import numpy as np

from sketchanim.core.sketch import Stroke

# A front-view figure in image pixels (y down).
T = {
    "pelvis": (300, 400), "collar": (300, 250), "neck": (300, 225), "head": (300, 200),
    "l_shoulder": (345, 250), "l_elbow": (370, 325), "l_hand": (430, 360),
    "r_shoulder": (255, 250), "r_elbow": (235, 325), "r_hand": (200, 250),
    "l_hip": (322, 400), "l_knee": (350, 480), "l_foot": (330, 560),
    "r_hip": (278, 400), "r_knee": (260, 480), "r_foot": (200, 540),
}
TOL = 3.0  # pixels


def polyline(*verts, step=2.0):
    v = np.asarray(verts, float)
    out = [v[0]]
    for a, b in zip(v[:-1], v[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        out += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    xy = np.array(out)
    return np.column_stack([xy, np.linspace(0, 0.4, len(xy)), np.full(len(xy), 0.8)])


def loop(centre, r, start=0.3, turns=1.05):
    th = start + np.linspace(0, 2 * np.pi * turns, 80)
    xy = np.column_stack([centre[0] + r * np.cos(th), centre[1] + r * np.sin(th)])
    return np.column_stack([xy, np.linspace(0, 0.4, 80), np.ones(80)])


def limb(names, anchor=None, reverse=False):
    verts = ([T[anchor]] if anchor else []) + [T[n] for n in names]
    p = polyline(*verts)
    return p[::-1].copy() if reverse else p


def figure(spine_rev=False, head="loop", arm_anchor=(False, False), arm_rev=(False, False),
           leg_anchor=(False, False), leg_rev=(False, False), swap_arms=False):
    spine = polyline(T["pelvis"], T["collar"])
    if spine_rev:
        spine = spine[::-1].copy()
    h = loop(T["head"], 25) if head == "loop" else polyline(T["neck"], T["head"])
    if head == "short-rev":
        h = h[::-1].copy()
    arms = [limb([f"{g}_shoulder", f"{g}_elbow", f"{g}_hand"], "collar" if a else None, r)
            for g, a, r in zip("lr", arm_anchor, arm_rev)]
    if swap_arms:
        arms = arms[::-1]
    legs = [limb([f"{g}_hip", f"{g}_knee", f"{g}_foot"], "pelvis" if a else None, r)
            for g, a, r in zip("lr", leg_anchor, leg_rev)]
    return [Stroke("spine", spine), Stroke("head", h), Stroke("arm", arms[0]),
            Stroke("arm", arms[1]), Stroke("leg", legs[0]), Stroke("leg", legs[1])]
