"""The readable table ``sketchanim query`` prints without ``--json``: one block per query.

Columns: rank (1 = best), score, the clip (id and name), the matched frame and its time in the
clip, the estimated camera (azimuth / elevation, degrees), the left/right swap and, for a
multi-pose query, every key pose's matched frame. Results in expected-hit order (a loose
drawing, :mod:`sketchanim.core.expected_hits`) say so under the header and add a ``fit`` column:
each result's own fit score (its ``score`` is capped by the one above it).
"""

from __future__ import annotations

NAME_CHARS = 32


def _clip(name: str) -> str:
    return name if len(name) <= NAME_CHARS else name[: NAME_CHARS - 3] + "..."


def header(doc: dict, n_results: int) -> str:
    """``query 0: 5 results in 42.1 ms`` with how it was answered (poses, curves) and the line."""
    where = f"query {doc['query_index']}" + (f" (line {doc['line']})" if "line" in doc else "")
    how = []
    if "poses" in doc:
        how.append(f"{doc['poses']} key poses")
    if "curves" in doc:
        c = doc["curves"]
        how.append(f"{c['motion']} motion and {c['rotation']} rotation curve(s)")
    what = f"{n_results} result{'s' if n_results != 1 else ''}" if n_results else "no results"
    return f"{where}: {what} in {doc['elapsed_ms']:.1f} ms" + (f" ({', '.join(how)})" if how else "")


def render(doc: dict, outcome) -> str:
    """The table of one answer: ``doc`` is its matches/1 document (for the header and an
    ``error``), ``outcome`` its :class:`~sketchanim.storage.results.QueryOutcome` (None when
    the query failed)."""
    if "error" in doc:
        where = f"query {doc['query_index']}" + (f" (line {doc['line']})" if "line" in doc else "")
        return f"{where}: not answered: {doc['error']}"
    results = () if outcome is None else outcome.results
    lines = [header(doc, len(results))]
    if not results:
        return lines[0]
    multi = any(r.poses for r in results)
    agreed = getattr(outcome, "ranking", "fit") == "expected_hits"
    if agreed:
        lines.append("ordered by agreement (a loose drawing): the pose most of the well-fitting matches agree on "
                     "first; fit = each result's own fit score")
    cols = f"{'rank':>4}  {'score':>6}  " + (f"{'fit':>6}  " if agreed else "") + f"{'clip':>5}  {'name':<{NAME_CHARS}}  {'frame':>7}  {'time s':>8}  " \
           f"{'camera az / el':>15}  {'swap':<5}"
    lines.append((cols + ("  poses at frames" if multi else "")).rstrip())
    for r in results:
        row = (f"{r.rank + 1:>4}  {r.score:6.3f}  " + (f"{r.fit:6.3f}  " if agreed else "") + f"{r.clip_id:>5}  {_clip(r.name):<{NAME_CHARS}}  {r.frame:>7}  "
               f"{r.time:8.3f}  {r.azimuth_deg:7.1f} /{r.elevation_deg:6.1f}  {r.swap:<5}")
        if multi:
            row += "  " + ", ".join("-" if p.frame < 0 else str(p.frame) for p in r.poses)
        lines.append(row.rstrip())
    return "\n".join(lines)
