"""The window states each result's own fit and why a loose drawing's results stand where they do.

A bow drawn loosely on the starter library (``tests/test_fit_score.py``) comes back in
expected-hit order: every tile's caption and the pose panel's title show the result's fit S
(not its capped shown score), each tile's tooltip says why it stands there, the status line
says the results are ordered by agreement.
"""

from __future__ import annotations

import pytest

pytest.importorskip("pytestqt")

from _sketch_docs import loose_doc
from sketchanim.app.models.results_model import ResultsModel, ranking_reason
from sketchanim.app.results import PosePanel, ResultsPanel
from sketchanim.core.sketchquery import SketchQuery
from sketchanim.storage.library import Library


def test_tiles_and_pose_panel_state_the_fit_and_the_reason(qtbot, starter_db):
    lib = Library(starter_db, read_only=True)
    model = ResultsModel()
    panel = ResultsPanel(model, lib, n_previews=6, cols=3)
    qtbot.addWidget(panel)
    pose_panel = PosePanel(lib, size=(200, 200))
    qtbot.addWidget(pose_panel)
    try:
        panel.set_playing(False)
        outcome = lib.query(SketchQuery.from_sketches([loose_doc(lib)], top_k=10))
        assert outcome.ranking == "expected_hits"
        assert model.set_outcome(model.next_generation(), outcome)
        panel.tick(force=True)
        capped = 0
        for row, tile in zip(panel._rows, panel.tiles):
            r = model.results[row.result]
            assert tile.caption.text().startswith(f"#{row.result + 1}  fit S {r.fit:.3f}")
            assert ranking_reason(r, "expected_hits") in tile.toolTip().split("\n")
            assert tile.toolTip().count("Ranked by agreement") == 1
            capped += r.fit != r.score
        assert capped >= 1
        assert "Ordered by agreement of the close matches, not by best fit" in panel.status.text()
        r = next(r for r in model.results if r.fit != r.score)
        pose_panel.show_result(r)
        assert pose_panel.title.text().startswith(f"#{r.rank + 1}  fit S {r.fit:.3f}\n")
    finally:
        pose_panel.close_scene()
        panel.close_scene()
        lib.close()
