"""Plots of the report (matplotlib, Agg): every block's match score, joint speeds over time.

matplotlib is imported by the functions that plot (its import costs about half a second),
so a report without images does not load it.
"""

from __future__ import annotations

import io

import numpy as np

from sketchanim.core.compose import KINDS
from sketchanim.core.skeleton import CANONICAL_NAMES

from .queries import fit_of

__all__ = ["plot_scores", "plot_speeds"]

_KIND_COLOURS = {"retrieved": "#2e7d32", "blend": "#ef6c00", "interpolated": "#c62828", "resampled": "#6a1b9a"}


def plot_scores(blocks: list[dict]) -> bytes:
    """PNG: one bar per block on the timeline, coloured by the fit score of the result it was
    added from (else the best result in its window; hatched: none), the matched frames marked.
    The fit is the record's ``fit_score`` where it has one (a result in expected-hit order shows
    a score capped by the one above it), else its ``score``."""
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
            fit = fit_of(best)
            ax.barh(k, t1 - t0, left=t0, color=matplotlib.colormaps["viridis"](fit), edgecolor="#333333")
            ax.text(t0 + 0.02, k, f"fit S = {fit:.3f} (query {best['query']})", va="center", fontsize=8,
                    color="white" if fit < 0.6 else "black")
        for h in b["matches"]:
            ax.plot(t0 + (h["frame"] - b["from_frame"]) / b["fps"] / max(b["speed"], 1e-9), k + 0.3, "v",
                    color="black", markersize=4)
    ax.set_yticks(range(len(blocks)), [f"block {b['index']}" for b in blocks])
    ax.invert_yaxis()
    ax.set_xlabel("timeline (s)")
    ax.set_title("blocks and the fit score S(p, r) of the result that chose them (triangles: matched frames)",
                 fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def plot_speeds(positions: np.ndarray, fps: float, kinds: np.ndarray, flags: list[dict] | None = None) -> bytes:
    """PNG: speeds (m/s) of six joints of ``positions [F, 18, 3]`` over composed time, the
    synthesised frames (``kinds [F]``, indices into ``core.compose.KINDS``) shaded.

    ``flags`` (the report's ``flags``, :func:`sketchanim.report.flags.flags`): each flag's
    ``frames`` range is outlined (dashed) and labelled with its number (1-based, its place in
    the list); a range shorter than 0.6 % of the plot is widened to that about its middle so
    that a two-frame cut stays visible. Flags of one range share a label (``"4, 5"``)."""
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
    if flags:
        # Room above the curves for the flag numbers; the legend beside the plot, off them.
        ax.set_ylim(0, top * 1.18 if top > 0 else 1.0)
        _mark_flags(ax, flags, fps, max(len(pos) / fps, 1e-9))
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        ax.set_title("joint speeds (shaded: synthesised frames; dashed and numbered: the report's flags)", fontsize=9)
    else:
        ax.legend(fontsize=7, ncol=5, loc="upper right")
        ax.set_title("joint speeds (shaded: synthesised frames)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _mark_flags(ax, flags: list[dict], fps: float, duration: float) -> None:
    """Outline every flag's range on ``ax`` and label it with the flag numbers (see plot_speeds)."""
    groups: dict[tuple[int, int], list[int]] = {}
    for n, f in enumerate(flags, start=1):
        a, b = (int(x) for x in f["frames"])
        groups.setdefault((a, b), []).append(n)
    trans = ax.get_xaxis_transform()  # x in seconds, y in axes fractions
    placed: list[tuple[float, float, int]] = []  # (x0, x1, level) of labels so far
    for (a, b), numbers in sorted(groups.items()):
        x0, x1 = (a - 0.5) / fps, (b + 0.5) / fps
        wide = 0.006 * duration
        if x1 - x0 < wide:
            mid = (x0 + x1) / 2
            x0, x1 = mid - wide / 2, mid + wide / 2
        ax.axvspan(x0, x1, facecolor="none", edgecolor="#212121", linewidth=1.0, linestyle="--", zorder=3)
        # Labels of ranges closer than 4 % of the plot are stacked downwards.
        level = 0
        while any(lv == level and x0 < q1 + 0.04 * duration and q0 < x1 + 0.04 * duration for q0, q1, lv in placed):
            level += 1
        placed.append((x0, x1, level))
        ax.text((x0 + x1) / 2, 0.97 - 0.09 * level, ", ".join(str(n) for n in numbers), transform=trans, ha="center",
                va="top", fontsize=7, fontweight="bold", zorder=4,
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "#212121", "linewidth": 0.6})
