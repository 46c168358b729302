"""Several key poses of one query, each sketched on its own page at its own time (no Qt).

A multi-pose query (the paper's eq. 6) asks for the windows of a clip that hold pose 1 and,
``dt`` seconds later, pose 2 (and so on). :class:`KeyPoseSet` holds one
:class:`~sketchanim.app.models.sketch_model.SketchModel` per key pose (a *page* of the canvas)
and the time of each: page 0 is at 0.0 s, every later page strictly after the one before (only
the differences matter to the query). The page objects live as long as the set does; page 0
is never replaced (clearing the set clears it), so whatever listens to it keeps listening.

Times are view state of the set, not of the pages' undo stacks: dragging a marker on the time
strip does not fill a page's undo history. They are written into the documents by
:meth:`KeyPoseSet.to_dicts` (each ``sketchanim.sketch/1`` dict gets its ``"time"``).

Events (psygnal)
----------------
``changed()``
    a page's strokes or curves changed, a time changed, a page was added or removed.
``current_changed(int)``
    another page became the one drawn on (its index).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from psygnal import Signal

from sketchanim.app.models.sketch_model import SketchModel, SketchModelError
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.storage.projectchecks import MAX_QUERY_SKETCHES

#: The smallest gap between two key poses, seconds (two poses at one instant are one pose).
MIN_GAP_S = 0.1
#: Most key poses in one query (a project's query names at most this many sketches).
MAX_POSES = MAX_QUERY_SKETCHES
#: Where :meth:`KeyPoseSet.add_pose` puts a new page after the last one, seconds.
DEFAULT_STEP_S = 1.5


class KeyPoseSet:
    """The key poses of a query: one sketch page each, at increasing times.

    Parameters
    ----------
    first : SketchModel, optional
        Page 0 (the anchor pose); a new empty model when omitted. New pages get its canvas
        size, tap tolerance and pick radius.
    """

    changed = Signal()
    current_changed = Signal(int)

    def __init__(self, first: SketchModel | None = None) -> None:
        self._pages: list[SketchModel] = []
        self._times: list[float] = []
        self._current = 0
        self._attach(first if first is not None else SketchModel(), 0.0)

    # -- state ------------------------------------------------------------------------------------

    @property
    def pages(self) -> tuple[SketchModel, ...]:
        """The pages in time order (page 0 is the anchor)."""
        return tuple(self._pages)

    @property
    def times(self) -> tuple[float, ...]:
        """Seconds of each page: ``times[0] == 0.0``, strictly increasing."""
        return tuple(self._times)

    @property
    def current(self) -> int:
        """Index of the page drawn on."""
        return self._current

    @property
    def current_model(self) -> SketchModel:
        return self._pages[self._current]

    def __len__(self) -> int:
        return len(self._pages)

    def posed(self) -> list[int]:
        """Indices of the pages whose body strokes give a pose (the ones a query uses)."""
        return [i for i, p in enumerate(self._pages) if p.pose]

    # -- actions ----------------------------------------------------------------------------------

    def add_pose(self, after_s: float = DEFAULT_STEP_S) -> int:
        """Add an empty page ``after_s`` seconds after the last one; it becomes current.

        Returns its index, or -1 (nothing added) when the set already holds
        :data:`MAX_POSES` pages: a saved query names at most that many sketches.
        ``after_s`` below :data:`MIN_GAP_S` (or not finite) is raised to it.
        """
        if len(self._pages) >= MAX_POSES:
            return -1
        step = float(after_s) if math.isfinite(float(after_s)) else DEFAULT_STEP_S
        first = self._pages[0]
        page = SketchModel(first.canvas_size, tap_tolerance=first.tap_tolerance, pick_radius=first.pick_radius)
        self._attach(page, self._times[-1] + max(step, MIN_GAP_S))
        self.changed.emit()
        self.select(len(self._pages) - 1)
        return len(self._pages) - 1

    def remove_pose(self, i: int) -> None:
        """Remove page ``i`` (later pages keep their times); page 0 is cleared instead (undoable
        in its model), since a query always has an anchor page."""
        i = self._check(i)
        if i == 0:
            self._pages[0].clear()
            return
        page = self._pages.pop(i)
        del self._times[i]
        page.changed.disconnect(self._page_changed)
        was = self._current
        # the page drawn on stays current (its index shifts); a removed current page hands over
        # to the one before it
        self._current = was - 1 if was >= i else was
        self.changed.emit()
        if was >= i:
            self.current_changed.emit(self._current)

    def set_time(self, i: int, t: float) -> None:
        """Move page ``i`` to ``t`` seconds (the time strip's drag).

        The order is kept: ``t`` is clamped to at least :data:`MIN_GAP_S` after the previous
        page and before the next one. Page 0 stays at 0.0 (a call for it changes nothing).
        """
        i = self._check(i)
        if i == 0:
            return
        t = float(t)
        if not math.isfinite(t):
            return
        lo = self._times[i - 1] + MIN_GAP_S
        hi = self._times[i + 1] - MIN_GAP_S if i + 1 < len(self._times) else math.inf
        t = round(min(max(t, lo), hi), 6)  # microseconds: the JSON keeps what the strip shows
        if t != self._times[i]:
            self._times[i] = t
            self.changed.emit()

    def select(self, i: int) -> None:
        """Make page ``i`` the one drawn on."""
        i = self._check(i)
        if i != self._current:
            self._current = i
            self.current_changed.emit(i)

    def clear(self) -> None:
        """Back to one empty page (page 0 is cleared, undoable in its model; the others go)."""
        for page in self._pages[1:]:
            page.changed.disconnect(self._page_changed)
        extra = len(self._pages) > 1
        del self._pages[1:], self._times[1:]
        was = self._current
        self._current = 0
        with self.changed.blocked():  # one event for the whole clear
            self._pages[0].clear()
        self.changed.emit()
        if was != 0 or extra:
            self.current_changed.emit(0)

    # -- query and documents ------------------------------------------------------------------------

    def to_dicts(self, posed_only: bool = False) -> list[dict[str, Any]]:
        """The pages as ``sketchanim.sketch/1`` dicts, each with its ``"time"`` (seconds) and
        every curve's effective joint (``SketchModel.to_dict(resolve_joints=True)``).

        ``posed_only`` leaves out the pages without a pose (what a query is built from).
        """
        out = []
        for i, page in enumerate(self._pages):
            if posed_only and not page.pose:
                continue
            d = page.to_dict(resolve_joints=True)
            d["time"] = self._times[i]
            out.append(d)
        return out

    def query(self, top_k: int = 10, clip_ids=None) -> SketchQuery | None:
        """The query of the pages that have a pose, or ``None`` while none has one.

        Built by ``SketchQuery.from_sketches(self.to_dicts(posed_only=True), top_k, clip_ids)``;
        its ``SketchQueryError`` (a ``ValueError`` naming the sketch) is not caught.
        """
        docs = self.to_dicts(posed_only=True)
        if not docs:
            return None
        return SketchQuery.from_sketches(docs, top_k, clip_ids)

    def load_dicts(self, docs: Sequence[Mapping[str, Any]]) -> None:
        """Replace the pages with ``sketchanim.sketch/1`` dicts (a project's last sketches).

        Times come from each document's ``"time"`` relative to the first; a document without
        one goes :data:`DEFAULT_STEP_S` after the one before. Every document is checked before
        anything changes: a bad one raises :class:`SketchModelError` naming it
        (``"sketch i: ..."``). Page 0 loads the first (undoable in its model); an empty list
        clears the set. Page 0 becomes current.
        """
        docs = list(docs)
        if not docs:
            self.clear()
            return
        first = self._pages[0]
        models, times = [], []
        for i, doc in enumerate(docs):
            try:
                models.append(SketchModel.from_dict(doc, tap_tolerance=first.tap_tolerance,
                                                    pick_radius=first.pick_radius))
            except SketchModelError as exc:
                raise SketchModelError(f"sketch {i}: {exc}") from None
            times.append(self._doc_time(i, doc, times))
        for page in self._pages[1:]:
            page.changed.disconnect(self._page_changed)
        del self._pages[1:], self._times[1:]
        with self.changed.blocked():
            first.load_dict(docs[0])
        for model, t in zip(models[1:], times[1:]):
            self._attach(model, t - times[0])
        self._current = -1  # so that the listeners hear of page 0 even when it was current
        self.changed.emit()
        self.select(0)

    # -- internals --------------------------------------------------------------------------------

    @staticmethod
    def _doc_time(i: int, doc: Mapping[str, Any], before: list[float]) -> float:
        raw = doc.get("time")
        if raw is None:
            return before[-1] + DEFAULT_STEP_S if before else 0.0
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise SketchModelError(f"sketch {i}: time must be a number of seconds, got {raw!r}")
        if before and raw < before[-1] + MIN_GAP_S - 1e-9:
            raise SketchModelError(
                f"sketch {i}: time {raw:g} s must be at least {MIN_GAP_S:g} s after sketch {i - 1}'s"
                f" ({before[-1]:g} s)"
            )
        return float(raw)

    def _attach(self, page: SketchModel, t: float) -> None:
        self._pages.append(page)
        self._times.append(round(float(t), 6))
        page.changed.connect(self._page_changed)

    def _page_changed(self) -> None:
        self.changed.emit()

    def _check(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < len(self._pages):
            raise SketchModelError(f"no key pose {i!r}: the set has {len(self._pages)} (0..{len(self._pages) - 1})")
        return i
