"""Plots of the report (matplotlib, Agg): every block's match score, joint speeds over time.

matplotlib is imported by the functions that plot (its import costs about half a second),
so a report without images does not load it.
"""

from __future__ import annotations

import io

import numpy as np

from sketchanim.core.compose import KINDS
from sketchanim.core.skeleton import CANONICAL_NAMES

__all__ = ["plot_scores", "plot_speeds"]

_KIND_COLOURS = {"retrieved": "#2e7d32", "blend": "#ef6c00", "interpolated": "#c62828", "resampled": "#6a1b9a"}


def plot_scores(blocks: list[dict]) -> bytes:
    """PNG: one bar per block on the timeline, coloured by the score of the result it was added
    from (else the best result in its window; hatched: none), the matched frames marked."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 2.8), dpi=100)
    ax = fig.add_subplot(111)
    for k, b in enumerate(blocks):
        t0, t1 = b["start"], b["end"]
        # The result the block was added from, else the best result in its window.
        best = b["found_by"] if b.get("found_by") and "score" in b["found_by"] else b["best_match"]
        if best is None:
            ax.barh(k, t1 - t0, left=t0, color="#cccccc", hatch="//", edgecolor="#888888")
            ax.text(t0 + 0.02, k, "no query", va="center", fontsize=8)
        else:
            ax.barh(k, t1 - t0, left=t0, color=matplotlib.colormaps["viridis"](best["score"]), edgecolor="#333333")
            ax.text(t0 + 0.02, k, f"S = {best['score']:.3f} (query {best['query']})", va="center", fontsize=8,
                    color="white" if best["score"] < 0.6 else "black")
        for h in b["matches"]:
            ax.plot(t0 + (h["frame"] - b["from_frame"]) / b["fps"] / max(b["speed"], 1e-9), k + 0.3, "v",
                    color="black", markersize=4)
    ax.set_yticks(range(len(blocks)), [f"block {b['index']}" for b in blocks])
    ax.invert_yaxis()
    ax.set_xlabel("timeline (s)")
    ax.set_title("blocks and the match score S(p, r) that chose them (triangles: matched frames)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def plot_speeds(positions: np.ndarray, fps: float, kinds: np.ndarray) -> bytes:
    """PNG: speeds (m/s) of six joints of ``positions [F, 18, 3]`` over composed time, the
    synthesised frames (``kinds [F]``, indices into ``core.compose.KINDS``) shaded."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    pos = np.asarray(positions, dtype=np.float64)
    t = np.arange(len(pos)) / fps
    vel = np.gradient(pos, axis=0) * fps if len(pos) > 1 else np.zeros_like(pos)
    speed = np.linalg.norm(vel, axis=-1)
    fig = Figure(figsize=(7.5, 3.0), dpi=100)
    ax = fig.add_subplot(111)
    for name in ("pelvis", "head", "l_hand", "r_hand", "l_foot", "r_foot"):
        ax.plot(t, speed[:, CANONICAL_NAMES.index(name)], label=name, linewidth=1)
    top = float(np.nanmax(speed)) if speed.size else 1.0
    for i, kind in enumerate(KINDS):
        if kind == "retrieved":
            continue
        mask = kinds == i
        if np.any(mask):
            ax.fill_between(t, 0, top, where=mask, color=_KIND_COLOURS[kind], alpha=0.15, step="mid", label=kind)
    ax.set_xlabel("composed time (s)")
    ax.set_ylabel("joint speed (m/s)")
    ax.legend(fontsize=7, ncol=5, loc="upper right")
    ax.set_title("joint speeds (shaded: synthesised frames)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
