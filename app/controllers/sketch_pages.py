"""The key-pose pages on the canvas, and showing how a block was found.

:meth:`SketchPages.show_block` puts the sketch(es) of the query that found a block on the pages
of the :class:`~sketchanim.app.models.keypose_model.KeyPoseSet` (from the block's ``query`` link,
:meth:`QueryLog.sketches_of <sketchanim.app.models.query_log.QueryLog.sketches_of>`); the pages
drawn before are kept, and :meth:`back` puts them back.
"""

from __future__ import annotations

from PyQt6.QtCore import QObject, pyqtSignal

__all__ = ["SketchPages"]


class SketchPages(QObject):
    """The pages a block's sketch is shown on, and the ones drawn before.

    Parameters
    ----------
    keyposes : KeyPoseSet
    project : ProjectController
        Where a block's query is looked up (``sketches_of_block``); its ``loading`` flag is
        set while pages are shown rather than drawn (the project is not edited by that).

    Signals
    -------
    message(str, int)
        A status line and how long to show it (ms).
    can_go_back(bool)
        Whether :meth:`back` has pages to put back.
    """

    message = pyqtSignal(str, int)
    can_go_back = pyqtSignal(bool)

    def __init__(self, keyposes, project, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.keyposes = keyposes
        self.project = project
        self.stashed: list[dict] | None = None  # the pages drawn before a block's sketch was shown
        project.replaced.connect(self.forget)

    @property
    def current(self):
        """The page drawn on (a SketchModel)."""
        return self.keyposes.current_model

    def _load(self, docs: list[dict]) -> None:
        self.project.loading = True
        try:
            self.keyposes.load_dicts(docs)
        finally:
            self.project.loading = False

    def show_block(self, i: int) -> bool:
        """Show the sketch(es) of the query that found block ``i``; False for a block placed by
        hand (or while a project is being opened: its selection is not a pick)."""
        found = None if self.project.loading else self.project.sketches_of_block(i)
        if found is None:
            return False
        q, docs = found
        if docs == self.keyposes.to_dicts(posed_only=True):
            self.message.emit(f"Block {i + 1} was found by query {q}: the sketch shown", 8000)
            return True
        stashed = self.keyposes.to_dicts() if self.stashed is None else self.stashed
        try:
            self._load(docs)
        except ValueError as exc:  # SketchModelError: a stored sketch that cannot be drawn
            self.message.emit(f"Block {i + 1}: the sketch of query {q} cannot be shown: {exc}", 10000)
            return True
        self.stashed = stashed
        self.can_go_back.emit(True)
        self.message.emit(f"Block {i + 1} was found by query {q} ({len(docs)} sketch"
                          f"{'es' if len(docs) > 1 else ''}); Edit > Back to my sketch puts yours back", 10000)
        return True

    def back(self) -> None:
        """Put back the pages drawn before a block's sketch was shown."""
        stashed, self.stashed = self.stashed, None
        self.can_go_back.emit(False)
        if stashed is not None:
            self._load(stashed)

    def forget(self) -> None:
        """Nothing to go back to (another project's content replaced the pages)."""
        self.stashed = None
        self.can_go_back.emit(False)
