"""The ranked results of the latest query and the user's selection among them (no Qt).

The window asks for a new query after every finished stroke; queries run in a worker and can
finish out of order, so each carries a *generation* number: :meth:`ResultsModel.next_generation`
is taken when a query is started and :meth:`ResultsModel.set_outcome` (or
:meth:`ResultsModel.set_results`) drops an answer whose generation is older than the newest one
shown (a stale result never replaces a newer one).

The answer is kept as the engine gave it: :attr:`ResultsModel.outcome` is the
``storage`` ``QueryOutcome`` (its ``results``, ``elapsed_ms`` and, when known, the ``query``
it answered), so the tiles, the project and the report all read the one object.

Distinct answers: with :attr:`ResultsModel.positions` set (the library's body-frame positions,
as the results panel sets it), an outcome given to :meth:`ResultsModel.set_outcome` is grouped
(:func:`sketchanim.storage.results.with_groups`): near-identical results are one tile with a
count, the top result's depth-flipped alternative is in the first row. :attr:`ResultsModel.rows`
are the tiles in grid order (a group's representative, then its members while the group is
expanded: :meth:`ResultsModel.toggle_group`). A selected row is an index into
:attr:`ResultsModel.results` (rank order), whatever tile shows it.

Events (psygnal)
----------------
``results_changed()``
    new results (or cleared).
``rows_changed()``
    a group was expanded or collapsed (the same results, other tiles).
``selection_changed(int)``
    the selected row (-1: none).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

from psygnal import Signal

from sketchanim.core import expected_hits as _eh
from sketchanim.storage.library import MatchResult
from sketchanim.storage.results import with_groups

log = logging.getLogger(__name__)


def score_caption(result: MatchResult) -> str:
    """A result's score as the tiles and the pose panel state it: its own fit score S(p, r)
    (:attr:`MatchResult.fit`), whatever order the results are in."""
    return f"fit S {result.fit:.3f}"


def ranking_reason(result: MatchResult, ranking: str) -> str:
    """Why a result stands where it does when the results are in expected-hit order
    (``ranking`` ``"expected_hits"``), else ``""``: the agreement of the close matches with its
    pose (:attr:`MatchResult.support` where known), its own fit, and its shown score where
    that is capped by the result above it."""
    if ranking != "expected_hits":
        return ""
    radius = f"{_eh.RADIUS * 100:g} % of stature"
    if result.support is not None:
        n, m = result.support
        why = (f"Ranked by agreement: {n} of the {m} best-fitting matches lie within {radius} of this pose"
               if n > 1 else f"Ranked by agreement: no other of the {m} best-fitting matches lies within "
                             f"{radius} of this pose (a distinct answer)")
    else:
        why = f"Ranked by agreement of the close matches (within {radius}), not by best fit"
    capped = result.fit_score is not None and result.fit_score != result.score
    # enough digits that a capped score reads as below its fit
    nd = 3 if not capped or f"{result.fit:.3f}" != f"{result.score:.3f}" else 5
    shown = f"; listed at S {result.score:.{nd}f}, capped by the result ranked above it" if capped else ""
    return f"{why} (its own fit S {result.fit:.{nd}f}{shown})."


@dataclass(frozen=True)
class TileRow:
    """One tile of the grid.

    Attributes
    ----------
    result : int
        Index into :attr:`ResultsModel.results`.
    group : int
        Index of its group (grid order).
    count : int
        Members of that group (1: a result of its own).
    member : bool
        A member shown because its group is expanded (False for the representative).
    flipped : bool
        The top result's depth-flipped alternative.
    """

    result: int
    group: int
    count: int
    member: bool = False
    flipped: bool = False


class ResultsModel:
    """Results (best first) of one generation, and the selected row."""

    results_changed = Signal()
    rows_changed = Signal()
    selection_changed = Signal(int)

    def __init__(self) -> None:
        self._results: tuple[MatchResult, ...] = ()
        self._generation = 0  # last generation handed out
        self._shown = 0  # generation of the results held
        self._selected = -1
        self.elapsed_ms: float | None = None
        self.message: str = ""
        #: The ``QueryOutcome`` shown (None when the results came through :meth:`set_results`).
        self.outcome = None
        #: ``clip_id -> body-frame positions [F, 18, 3]``: outcomes are grouped with it (None: not).
        self.positions: Callable | None = None
        self._groups: tuple[tuple[int, ...], ...] = ()
        self._expanded: set[int] = set()

    @property
    def results(self) -> tuple[MatchResult, ...]:
        return self._results

    def __len__(self) -> int:
        return len(self._results)

    @property
    def generation(self) -> int:
        """The newest generation handed out."""
        return self._generation

    @property
    def shown_generation(self) -> int:
        """Generation of the results currently held."""
        return self._shown

    def next_generation(self) -> int:
        """A new generation number for a query about to start."""
        self._generation += 1
        return self._generation

    def set_outcome(self, generation: int, outcome, message: str = "") -> bool:
        """Show a ``QueryOutcome`` of ``generation`` as it is (:attr:`outcome`; its ``results``
        and ``elapsed_ms`` become :attr:`results` and :attr:`elapsed_ms`); returns False (and
        changes nothing) when stale, as :meth:`set_results`."""
        if not self._fresh(generation):
            return False
        if self.positions is not None and not outcome.groups and outcome.results:
            try:
                outcome = with_groups(outcome, self.positions)
            except Exception as exc:  # noqa: BLE001  (a clip's motion that cannot be read: shown ungrouped)
                log.warning("results not grouped: %s", exc)
        self._show(generation, outcome.results, outcome.elapsed_ms, message, outcome)
        return True

    @property
    def query(self):
        """The ``SketchQuery`` the shown outcome answered (None when not known)."""
        return getattr(self.outcome, "query", None)

    def set_results(self, generation: int, results, elapsed_ms: float | None = None, message: str = "") -> bool:
        """Show ``results`` of ``generation``; returns False (and changes nothing) when stale.

        An answer is stale when a newer generation's answer is already shown, or when a newer
        query has been started since (its answer will replace this one anyway). No outcome is
        kept (:attr:`outcome` is None).
        """
        if not self._fresh(generation):
            return False
        self._show(generation, results, elapsed_ms, message, None)
        return True

    def _fresh(self, generation: int) -> bool:
        return not (generation < self._generation or generation <= self._shown)

    def _show(self, generation: int, results, elapsed_ms, message: str, outcome) -> None:
        self.outcome = outcome
        self._shown = generation
        self._results = tuple(results)
        self._groups = outcome.tiles() if outcome is not None else tuple((i,) for i in range(len(self._results)))
        self._expanded = set()
        self.elapsed_ms = elapsed_ms
        self.message = message
        self._selected = 0 if self._results else -1
        self.results_changed.emit()
        self.selection_changed.emit(self._selected)

    def clear(self, message: str = "") -> None:
        """Drop the results (e.g. the sketch was cleared); pending answers become stale."""
        self._shown = self.next_generation()
        self.outcome = None
        self._results = ()
        self._groups, self._expanded = (), set()
        self.elapsed_ms = None
        self.message = message
        self._selected = -1
        self.results_changed.emit()
        self.selection_changed.emit(-1)

    @property
    def selected(self) -> int:
        return self._selected

    @property
    def selected_result(self) -> MatchResult | None:
        return self._results[self._selected] if 0 <= self._selected < len(self._results) else None

    def select(self, row: int) -> None:
        row = int(row)
        if not self._results:
            row = -1
        else:
            row = max(0, min(row, len(self._results) - 1))
        if row != self._selected:
            self._selected = row
            self.selection_changed.emit(row)

    def select_next(self, step: int = 1) -> None:
        """Move the selection by ``step`` tiles in grid order (:attr:`rows`), wrapping around."""
        rows = self.rows
        if rows:
            at = self.row_of(self._selected)
            self.select(rows[(max(at, 0) + step) % len(rows)].result)

    # -- groups of near-identical results -------------------------------------------------------

    @property
    def groups(self) -> tuple[tuple[int, ...], ...]:
        """Indices into :attr:`results` per tile group, grid order, representative first."""
        return self._groups

    @property
    def note(self) -> str:
        """What the grouping says (the missing depth-flipped alternative), or ``""``."""
        return getattr(self.outcome, "note", "") or ""

    @property
    def ranking(self) -> str:
        """What orders the results: ``"fit"`` or ``"expected_hits"`` (the outcome's ``ranking``;
        ``"fit"`` for results given without an outcome)."""
        return getattr(self.outcome, "ranking", "fit") or "fit"

    def reason(self, result: MatchResult) -> str:
        """:func:`ranking_reason` of ``result`` in the shown order (``""`` in fit order)."""
        return ranking_reason(result, self.ranking)

    @property
    def rows(self) -> tuple[TileRow, ...]:
        """The tiles in grid order: each group's representative, followed by its other members
        while the group is expanded."""
        flipped = getattr(self.outcome, "flipped", -1)
        out = []
        for g, members in enumerate(self._groups):
            n = len(members)
            out.append(TileRow(members[0], g, n, False, members[0] == flipped))
            if g in self._expanded:
                out.extend(TileRow(m, g, n, True, m == flipped) for m in members[1:])
        return tuple(out)

    def row_of(self, result: int) -> int:
        """The tile showing ``result`` (its group's representative while the group is
        collapsed); -1 when none."""
        rows = self.rows
        for k, r in enumerate(rows):
            if r.result == result:
                return k
        for k, r in enumerate(rows):
            if result in self._groups[r.group]:
                return k
        return -1

    def is_expanded(self, group: int) -> bool:
        return group in self._expanded

    def expand(self, group: int, on: bool = True) -> None:
        """Show (True) or hide the members of ``group`` after its representative. Collapsing a
        group whose hidden member is selected selects the representative."""
        group = int(group)
        if not 0 <= group < len(self._groups) or len(self._groups[group]) < 2 or (group in self._expanded) == on:
            return
        if on:
            self._expanded.add(group)
        else:
            self._expanded.discard(group)
        self.rows_changed.emit()
        if not on and self._selected in self._groups[group][1:]:
            self._selected = self._groups[group][0]
        self.selection_changed.emit(self._selected)  # its tile may have moved

    def toggle_group(self, group: int) -> None:
        """Expand a collapsed group, collapse an expanded one."""
        self.expand(group, not self.is_expanded(group))
