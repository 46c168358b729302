"""Renaming and removing characters keeps the project saveable and nothing moves (the window).

Character A walks (``02_01.amc``); B (``16_15.amc``) is placed 1.2 m in front of A facing it and
a measurement follows A's right hand to B's head. Renaming A (whichever character is selected)
renames it in B's placement and in the measurement: Save works, the saved file names the new
name, and reopening composes B exactly where it stood. Removing A drops the measurement (the
message says so), turns B's placement into an absolute one where B stood, Save works and B does
not move on reopen; *Undo remove* puts A back with its timeline, the measurement and B's
placement relative to A.

The results panel does not repeat in its status line that the top result's depth-flipped
alternative is not in the library (true of most queries); the first tile's tooltip says it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("pytestqt")

import test_cast_window  # (tests/app is on sys.path)
from test_cast_window import add_block, open_window, wait_idle
from test_results_groups import cyclic_outcome, jacks, panel  # noqa: F401  (the results panel's fixtures)

window = test_cast_window.window  # the main window's fixture


def two(w):
    """A and B (selected), B block 0 placed 1.2 m in front of A; one measurement."""
    from sketchanim.core.cast import MeasurementSpec

    add_block(w, "02/02_01.amc", 0.0, 300)
    assert w.cast_ctl.add() == 1
    w.cast_ctl.select(1)
    add_block(w, "16/16_15.amc", 0.5, 400)
    assert w.cast_ctl.place_relative(0, "A", 1.2, 0.0, "toward")
    spec = MeasurementSpec("A", "r_hand", "B", "head", 0.15)
    w.interaction_panel.model.add(spec)
    assert w.cast_ctl.specs == (spec,)
    return spec


def positions(w, name):
    return w.cast_ctl.scene_cast().member(name).composed.positions.copy()


def reopened(qtbot, mocap_db, tmp_path, path):
    w2 = open_window(qtbot, mocap_db, tmp_path)
    w2.open_project(path)
    return w2


def assert_reopens(qtbot, mocap_db, tmp_path, path, names, b_before, atol):
    """The saved project ``path`` opens in a new window with the characters ``names`` and B's
    composed positions ``b_before`` (within ``atol`` metres)."""
    w2 = reopened(qtbot, mocap_db, tmp_path, path)
    try:
        assert w2.cast_model.names == names
        np.testing.assert_allclose(positions(w2, "B"), b_before, atol=atol)
    finally:
        wait_idle(qtbot, w2)
        w2.close()


@pytest.mark.parametrize("selected", [0, 1])
def test_rename_anchor_then_save_and_reopen(qtbot, window, tmp_path, mocap_db, selected):
    w = window
    spec = two(w)
    b_before = positions(w, "B")
    w.cast_ctl.select(selected)
    assert w.cast_ctl.rename(0, "Zed") and w.cast_model.names == ("Zed", "B")
    assert w.cast_ctl.specs == (spec.__class__("Zed", "r_hand", "B", "head", 0.15),)
    assert w.interaction_panel.specs() == w.cast_ctl.specs  # the panel follows (a later pick keeps it)
    np.testing.assert_allclose(positions(w, "B"), b_before, atol=1e-9)
    path = w.save_project(tmp_path / "renamed.sketchanim")
    doc = json.loads(path.read_text())
    assert doc["characters"][1]["settings"]["scene"]["placements"] == [
        {"block": 0, "relative_to": {"character": "Zed", "distance_m": 1.2, "bearing_deg": 0.0, "facing": "toward"}}]
    assert doc["settings"]["interactions"] == [{"a": "Zed", "joint_a": "r_hand", "b": "B", "joint_b": "head",
                                                "threshold_m": 0.15}]
    # swapping characters after the rename keeps the new name (B's state is put back from its store)
    w.cast_ctl.select(1 - selected)
    w.cast_ctl.select(selected)
    doc2 = json.loads(w.save_project(tmp_path / "renamed2.sketchanim").read_text())
    assert doc2["characters"][1]["settings"]["scene"] == doc["characters"][1]["settings"]["scene"]
    assert doc2["settings"]["interactions"] == doc["settings"]["interactions"]
    assert doc2["sequence"] == doc["sequence"]
    wait_idle(qtbot, w)
    assert_reopens(qtbot, mocap_db, tmp_path, path, ("Zed", "B"), b_before, atol=1e-9)


@pytest.mark.parametrize("selected", [0, 1, 2])  # A (removed), B (placed relative to A), C (neither)
def test_remove_measured_anchor_then_save_reopen_and_undo(qtbot, window, tmp_path, mocap_db, selected):
    w = window
    spec = two(w)
    assert w.cast_ctl.add() == 2  # C: the scene stays in the characters form after A goes
    b_before, a_timeline = positions(w, "B"), w.cast_ctl.timeline_of(0)
    w.cast_ctl.select(selected)
    assert not w.cast_ctl.can_undo_remove and not w.cast_panel.undo_remove_button.isEnabled()
    assert w.cast_ctl.remove(0)
    me = "C" if selected == 2 else "B"
    assert w.cast_model.names == ("B", "C") and w.cast_model.current.name == me
    said = w.cast_panel.info.text()
    assert "Removed A" in said and "1 measurement naming it dropped" in said and spec.title in said
    assert "B block 1 kept where it stood" in said
    assert w.cast_ctl.specs is None  # the only stated measurement named A: the defaults (B - C)
    np.testing.assert_allclose(positions(w, "B"), b_before, atol=1e-9)  # B does not jump
    path = w.save_project(tmp_path / "removed.sketchanim")
    doc = json.loads(path.read_text())
    assert [c["name"] for c in doc["characters"]] == ["B", "C"]
    assert "interactions" not in doc["settings"]
    (p,) = doc["characters"][0]["settings"]["scene"]["placements"]
    assert "relative_to" not in p and p["block"] == 0
    assert np.hypot(p["position"][0] - b_before[0, 0, 0], p["position"][1] - b_before[0, 0, 2]) < 0.5
    wait_idle(qtbot, w)
    assert_reopens(qtbot, mocap_db, tmp_path, path, ("B", "C"), b_before, atol=1e-6)

    # -- undo the removal: A back first, with its timeline, the measurement and B relative to A --
    assert w.cast_ctl.can_undo_remove and w.cast_panel.undo_remove_button.isEnabled()
    w.cast_panel.undo_remove_button.click()
    assert w.cast_model.names == ("A", "B", "C") and w.cast_model.current.name == me
    assert w.cast_ctl.timeline_of(0) == a_timeline and w.cast_ctl.specs == (spec,)
    assert not w.cast_ctl.can_undo_remove
    np.testing.assert_allclose(positions(w, "B"), b_before, atol=1e-9)
    doc = json.loads(w.save_project(tmp_path / "undone.sketchanim").read_text())
    assert [c["name"] for c in doc["characters"]] == ["A", "B", "C"]
    assert doc["characters"][1]["settings"]["scene"]["placements"] == [
        {"block": 0, "relative_to": {"character": "A", "distance_m": 1.2, "bearing_deg": 0.0, "facing": "toward"}}]
    assert doc["settings"]["interactions"] == [spec.to_dict()]
    assert len(doc["sequence"]["characters"][0]["blocks"]) == 1


def test_undo_remove_refused_when_its_name_is_taken(qtbot, window):
    w = window
    two(w)
    assert w.cast_ctl.remove(0) and w.cast_model.names == ("B",)
    assert w.cast_ctl.add("A") == 1
    assert not w.cast_ctl.undo_remove() and "another character is named 'A'" in w.cast_panel.info.text()
    assert w.cast_ctl.rename(1, "A2") and w.cast_ctl.undo_remove()
    assert w.cast_model.names == ("A", "B", "A2")


def test_the_missing_depth_flip_is_said_on_the_first_tile_only(qtbot, panel, jacks):  # noqa: F811
    """Most queries have no depth-flipped alternative in the library: the status line does not
    say so each time; the first tile's tooltip does, for whoever asks."""
    from sketchanim.core.distinct import FLIP_MISSING

    _, fps, stature = jacks
    m = panel.model
    m.set_outcome(m.next_generation(), cyclic_outcome(fps, stature, top_el=45.0))
    assert m.outcome.note == FLIP_MISSING
    assert panel.status.text().startswith(f"{len(m)} results") and "depth-flipped" not in panel.status.text()
    assert panel.tiles[0].toolTip().endswith(f"\nThe {FLIP_MISSING}.")
    assert not any("depth-flipped" in t.toolTip() for t in panel.tiles[1:])
    m.set_outcome(m.next_generation(), cyclic_outcome(fps, stature, top_el=0.0))  # nothing to say
    assert "depth-flipped" not in panel.tiles[0].toolTip() + panel.status.text()


def _count_calls(monkeypatch, obj, name, counts):
    real = getattr(obj, name)

    def counted(*a, **k):
        counts[name] = counts.get(name, 0) + 1
        return real(*a, **k)

    monkeypatch.setattr(obj, name, counted)


def test_editing_one_character_redraws_nothing_of_the_cast(qtbot, window, monkeypatch):
    """Every composition of the selected character reaches the cast controller (on the UI
    thread, during an import or a library reload too): with one character it gives the views
    nothing new, so it draws nothing; with two, an edit of B gives the views B's new state
    once, does not redraw A, and the interactions are measured once per new composition."""
    from sketchanim.app.controllers import cast_controller as cc

    w = window
    counts: dict[str, int] = {}
    setters = ((w.animation, "set_others"), (w.animation, "set_selected_character"),
               (w.timeline_view, "set_cast_tracks"), (w.timeline_view, "set_contacts"),
               (w.interaction_panel, "set_cast"))
    for obj, name in setters:
        _count_calls(monkeypatch, obj, name, counts)
    _count_calls(monkeypatch, cc, "measure", counts)
    c = add_block(w, "02/02_01.amc", 0.0, 300)
    w.sequence.do("move", 0, 0.25, label="start")
    w.sequence.append(c.id, c.source, 0, 99, c.fps, 50, n_source_frames=c.n_frames)
    w.sequence.undo()
    for _ in range(5):
        w.cast_ctl.recompose()
    assert w.animation.composed is not None and len(w.sequence) == 1
    assert counts == {}, counts  # one character: nothing to give the cast's views
    assert w.cast_ctl.scene_cast().names == ("A",) and w.cast_ctl.scene_cast() is w.cast_ctl.scene_cast()

    assert w.cast_ctl.add() == 1
    w.cast_ctl.select(1)
    add_block(w, "16/16_15.amc", 0.5, 400)
    assert w.cast_ctl.place_relative(0, "A", 1.2, 0.0, "toward")
    counts.clear()
    w.sequence.do("trim_end", 0, 350, label="trim B")
    assert w.cast_ctl.scene_cast().member("B").composed.n_frames == 351
    assert counts.get("set_others", 0) == 0, counts  # A did not change: not redrawn
    assert counts.get("set_cast") == 1 and counts.get("measure") == 1, counts
    counts.clear()
    for _ in range(5):
        w.cast_ctl.recompose()
        w.cast_ctl.interactions()
    assert counts == {}, counts  # nothing changed: nothing drawn, nothing measured again
