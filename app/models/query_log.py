"""What was asked, and what it answered: the project's ``sketches`` and ``queries`` lists (no Qt).

Every query the window answers is recorded here (:meth:`QueryLog.record`): the
``sketchanim.sketch/1`` documents it was asked with go to :attr:`QueryLog.sketches` (a document
equal to one already there is stored once, so a sketch re-queried after a library change or a
project reopen keeps its index), and the query goes to :attr:`QueryLog.queries` as the
``sketchanim.project/1`` entry ``{"sketches": [i, ...], "curves": n, "matches": <matches/1>}``.
An answer equal to an entry already there (the same sketches, curves and results; only the time
it took differs) is that entry: reopening a project asks its restored canvas again, and that
answer must neither be logged twice nor leave its results unlinkable.
A block added to the sequence from a result carries :meth:`QueryLog.link`'s
``{"query": i, "result": rank}``, so the project can say how each block was found.

Both lists are exactly what :class:`sketchanim.storage.project.Project` holds and writes;
:meth:`QueryLog.load` takes them back from an opened project.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # annotations only: the log reads duck-typed attributes of both
    from sketchanim.core.sketchquery import SketchQuery
    from sketchanim.storage.results import QueryOutcome

__all__ = ["QueryLog", "QueryLogError"]


class QueryLogError(ValueError):
    """A link to an unrecorded query, a rank out of range, or lists that do not fit together."""


def _key(doc: Mapping[str, Any]) -> str:
    # Canonical JSON: equal documents (lists or tuples, any key order) give one key, and a
    # document that is not JSON-able fails here, before anything is stored.
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)


#: ``matches/1`` keys that say when and as what an answer was logged, not what it answered
_NOT_THE_ANSWER = ("elapsed_ms", "query_index")


def _entry_key(entry: Mapping[str, Any]) -> str:
    """Canonical JSON of a ``queries[i]`` entry without its elapsed time and index: equal keys
    are the same query with the same answer."""
    matches = entry.get("matches")
    if isinstance(matches, Mapping):
        matches = {k: v for k, v in matches.items() if k not in _NOT_THE_ANSWER}
    return _key({"sketches": list(entry.get("sketches", ())), "curves": entry.get("curves"), "matches": matches})


class QueryLog:
    """The sketches queried and the queries answered, in the order they were asked.

    Attributes
    ----------
    sketches : tuple of dict
        ``sketchanim.sketch/1`` documents, each stored once (plain JSON values).
    queries : tuple of dict
        ``{"sketches": [int, ...], "curves": int, "matches": dict}``: indices into
        :attr:`sketches`, the number of motion and rotation curves the query used, and its
        ``sketchanim.matches/1`` document (``query_index`` = the entry's index).
    """

    def __init__(self) -> None:
        self._sketches: list[dict] = []
        self._queries: list[dict] = []
        self._index: dict[str, int] = {}  # canonical JSON of a sketch -> its index
        self._entries: dict[str, int] = {}  # _entry_key of a query -> its (first) index
        # outcomes recorded in this run, by identity (an outcome holds dicts: not hashable);
        # the outcome is kept beside its index so that its id is never reused meanwhile
        self._recorded: dict[int, tuple[Any, int]] = {}

    # -- reading -------------------------------------------------------------------------------

    @property
    def sketches(self) -> tuple[dict, ...]:
        return tuple(dict(s) for s in self._sketches)

    @property
    def queries(self) -> tuple[dict, ...]:
        return tuple(dict(q, sketches=list(q["sketches"])) for q in self._queries)

    def __len__(self) -> int:
        return len(self._queries)

    def sketches_of(self, query_index: int) -> list[dict]:
        """The sketch documents query ``query_index`` was asked with (the first is the anchor).

        Raises
        ------
        QueryLogError
            There is no such query.
        """
        q = self._query(query_index)
        return [json.loads(json.dumps(self._sketches[i])) for i in q["sketches"]]

    def query_index(self, outcome: QueryOutcome) -> int | None:
        """The index :meth:`record` gave ``outcome`` (the same object), or None."""
        got = self._recorded.get(id(outcome))
        return got[1] if got is not None and got[0] is outcome else None

    # -- writing -------------------------------------------------------------------------------

    def record(self, query: SketchQuery, outcome: QueryOutcome) -> int:
        """Keep ``query`` and its answer; returns the query's index.

        Parameters
        ----------
        query : SketchQuery
            Its ``sketches`` (``sketchanim.sketch/1`` dicts) are stored, each one once, and
            ``n_curves`` is the entry's ``curves``.
        outcome : QueryOutcome
            ``outcome.document(i)`` is the entry's ``matches``. Recording the same outcome
            object again returns its index and stores nothing; so does an outcome equal to an
            entry already there (same sketches, curves and results, ``elapsed_ms`` aside), and
            its results link to that entry.
        """
        known = self.query_index(outcome)
        if known is not None:
            return known
        keys = [_key(d) for d in getattr(query, "sketches", ())]
        i = len(self._queries)
        matches = outcome.document(i)
        json.dumps(matches, allow_nan=False)  # a value that cannot be saved fails before storing
        # sketch indices as they would be: a sketch not stored yet is in no entry either
        idx = [self._index.get(k, -1) for k in keys]
        entry = {"sketches": idx, "curves": int(getattr(query, "n_curves", 0)), "matches": matches}
        same = self._entries.get(_entry_key(entry)) if -1 not in idx else None
        if same is not None:
            self._recorded[id(outcome)] = (outcome, same)
            return same
        for n, k in enumerate(keys):
            if k not in self._index:
                self._index[k] = len(self._sketches)
                self._sketches.append(json.loads(k))
            idx[n] = self._index[k]
        self._queries.append(entry)
        self._entries.setdefault(_entry_key(entry), i)
        self._recorded[id(outcome)] = (outcome, i)
        return i

    def link(self, outcome: QueryOutcome, rank: int) -> dict:
        """``{"query": i, "result": rank}`` for a block added from ``outcome.results[rank]``.

        Raises
        ------
        QueryLogError
            ``outcome`` was not recorded, or has no result ``rank``.
        """
        i = self.query_index(outcome)
        if i is None:
            raise QueryLogError("the result's query was not recorded in this project")
        n = len(outcome.results)
        if isinstance(rank, bool) or not isinstance(rank, int) or not 0 <= rank < n:
            raise QueryLogError(f"query {i} has no result of rank {rank!r} (it has {n})")
        return {"query": i, "result": int(rank)}

    def load(self, sketches: Iterable[Mapping], queries: Iterable[Mapping]) -> None:
        """Replace the content with a project's ``sketches`` and ``queries``.

        The lists are those :meth:`Project.from_dict <sketchanim.storage.project.Project.from_dict>`
        validated; only their fit is checked here (nothing is changed when it fails).

        Raises
        ------
        QueryLogError
            ``queries[i].sketches[k]`` names no sketch, or a value is not JSON.
        """
        try:
            docs = [json.loads(_key(dict(s))) for s in sketches]
        except (TypeError, ValueError) as exc:
            raise QueryLogError(f"sketches: not JSON values ({exc})") from None
        qs: list[dict] = []
        for i, q in enumerate(queries):
            q = dict(q)
            idx = q.get("sketches", [])
            if not isinstance(idx, Sequence) or isinstance(idx, str):
                raise QueryLogError(f"queries[{i}].sketches: must be a list of sketch indices")
            for k, v in enumerate(idx):
                if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < len(docs):
                    raise QueryLogError(f"queries[{i}].sketches[{k}]: sketch index {v!r} is out of range "
                                        f"(there are {len(docs)} sketches)")
            q["sketches"] = [int(v) for v in idx]
            qs.append(q)
        self.clear()
        self._sketches = docs
        self._queries = qs
        # equal documents in a hand-made file: the first one is the one new queries name
        for n, d in enumerate(docs):
            self._index.setdefault(_key(d), n)
        for n, q in enumerate(qs):
            try:
                self._entries.setdefault(_entry_key(q), n)
            except (TypeError, ValueError):  # a value that is not JSON: no later answer equals it
                pass

    def clear(self) -> None:
        """Forget every sketch and query (a new project)."""
        self._sketches, self._queries = [], []
        self._index.clear()
        self._entries.clear()
        self._recorded.clear()

    def _query(self, i: int) -> dict:
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < len(self._queries):
            raise QueryLogError(f"there is no query {i!r} (the project has {len(self._queries)})")
        return self._queries[i]
