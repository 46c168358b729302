"""The ranked results of the latest query and the user's selection among them (no Qt).

The window asks for a new query after every finished stroke; queries run in a worker and can
finish out of order, so each carries a *generation* number: :meth:`ResultsModel.next_generation`
is taken when a query is started and :meth:`ResultsModel.set_outcome` (or
:meth:`ResultsModel.set_results`) drops an answer whose generation is older than the newest one
shown (a stale result never replaces a newer one).

The answer is kept as the engine gave it: :attr:`ResultsModel.outcome` is the
``storage`` ``QueryOutcome`` (its ``results``, ``elapsed_ms`` and, when known, the ``query``
it answered), so the tiles, the project and the report all read the one object.

Events (psygnal)
----------------
``results_changed()``
    new results (or cleared).
``selection_changed(int)``
    the selected row (-1: none).
"""

from __future__ import annotations

from psygnal import Signal

from sketchanim.storage.library import MatchResult


class ResultsModel:
    """Results (best first) of one generation, and the selected row."""

    results_changed = Signal()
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
        """Move the selection by ``step`` rows, wrapping around."""
        if self._results:
            self.select((max(self._selected, 0) + step) % len(self._results))
