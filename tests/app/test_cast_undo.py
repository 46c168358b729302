"""Edit > Undo / Redo go back through the scene's edits in the order they were made (the window).

Character A walks (``02_01.amc``); B is added, given a block (``16_15.amc``), renamed Bob,
recoloured, placed 1.2 m in front of A, and A's block is trimmed. Edit > Undo takes back the
trim (A selected), the placement, the colour, the name and B's timeline edits (selecting B
first), then B itself, each status line naming what it undid; Edit > Redo makes them again.
A project saved after undoing holds the undone state when reopened, and the audit log has
one ``cast.undo`` / ``cast.redo`` entry per cast edit naming its character.
"""

from __future__ import annotations

import pytest

pytest.importorskip("pytestqt")

import test_cast_window  # (tests/app is on sys.path)
from test_cast_window import add_block, open_window, wait_idle

window = test_cast_window.window  # the main window's fixture


def state(w):
    """What the edits touch: names, colours, B's placements, A's timeline, the selected name."""
    c = w.cast_ctl
    n = len(w.cast_model)
    return (w.cast_model.names, tuple(ch.colour for ch in w.cast_model.characters),
            tuple(tuple(map(str, c.placements_dicts(i))) for i in range(n)), c.timeline_of(0),
            tuple(len(c.timeline_of(i)) for i in range(n)))


def undo(w):
    w.cast_panel.list.setFocus()  # not the canvas: Edit > Undo goes to the scene's edits
    w.act_undo.trigger()
    return w.statusBar().currentMessage()


def redo(w):
    w.cast_panel.list.setFocus()
    w.act_redo.trigger()
    return w.statusBar().currentMessage()


def test_undo_redo_cast_and_timeline_edits_in_order(qtbot, window, tmp_path, mocap_db):
    from sketchanim.storage.audit import audit_path, read_entries

    w, ctl = window, window.cast_ctl
    add_block(w, "02/02_01.amc", 0.0, 300)
    states = [state(w)]  # before each edit below
    assert ctl.add() == 1
    ctl.select(1)
    add_block(w, "16/16_15.amc", 0.5, 400)  # B's append and move: two timeline edits of B
    states.append(state(w))
    assert ctl.rename(1, "Bob")
    states.append(state(w))
    assert ctl.set_colour(1, "#00ff00")
    states.append(state(w))
    assert ctl.place_relative(0, "A", 1.2, 0.0, "toward")
    states.append(state(w))
    ctl.select(0)
    w.sequence.do("trim_end", 0, 250, label="trim block 1")
    done = state(w)
    assert done[0] == ("A", "Bob") and done[1][1] == "#00ff00" and "relative_to" in done[2][1][0]
    assert done[3].blocks[0].to_frame == 250

    # -- undo x5: the trim, the placement, the colour, the name, B's move ------------------------
    ctl.select(1)  # the trim is A's: undoing it selects A first
    said = [undo(w)]
    assert w.cast_model.current.name == "A" and state(w) == states[4]
    said.append(undo(w))
    assert state(w) == states[3] and ctl.placements_dicts(1) == []
    said.append(undo(w))
    assert state(w) == states[2] and w.cast_model.characters[1].colour == states[1][1][1]
    said.append(undo(w))
    assert state(w) == states[1] and w.cast_model.names == ("A", "B")
    said.append(undo(w))  # B's move of its block: B selected to undo it there
    assert w.cast_model.current.name == "B" and w.sequence.blocks[0].start == 0.0
    assert said == ["Undo trim block 1 on A's timeline", "Undo place Bob's block 1 relative to A",
                    f"Undo colour of Bob {states[1][1][1]} -> #00ff00", "Undo rename B -> Bob",
                    "Undo start on B's timeline"], said

    # -- saved now, reopened: the undone state ------------------------------------------------------
    path = w.save_project(tmp_path / "undone.sketchanim")
    wait_idle(qtbot, w)
    w2 = open_window(qtbot, mocap_db, tmp_path)
    try:
        w2.open_project(path)
        assert w2.cast_model.names == ("A", "B")
        assert w2.cast_model.characters[1].colour == states[1][1][1]
        assert w2.cast_ctl.timeline_of(0).blocks == states[0][3].blocks
        assert w2.cast_ctl.placements_dicts(1) == [] and w2.cast_ctl.timeline_of(1).blocks[0].start == 0.0
    finally:
        wait_idle(qtbot, w2)
        w2.close()

    # -- B's append, then B itself --------------------------------------------------------------
    assert undo(w) == "Undo add 16_15.amc on B's timeline"
    assert undo(w) == "Undo add B" and w.cast_model.names == ("A",) and state(w) == states[0]
    assert not w.cast_panel.undo_remove_button.isEnabled()  # an undone add is not a removal to put back
    assert not ctl.can_undo or ctl.history.done[-1].action == "timeline"

    # -- redo all of it ---------------------------------------------------------------------------
    assert redo(w) == "Redo add B" and w.cast_model.names == ("A", "B")
    assert redo(w).startswith("Redo add 16_15.amc") and redo(w) == "Redo start on B's timeline"
    assert state(w) == states[1]
    assert redo(w) == "Redo rename B -> Bob" and state(w) == states[2]
    assert redo(w).startswith("Redo colour of Bob") and state(w) == states[3]
    assert redo(w) == "Redo place Bob's block 1 relative to A" and state(w) == states[4]
    assert redo(w) == "Redo trim block 1 on A's timeline" and state(w) == done
    assert not ctl.can_redo and not ctl.redo() and w.statusBar().currentMessage() == "nothing to redo"
    redo(w)  # nothing of the scene's to redo: the window's own (the sketch's, empty)
    assert state(w) == done

    # -- a new edit after an undo: nothing left to redo ---------------------------------------------
    assert undo(w) == "Undo trim block 1 on A's timeline"
    assert ctl.set_hidden(1, True) is None and ctl.can_undo and not ctl.can_redo
    assert undo(w) == "Undo hide Bob" and not w.cast_model.characters[1].hidden

    # -- the audit log: every cast undo / redo names its character -----------------------------
    w.save_project(path)
    entries = read_entries(audit_path(path))
    cast = [(e["action"], e["params"]["edit"], e["params"]["character"]) for e in entries
            if e["action"] in ("cast.undo", "cast.redo")]
    assert cast == [("cast.undo", "scene.place_relative", "Bob"), ("cast.undo", "cast.colour", "Bob"),
                    ("cast.undo", "cast.rename", "B"), ("cast.undo", "cast.add", "B"),
                    ("cast.redo", "cast.add", "B"), ("cast.redo", "cast.rename", "Bob"),
                    ("cast.redo", "cast.colour", "Bob"), ("cast.redo", "scene.place_relative", "Bob"),
                    ("cast.undo", "cast.hidden", "Bob")], cast
    timeline = [e for e in entries if e["action"] in ("timeline.undo", "timeline.redo")]
    assert [e["params"]["character"] for e in timeline] == ["A", "B", "B", "B", "B", "A", "A"]


def test_undo_remove_button_and_edit_undo_share_the_removal(qtbot, window):
    w, ctl = window, window.cast_ctl
    add_block(w, "02/02_01.amc", 0.0, 300)
    assert ctl.add("B") == 1 and ctl.remove(1) and w.cast_model.names == ("A",)
    assert w.cast_panel.undo_remove_button.isEnabled()
    w.cast_panel.undo_remove_button.click()  # the latest edit: undone through the history
    assert w.cast_model.names == ("A", "B") and w.statusBar().currentMessage() == "Undo remove B"
    assert not w.cast_panel.undo_remove_button.isEnabled()
    assert redo(w) == "Redo remove B" and w.cast_model.names == ("A",)
    assert w.cast_panel.undo_remove_button.isEnabled()
    assert undo(w) == "Undo remove B" and w.cast_model.names == ("A", "B")
