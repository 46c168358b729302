"""The report's interactions between characters: the document's ``interactions``, their plots and contact tables.

An interaction is one :class:`~sketchanim.core.cast.MeasurementSpec` measured over the scene
clock (:func:`sketchanim.core.cast.measure`): the distance between a joint of one character
and a joint of another at every scene frame, its closing speed, and the **contacts** (maximal
runs of scene frames with the distance strictly under the threshold). Scene frame ``k`` is at
``scene_clock.start_s + k / scene_clock.fps`` seconds.

:func:`interactions_section` gives the document's ``interactions`` (one
:meth:`~sketchanim.core.cast.Interaction.summary` each) and ``scene_clock``;
:func:`plot_interaction` draws one measurement (matplotlib, Agg, imported when called);
:func:`contact_rows` is what the page's contact table shows.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np

from sketchanim.core.cast import ComposedCast, Interaction

__all__ = ["contact_rows", "interactions_section", "plot_interaction", "scene_clock"]

_CONTACT_COLOUR = "#c62828"


def scene_clock(cast: ComposedCast) -> dict:
    """``{"fps", "start_s", "frames"}``: the scene clock of ``cast`` (frame 0 at ``start_s``)."""
    return {"fps": float(cast.fps), "start_s": round(float(cast.start_s), 6), "frames": int(cast.n_frames)}


def interactions_section(cast: ComposedCast, interactions: Sequence[Interaction]) -> dict:
    """The document's ``{"interactions": [summary, ...], "scene_clock": {...}}``."""
    return {"interactions": [i.summary() for i in interactions], "scene_clock": scene_clock(cast)}


def contact_rows(summary: Mapping, fps: float) -> list[dict]:
    """The contact table of one interaction summary: per contact its scene frames (first, last,
    inclusive), times (s), duration (s: ``end - start``, and in frames ``last - first + 1``),
    the minimum distance (m) with its scene frame and time, and the nearest joints there."""
    out = []
    for n, c in enumerate(summary.get("contacts") or [], start=1):
        first, last = (int(x) for x in c["frames"])
        out.append({"n": n, "first": first, "last": last, "start_s": c["start_s"], "end_s": c["end_s"],
                    "duration_s": float(c["end_s"]) - float(c["start_s"]), "n_frames": last - first + 1,
                    "min_distance_m": c["min_distance_m"], "min_frame": c["min_frame"],
                    "min_s": float(c["start_s"]) + (int(c["min_frame"]) - first) / float(fps),
                    "joints": " – ".join(str(j) for j in c.get("joints") or [])})
    return out


def _plain(text: str) -> str:
    """``text`` as matplotlib draws it literally: a ``$`` (from a character's name or label) would
    otherwise start mathtext, which a name like ``$\\x{$`` makes fail."""
    return str(text).replace("$", r"\$")


def plot_interaction(interaction: Interaction, fps: float) -> bytes:
    """PNG: the distance (m) and the closing speed (m/s) of ``interaction`` over scene time.

    Two panels sharing the time axis (scene seconds). The threshold is a dashed line on the
    distance panel; each contact is shaded on both panels over its scene frames (each frame
    covering half a frame either side of its time, so a one-frame contact stays visible) and
    numbered as in the contact table; the closest approach is marked. Where a character is not
    in the scene the curves have no value (gaps).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    t = np.asarray(interaction.times, dtype=np.float64)
    d = np.asarray(interaction.distance, dtype=np.float64)
    v = np.asarray(interaction.closing_speed, dtype=np.float64)
    spec = interaction.spec
    fig = Figure(figsize=(7.5, 3.8), dpi=100)
    ax_d, ax_v = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    ax_d.plot(t, d, color="#1565c0", linewidth=1.2, label="distance")
    ax_d.axhline(spec.threshold_m, color=_CONTACT_COLOUR, linestyle="--", linewidth=1.0,
                 label=f"threshold {spec.threshold_m:g} m")
    half = 0.5 / float(fps)
    for n, c in enumerate(interaction.contacts, start=1):
        for ax in (ax_d, ax_v):
            ax.axvspan(c.start_s - half, c.end_s + half, color=_CONTACT_COLOUR, alpha=0.22, linewidth=0)
        ax_d.text((c.start_s + c.end_s) / 2, 0.96, str(n), transform=ax_d.get_xaxis_transform(), ha="center",
                  va="top", fontsize=7, fontweight="bold", color=_CONTACT_COLOUR)
    if np.isfinite(d).any():
        k = int(np.nanargmin(d))
        ax_d.plot([t[k]], [d[k]], "v", color="black", markersize=5,
                  label=f"closest {d[k]:.3f} m at {t[k]:.3f} s")
        top = float(np.nanmax(d))
        ax_d.set_ylim(0.0, max(top * 1.05, spec.threshold_m * 1.5))
    ax_d.set_ylabel("distance (m)")
    ax_d.legend(fontsize=7, loc="upper right")
    ax_d.set_title(f"{_plain(spec.title)}: distance and closing speed (shaded: contacts, distance under the "
                   "threshold)", fontsize=9)
    ax_v.plot(t, v, color="#2e7d32", linewidth=1.0)
    ax_v.axhline(0.0, color="#888888", linewidth=0.6)
    ax_v.set_ylabel("closing (m/s)")
    ax_v.set_xlabel("scene time (s)")
    if len(t):
        ax_v.set_xlim(float(t[0]), float(t[-1]) if len(t) > 1 else float(t[0]) + 1.0)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
