"""The queries behind a project's blocks, checked as :func:`sketchanim.storage.verify.verify_input`
states them: each block's link to the result it was added from (the result names the block's
clip; its matched frames lie in the block's window), each linked query's results (clips of the
database with their sources, curves as the sketches hold them) and the query asked again
through ``Library.query`` (read-only), which must give the recorded ranks up to the chosen one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from .db import DatabaseError
from .project import database_sha256

__all__ = ["SCORE_TOLERANCE", "block_link", "link_problem", "link_notes", "link_frames"]


def _short(h: str | None) -> str:
    return "none" if h is None else f"{h[:16]}…"


def _brief(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:19] + "…" + text[-19:]


#: How far a score asked again may differ from the one recorded (the matcher's float noise across
#: thread counts and numba builds is orders of magnitude smaller; a forged score is not).
SCORE_TOLERANCE = 1e-3

_CURVE_ROLES = ("motion", "rotation")


def block_link(info: Mapping) -> tuple[int, int] | None:
    """``(query, result)`` a block's ``info`` names (integers, not booleans), or None."""
    q, r = info.get("query"), info.get("result")
    if isinstance(q, bool) or isinstance(r, bool) or not isinstance(q, int) or not isinstance(r, int):
        return None
    return q, r


def _same_clip(block, rec: Mapping) -> bool:
    """Result ``rec`` names ``block``'s clip: the same ``clip_id`` where both have one, the same
    ``source`` where both have one, and at least one of the two compared."""
    cid, src = rec.get("clip_id"), rec.get("source")
    compared = False
    if block.clip_id is not None and cid is not None:
        if isinstance(cid, bool) or cid != block.clip_id:
            return False
        compared = True
    if block.source is not None and src is not None:
        if src != block.source:
            return False
        compared = True
    return compared


def link_problem(block, query: int, result: int, rec: Mapping) -> str | None:
    """One line when ``rec`` (result ``result`` of query ``query``, a matches/1 result) names
    another clip than ``block`` (a :class:`~sketchanim.core.timeline.Block`): the link then
    does not say how the block was found. None when it names the block's clip."""
    if _same_clip(block, rec):
        return None
    return (f"its link names result {result} of query {query}, which is clip {rec.get('clip_id')} "
            f"({rec.get('source')}) frame {rec.get('frame')}, not the block's clip {block.clip_id} ({block.source}): "
            "the link does not say how this block was found")


def link_frames(rec: Mapping) -> list[int]:
    """The frames result ``rec`` matched: its ``frame`` and every key pose's ``poses[].frame``
    (integers, in that order, each once)."""
    out: list[int] = []
    poses = rec.get("poses") if isinstance(rec.get("poses"), list) else []
    for f in [rec.get("frame")] + [p.get("frame") for p in poses if isinstance(p, Mapping)]:
        if isinstance(f, int) and not isinstance(f, bool) and f not in out:
            out.append(f)
    return out


def link_notes(block, rec: Mapping) -> list[str]:
    """What a reader should know of a link to a result of the block's own clip: the matched
    frames (:func:`link_frames`) outside the block's window ``[from_frame, to_frame]``."""
    outside = [f for f in link_frames(rec) if not block.from_frame <= f <= block.to_frame]
    if not outside:
        return []
    what = (f"matched frame {outside[0]} is" if len(outside) == 1 else
            f"matched frames {', '.join(str(f) for f in outside)} are")
    return [f"{what} outside frames {block.from_frame}-{block.to_frame}: the block was edited after it was added"]


def _n_curve_strokes(project, indices) -> int:
    """Motion and rotation strokes of the project's sketches ``indices``: the curves a query
    built from them holds (:meth:`sketchanim.core.sketchquery.SketchQuery.n_curves`)."""
    n = 0
    for i in indices:
        doc = project.sketches[i] if 0 <= i < len(project.sketches) else {}
        strokes = doc.get("strokes") if isinstance(doc, Mapping) else None
        n += sum(1 for st in strokes or [] if isinstance(st, Mapping) and st.get("role") in _CURVE_ROLES)
    return n


def _num(v) -> str:
    return f"{v:.3f}" if isinstance(v, (int, float)) and not isinstance(v, bool) else repr(v)


def _result_line(rec) -> str:
    if rec is None:
        return "no result"
    if isinstance(rec, Mapping):
        cid, frame, score, fit = rec.get("clip_id"), rec.get("frame"), rec.get("score"), rec.get("fit_score")
    else:  # a MatchResult
        cid, frame, score, fit = rec.clip_id, rec.frame, rec.score, rec.fit_score
    return f"clip {cid} frame {frame} S={_num(score)}" + ("" if fit is None else f" fit S={_num(fit)}")


#: ``top_k`` of the queries the window (``LiveQuery``) and ``sketchanim query`` ask by default:
#: an answer with fewer results than it asked for was asked with one of these.
_ASKED_TOP_K = (10, 12)


def _reproduce(library, project, q: int, query: Mapping, upto: int) -> str | None:
    """Ask query ``q`` again (``Library.query`` of its sketches) and compare ranks ``0..upto``
    with the recorded ones (clip, frame, score and, where recorded, ``fit_score``, each within
    :data:`SCORE_TOLERANCE`); one line for the first that differs, else None.

    The engine's candidate pool grows with ``top_k``, so the query is asked with ``top_k`` its
    results' count; when that differs, with each of :data:`_ASKED_TOP_K` above the count whose
    answer has that count too (an answer shorter than what was asked for).
    """
    from sketchanim.core.match.types import MatchError
    from sketchanim.core.multipose import MultiPoseError
    from sketchanim.core.sketchquery import SketchQuery, SketchQueryError

    results = query["matches"]["results"]
    n = max(len(results), 1)
    first_line = None
    for top_k in dict.fromkeys((n, *(k for k in _ASKED_TOP_K if k > n))):
        try:
            docs = [project.sketches[i] for i in query.get("sketches") or []]
            # asked on the engine that answered it (the document names the reference only)
            engine = "reference" if query["matches"].get("engine") == "reference" else None
            got = library.query(SketchQuery.from_sketches(docs, top_k=top_k), engine=engine).results
        except (SketchQueryError, MatchError, MultiPoseError, ValueError) as exc:
            return f"query {q} cannot be asked again ({str(exc)[:200]})"
        if top_k != n and len(got) != len(results):
            continue  # this top_k gives another count: not how the recorded answer was asked
        line = _first_difference(q, results, got, upto)
        if line is None:
            return None
        first_line = first_line or line
    return first_line


def _first_difference(q: int, results, got, upto: int) -> str | None:
    for k in range(upto + 1):
        was, now = results[k], got[k] if k < len(got) else None
        if now is not None and now.clip_id == was.get("clip_id") and now.frame == was.get("frame"):
            if abs(float(now.score) - float(was.get("score"))) > SCORE_TOLERANCE:
                return f"query {q} does not reproduce: rank {k} was {_result_line(was)}, now S={now.score:.3f}"
            # a recorded fit_score states the result's own fit: it must be what the frame scores again
            if "fit_score" in was and abs(float(now.fit) - float(was["fit_score"])) > SCORE_TOLERANCE:
                return (f"query {q} does not reproduce: rank {k} was {_result_line(was)}, now fit S={now.fit:.3f} "
                        "(the recorded fit_score is not that frame's fit)")
            continue
        return f"query {q} does not reproduce: rank {k} was {_result_line(was)}, now {_result_line(now)}"
    return None


#: :func:`_signed_database` of a project whose last verified save records no database identity.
_UNBOUND = object()


def _is_sha256(value) -> bool:
    return isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value)


def _signed_database(src: Path, project, audit: Mapping | None, problems: list[str]):
    """The database content sha256 (str, or None: not known) the last verified ``project.save``
    of ``project`` records (``params.database_sha256``), or :data:`_UNBOUND` when the log is
    not verified or that save records none (a log written before saves recorded it; the audit
    check says so). The project's ``database.sha256`` must be the recorded one: else a problem.
    """
    if audit is None or audit.get("status") != "verified" or not isinstance(audit.get("last_save"), Mapping):
        return _UNBOUND
    save = audit["last_save"]
    if "database_sha256" not in save:
        return _UNBOUND
    log = Path(str(audit.get("path"))).name
    signed = save["database_sha256"]
    if signed is not None and not _is_sha256(signed):
        problems.append(f"audit log {audit.get('path')}: the last project.save's database_sha256 {_brief(signed)} is "
                        "not a sha256 (hex): the database the project was saved with is not known")
        return None
    stated = project.database.sha256 if project.database is not None else None
    if stated != signed:
        problems.append(f"{src}: $.database.sha256: the project's database sha256 was changed after its last signed "
                        f"save (the project states {_short(stated)}, the save signed in {log} recorded "
                        f"{_short(signed)})")
    return signed


def _check_queries(src: Path, project, timeline, database, db_path, problems: list[str],
                   warnings: list[str], signed=_UNBOUND) -> None:
    """The queries the project's blocks were found by (:func:`block_link`).

    Each linked block's result must name the block's clip (else a problem); a matched frame
    outside the block's window is a warning. Every result of a linked query must name a clip
    of ``database`` with that source, its ``curves`` must be the motion and rotation strokes
    of its sketches, and asking it again on the database must give the recorded ranks up to
    the one chosen (:func:`_reproduce`): a problem when the database has the content the
    project was saved with, a warning that the library changed otherwise.

    ``signed`` is :func:`_signed_database` of the project: the content identity its last
    verified signed save records decides (a recorded None: the library is not known to have
    changed, so a problem); :data:`_UNBOUND` (no such save) leaves it to the project's own
    ``database.sha256``.
    """
    linked: dict[int, int] = {}
    for k, b in enumerate(timeline.blocks):
        link = block_link(b.info)
        if link is None:
            continue
        q, r = link
        try:
            rec = project.queries[q]["matches"]["results"][r]
        except (IndexError, KeyError, TypeError):
            problems.append(f"{src}: block {k}: its link (query {q}, result {r}) names no result of the project")
            continue
        problem = link_problem(b, q, r, rec)
        if problem is not None:
            problems.append(f"{src}: block {k}: {problem}")
            continue
        warnings.extend(f"{src}: block {k}: {n}" for n in link_notes(b, rec))
        linked[q] = max(linked.get(q, -1), r)
    if not linked:
        return
    if signed is _UNBOUND:
        recorded = "the one recorded"
        try:
            same_content = project.database is not None and project.database.sha256 is not None \
                and project.database.mismatch(database) is None
        except DatabaseError:
            same_content = False
    elif signed is None:
        recorded, same_content = "", True  # not known to have changed
    else:
        recorded = "the one its signed save recorded"
        try:
            same_content = database_sha256(database) == signed
        except DatabaseError:
            same_content = True  # that the library changed cannot be shown
    library = None
    try:
        for q in sorted(linked):
            query = project.queries[q]
            at = f"$.queries[{q}]"
            for i, rec in enumerate(query["matches"]["results"]):
                cid = rec.get("clip_id")
                try:
                    info = database.clip(cid)
                except (KeyError, OverflowError, ValueError, TypeError):
                    problems.append(f"{src}: {at}.matches.results[{i}]: clip {cid} is not in the database "
                                    f"{database.path}")
                    continue
                if "source" in rec and rec["source"] != info.source:
                    problems.append(f"{src}: {at}.matches.results[{i}]: source {_brief(rec['source'])} is not "
                                    f"clip {cid}'s source in {database.path} ({info.source})")
            if "curves" in query:
                n = _n_curve_strokes(project, query.get("sketches") or [])
                if query["curves"] != n:
                    problems.append(f"{src}: {at}.curves: {query['curves']} curves, but its sketches hold {n} "
                                    "motion and rotation strokes")
            if library is None:
                from .library import Library
                try:
                    library = Library(db_path, read_only=True)
                except Exception as exc:  # noqa: BLE001 - a library that does not load is a failed check
                    problems.append(f"{src}: the queries cannot be asked again on {db_path} "
                                    f"({type(exc).__name__}: {str(exc)[:200]})")
                    library = False
            if library is False:
                continue
            try:
                line = _reproduce(library, project, q, query, linked[q])
            except Exception as exc:  # noqa: BLE001 - whatever the database makes the engine raise is a failed check
                line = f"query {q} cannot be asked again ({type(exc).__name__}: {str(exc)[:200]})"
            if line is None:
                continue
            if same_content and signed is None:
                problems.append(f"{src}: {line} (on {database.path}; the last signed save recorded no database "
                                "identity, so that the library changed since cannot be established)")
            elif same_content:
                problems.append(f"{src}: {line} (on {database.path}, the database content the project was saved "
                                "with)")
            else:
                warnings.append(f"{src}: {line}: the library changed since the project was saved (its content "
                                f"sha256 differs from {recorded}), so its results are not expected to reproduce")
    finally:
        if library:
            library.close()


# ----------------------------------------------------------------------------- the verification
