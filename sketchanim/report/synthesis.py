"""How every composed frame was made, for reading: runs of frames, the joins that need synthesis, the ease curves."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from sketchanim.core.compose import Composed
from sketchanim.core.timeline import Timeline, plays_retrieved

__all__ = ["EASE_DESCRIPTIONS", "collapse_ranges", "synthesis_joins", "annotate_per_frame", "join_entries"]

# How each kind of synthesised frame is made (core/compose.py, steps 1 and 3).
EASE_DESCRIPTIONS = {
    "overlap": "blend: w = smoothstep((j + 1) / (L + 1)) = 3u^2 - 2u^3 over the L overlapping frames; "
               "slerp per joint, lerp of the root; foot locking by two-bone IK where both inputs are in contact",
    "nested": "blend in and out: w = smoothstep(1 - |2u - 1|), u = (j + 1) / (L + 1); slerp per joint, lerp of the root",
    "gap": "interpolation: slerp per joint at s = g / (G + 1) between the last frame before and the first frame "
           "after; root by a cubic Hermite curve with the two ends' velocities",
    "resampled": "resampling: composed frame k of m shows source position from + k (n - 1) / (m - 1); slerp per "
                 "joint and lerp of the root between the two source frames around it",
}


def collapse_ranges(per_frame: Sequence[Mapping]) -> list[dict]:
    """Runs of the per-frame list collapsed for reading.

    Consecutive ``retrieved`` frames of one source whose source frames go up by one become one
    row ``{"kind": "retrieved", "from": i0, "to": i1, "source": s, "source_from": f0,
    "source_to": f1}``; consecutive synthesised frames of one kind and join/block become
    ``{"kind": k, "from": i0, "to": i1, "inputs_first": [...], "inputs_last": [...]}``.
    """
    out: list[dict] = []
    for e in per_frame:
        i = int(e["i"])
        last = out[-1] if out else None
        if e["kind"] == "retrieved":
            if (last is not None and last["kind"] == "retrieved" and last["source"] == e["source"]
                    and last["to"] == i - 1 and last["source_to"] == e["frame"] - 1 and last.get("block") == e.get("block")):
                last["to"], last["source_to"] = i, int(e["frame"])
                continue
            out.append({"kind": "retrieved", "from": i, "to": i, "source": e["source"], "source_from": int(e["frame"]),
                        "source_to": int(e["frame"]), "block": e.get("block")})
        else:
            group = e.get("join", e.get("block"))
            if last is not None and last["kind"] == e["kind"] and last["to"] == i - 1 and last.get("group") == group:
                last["to"], last["inputs_last"] = i, e["inputs"]
                continue
            out.append({"kind": e["kind"], "from": i, "to": i, "group": group, "inputs_first": e["inputs"],
                        "inputs_last": e["inputs"]})
    return out


def synthesis_joins(timeline: Timeline) -> list[dict]:
    """Every join and block of ``timeline`` that needs synthesised frames (whatever its
    ``retrieved_only`` flag): what a retrieved-only reconstruction must fix.

    Each item: ``{"what": "join"|"block", "kind": gap|overlap|nested|resampled, "a", "b"
    (blocks), "frames": [first, last] composed frames, "n_frames", "description"}``.
    """
    if not timeline.blocks:
        return []
    lay = timeline.layout()
    out = []
    for j in lay.joins:
        if j.kind != "adjacent":
            out.append({"what": "join", "kind": j.kind, "a": j.a, "b": j.b, "frames": list(j.frames),
                        "n_frames": j.n_frames, "times": list(j.times), "description": j.describe()})
    for k in lay.order:
        b = timeline.blocks[k]
        if not plays_retrieved(b, lay.count[k], lay.fps):
            out.append({"what": "block", "kind": "resampled", "a": k, "b": k,
                        "frames": [lay.first[k], lay.first[k] + lay.count[k] - 1], "n_frames": lay.count[k],
                        "times": [b.start, b.end],
                        "description": f"block {k} ({b.describe()}): {b.n_frames} source frames at {b.fps:g} fps "
                                       f"played as {lay.count[k]} frames at {lay.fps:g} fps"})
    return out


def annotate_per_frame(per_frame: list[dict], composed: Composed) -> None:
    """Add the block (retrieved, resampled) or join (blend, interpolated) of every frame."""
    lay = composed.layout
    block_of = np.full(composed.n_frames, -1)
    for k in lay.order:
        block_of[lay.first[k]:lay.first[k] + lay.count[k]] = k
    join_of = np.full(composed.n_frames, -1)
    for n, j in enumerate(lay.joins):
        if j.n_frames:
            join_of[j.frames[0]:j.frames[1] + 1] = n
    for e in per_frame:
        i = e["i"]
        if e["kind"] in ("retrieved", "resampled"):
            e["block"] = int(block_of[i])
        else:
            e["join"] = int(join_of[i])


def join_entries(composed: Composed, foot_lock: bool) -> list[dict]:
    """The document's ``joins``: per join of ``composed``'s layout its blocks, kind, composed
    frames and method (:data:`EASE_DESCRIPTIONS`), its foot sliding (m/s per foot, plain and
    locked, from the composition's blend reports) or ``foot_sliding_reason``, and the placement
    it absorbs (``placement``) where there is one."""
    joins = []
    for n, j in enumerate(composed.layout.joins):
        joins.append({"index": n, "a": j.a, "b": j.b, "kind": j.kind, "frames": list(j.frames),
                      "n_frames": j.n_frames, "times": list(j.times),
                      "method": EASE_DESCRIPTIONS.get(j.kind, "none: the next block's first frame follows")})
    for jd in joins:
        jd["foot_sliding_m_per_s"] = None
        jd["foot_sliding_reason"] = (
            f"a gap of {jd['n_frames']} interpolated frames, not a blend: foot sliding is measured over a blend's frames"
            if jd["kind"] == "gap" else
            "no blended frames at this join (the next block's first frame follows): foot sliding is measured over a "
            "blend's frames" if not jd["n_frames"] else
            f"no blend report for this {jd['kind']} join: foot sliding is measured over an overlap's blended frames")
    for br in composed.blends:
        for jd in joins:
            if (jd["a"], jd["b"]) == (br.join.a, br.join.b):
                jd["foot_sliding_m_per_s"] = {"plain": [None if not np.isfinite(v) else float(v) for v in br.sliding_plain],
                                              "locked": [None if not np.isfinite(v) else float(v) for v in br.sliding_locked],
                                              "contact_frames": [int(n) for n in br.contact_frames],
                                              "foot_lock": bool(foot_lock)}
                jd["foot_sliding_reason"] = None
    for r in composed.placements:
        for jd in joins:
            if jd["b"] == r.block and not r.anchor:
                jd["placement"] = {"block": r.block, "offset_m": r.offset_m, "offset_deg": r.offset_deg,
                                   "jumps": r.jumps, "description": r.describe()}
    return joins
