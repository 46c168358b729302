"""Two characters in the window, on the session library of real CMU takes (tests/app/conftest.py).

Character A walks (``02_01.amc``); character B (``16_15.amc``) is added, renamed, recoloured,
hidden and made solo, placed 1.2 m in front of A facing A; switching between them keeps each
one's sketch pages, timeline and undo history; the project saves both and opens them again
with the same timelines; audit entries and edit records name the character. A screenshot of
the window with two characters goes to tests/screenshots/window_two_characters.png (and one
with the Interactions tab raised beside it). The two-people scene of tests/_two_people.py built
in the window exports the same .glb and per-character .bvh bytes as ``sketchanim export`` of
the saved project.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QSettings  # noqa: E402

from _pen import draw_stroke, stylus_device  # noqa: E402  (tests/app is on sys.path)
from _window import show_window  # noqa: E402

_n = itertools.count()


def open_window(qtbot, mocap_db, tmp_path):
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    settings = QSettings(str(tmp_path / f"settings{next(_n)}.ini"), QSettings.Format.IniFormat)
    return show_window(qtbot, MainWindow(Library(mocap_db), settings=settings), synthetic_clock=True)


def wait_idle(qtbot, w) -> None:
    """No query thread running (a QThread destroyed while it runs aborts the process)."""
    qtbot.waitUntil(lambda: not w.runner.busy, timeout=60000)


@pytest.fixture
def window(qtbot, mocap_db, data_dir, tmp_path):
    w = open_window(qtbot, mocap_db, tmp_path)
    yield w
    wait_idle(qtbot, w)
    w.close()


def clip(w, name: str):
    return next(c for c in w.library.clips() if c.source.replace("\\", "/").endswith(name))


def add_block(w, name: str, start_s: float, n: int):
    c = clip(w, name)
    w.sequence.append(c.id, c.source, 0, n - 1, c.fps, n // 2, n_source_frames=c.n_frames)
    if start_s:
        w.sequence.do("move", len(w.sequence) - 1, start_s, label="start")
    return c


def stroke_points(x0: float, y0: float, x1: float, y1: float, n: int = 12) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    return np.stack([x0 + (x1 - x0) * t, y0 + (y1 - y0) * t, 0.008 * np.arange(n), np.full(n, 0.6)], axis=1)


def test_two_characters_swap_place_save_reopen_undo_audit(qtbot, window, tmp_path, screenshots, mocap_db):
    from sketchanim.core.cast import MeasurementSpec, relative_pose, root_pose
    from sketchanim.storage.audit import audit_path, read_entries

    w = window
    pen = stylus_device()
    # -- A: a walk and one stroke drawn with the pen -----------------------------------------
    add_block(w, "02/02_01.amc", 0.0, 300)
    draw_stroke(w.canvas, pen, stroke_points(300, 120, 300, 400))
    wait_idle(qtbot, w)
    a_pages = w.keyposes.to_dicts()
    a_timeline = w.sequence.timeline
    assert len(a_pages[0]["strokes"]) == 1 and len(a_timeline) == 1
    assert w.cast_model.names == ("A",) and w.cast_ctl.character() is None

    # -- B added, renamed (a taken or empty name refused), recoloured --------------------------
    assert w.cast_ctl.add() == 1 and w.cast_model.names == ("A", "B")
    assert w.cast_panel.list.count() == 2
    assert not w.cast_ctl.rename(1, "A") and "already a character named 'A'" in w.cast_panel.info.text()
    assert not w.cast_ctl.rename(1, "  ") and w.cast_model.names == ("A", "B")
    assert w.cast_ctl.rename(1, "Bystander") and w.cast_panel.list.item(1).text() == "Bystander"
    assert w.cast_ctl.set_colour(1, "#1F77B4") and w.cast_model.characters[1].colour == "#1f77b4"
    assert not w.cast_ctl.set_colour(1, "blue")

    # -- select B (by its row): empty canvas and timeline, then its own block and stroke -------
    w.cast_panel.list.setCurrentRow(1)
    assert w.cast_model.selected == 1 and w.cast_ctl.character() == "Bystander"
    assert len(w.sequence) == 0 and not w.keyposes.to_dicts()[0]["strokes"]
    assert len(w.results_model) == 0
    add_block(w, "16/16_15.amc", 0.5, 400)
    draw_stroke(w.canvas, pen, stroke_points(500, 100, 520, 420))
    draw_stroke(w.canvas, pen, stroke_points(420, 200, 600, 210))
    wait_idle(qtbot, w)
    b_timeline = w.sequence.timeline
    assert len(w.keyposes.to_dicts()[0]["strokes"]) == 2

    # -- B placed 1.2 m in front of A, facing A -----------------------------------------------
    assert not w.cast_ctl.place_relative(0, "Bystander", 1.2)  # not relative to itself
    assert not w.cast_ctl.place_relative(3, "A", 1.2)  # no such block
    assert w.cast_ctl.place_relative(0, "A", 1.2, 0.0, "toward")
    cast = w.cast_ctl.scene_cast()
    assert cast.names == ("A", "Bystander") and cast.start_s == 0.0
    b = cast.member("Bystander")
    assert b.start_s == pytest.approx(0.5) and b.colour == "#1f77b4"
    (x, z), facing = relative_pose(root_pose(cast, "A", 0.5), 1.2, 0.0, "toward")
    bx, bz, bh = root_pose(cast, "Bystander", 0.5)
    assert (bx, bz) == pytest.approx((x, z), abs=1e-6) and bh == pytest.approx(facing, abs=1e-3)
    assert np.hypot(*(np.array([bx, bz]) - root_pose(cast, "A", 0.5)[:2])) == pytest.approx(1.2, abs=1e-6)
    inter = w.cast_ctl.interactions()
    assert len(inter) == 1 and inter[0].spec.a == "A" and inter[0].spec.b == "Bystander"
    assert np.nanmin(inter[0].distance) < 0.5  # they walk toward each other and meet

    # -- back to A: its own pages and timeline; B's kept ---------------------------------------
    w.cast_ctl.select(0)
    assert w.keyposes.to_dicts() == a_pages and w.sequence.timeline == a_timeline
    assert w.cast_ctl.timeline_of(1) == b_timeline
    w.cast_ctl.select(1)
    assert w.sequence.timeline == b_timeline and len(w.keyposes.to_dicts()[0]["strokes"]) == 2

    # -- hide and solo ---------------------------------------------------------------------------
    w.cast_ctl.set_hidden(1, True)
    assert w.cast_ctl.scene_cast().names == ("A",)
    w.cast_ctl.set_solo(1)
    assert w.cast_ctl.scene_cast().names == ("Bystander",)
    w.cast_ctl.set_solo(None)
    w.cast_ctl.set_hidden(1, False)
    assert w.cast_ctl.scene_cast().names == ("A", "Bystander")

    # -- undo in B does not touch A --------------------------------------------------------------
    w.sequence.do("trim_end", 0, 350, label="trim B")
    assert w.sequence.blocks[0].to_frame == 350
    w.sequence.undo()
    assert w.sequence.timeline == b_timeline and w.cast_ctl.timeline_of(0) == a_timeline

    # -- a measurement picked in the Interactions panel is the scene's --------------------------
    spec = MeasurementSpec("A", "r_hand", "Bystander", "head", 0.15)
    w.interaction_panel.model.add(spec)
    assert w.cast_ctl.measurement_specs() == (spec,) and w.dirty
    assert [i.spec for i in w.cast_ctl.interactions()] == [spec]

    w.interaction_panel.measurements.setCurrentRow(0)
    w.cast_ctl.select(0)  # A on the canvas, B beside it in the 3D view
    w.animation.seek(70)
    qtbot.wait(50)
    w.grab().save(str(screenshots / "window_two_characters.png"))
    w.docks["interactions"].raise_()
    qtbot.wait(50)
    w.grab().save(str(screenshots / "window_two_characters_interactions.png"))
    w.docks["animation"].raise_()
    w.cast_ctl.select(1)

    # -- save, reopen: two characters, same timelines, pages and placements ----------------------
    path = w.save_project(tmp_path / "two.sketchanim")
    doc = json.loads(path.read_text())
    assert [c["name"] for c in doc["characters"]] == ["A", "Bystander"]
    assert [c["name"] for c in doc["sequence"]["characters"]] == ["A", "Bystander"]
    assert doc["sketches"] == [] and doc["edits"] == []
    b_doc = doc["characters"][1]
    assert b_doc["colour"] == "#1f77b4"
    assert {"block": 0, "relative_to": {"character": "A", "distance_m": 1.2, "bearing_deg": 0.0,
                                         "facing": "toward"}} in b_doc["settings"]["scene"]["placements"]
    assert all(e.get("character") == "Bystander" for e in b_doc["edits"])
    assert all(e.get("character") == "A" for e in doc["characters"][0]["edits"])
    assert doc["settings"]["interactions"] == [spec.to_dict()]
    entries = read_entries(audit_path(path))
    named = [e for e in entries if e["action"] in ("timeline.append", "timeline.trim_end", "timeline.undo",
                                                   "scene.place_relative")]
    assert [(e["action"], e["params"].get("character")) for e in named] == [
        ("timeline.append", None), ("timeline.append", "Bystander"), ("scene.place_relative", "Bystander"),
        ("timeline.trim_end", "Bystander"), ("timeline.undo", "Bystander")]
    wait_idle(qtbot, w)
    w.close()

    w2 = open_window(qtbot, mocap_db, tmp_path)
    try:
        w2.open_project(path)
        assert w2.cast_model.names == ("A", "Bystander") and w2.cast_model.selected == 0
        assert w2.cast_model.characters[1].colour == "#1f77b4"
        assert w2.sequence.timeline == a_timeline and w2.keyposes.to_dicts() == a_pages
        assert w2.cast_ctl.timeline_of(1) == b_timeline
        assert not w2.dirty
        assert w2.cast_ctl.specs == (spec,) and w2.interaction_panel.specs() == (spec,)
        cast2 = w2.cast_ctl.scene_cast()
        assert cast2.names == ("A", "Bystander")
        np.testing.assert_allclose(cast2.member("Bystander").composed.positions, b.composed.positions, atol=1e-9)
        w2.cast_ctl.select(1)
        assert w2.sequence.timeline == b_timeline and w2.sequence.can_redo  # its own history, replayed
        w2.sequence.redo()
        assert w2.sequence.blocks[0].to_frame == 350 and w2.cast_ctl.timeline_of(0) == a_timeline
    finally:
        wait_idle(qtbot, w2)
        w2.close()


def test_two_people_built_in_the_window_export_like_the_cli(qtbot, data_dir, tmp_path, capsys):
    """The two-people scene of tests/_two_people.py built in the window (B placed relative to A):
    its .glb and per-character .bvh written through the window's export path are the bytes
    ``sketchanim export`` writes from the saved project; the window's composition of B is the
    CLI's; the interactions see the approach and a contact."""
    import time

    from _two_people import B_START_S, BLOCKS, DISTANCE_M, two_people_clip_ids, two_people_db
    from sketchanim.app.main_window import MainWindow
    from sketchanim.cli import main
    from sketchanim.storage.cast import compose_cast_file
    from sketchanim.storage.db import Database
    from sketchanim.storage.library import Library

    db_path = two_people_db(tmp_path / "two.sqlite")
    ids = two_people_clip_ids(db_path)
    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)
    w = show_window(qtbot, MainWindow(Library(db_path), settings=settings))
    try:
        lib = w.library
        (na, fa, a0, a1), (nb, fb, b0, b1) = BLOCKS
        ca, cb = lib.clip(ids[fa]), lib.clip(ids[fb])
        w.sequence.append(ca.id, ca.source, a0, a1, ca.fps, a0, n_source_frames=ca.n_frames)
        assert w.cast_ctl.add() == 1 and w.cast_model.names == (na, nb)
        t0 = time.perf_counter()
        w.cast_ctl.select(1)
        select_ms = (time.perf_counter() - t0) * 1000
        w.sequence.append(cb.id, cb.source, b0, b1, cb.fps, b0, n_source_frames=cb.n_frames)
        w.sequence.do("move", 0, B_START_S, label="start")
        assert w.cast_ctl.place_relative(0, na, DISTANCE_M, 0.0, "toward")
        t0 = time.perf_counter()
        w.cast_ctl.select(0)
        w.cast_ctl.select(1)
        swap_ms = (time.perf_counter() - t0) * 1000 / 2
        import sys
        sys.__stderr__.write(f"select {select_ms:.0f} ms, swap with B placed relative {swap_ms:.0f} ms\n")
        cast = w.cast_ctl.full_cast()
        assert cast.names == (na, nb)
        project = w.save_project(tmp_path / "two.sketchanim")
        out = tmp_path / "window"
        out.mkdir()
        w.export_animation(out / "scene.glb")
        w.export_animation(out / "A.bvh", character="A")
        w.export_animation(out / "B.bvh")  # the selected character
        with pytest.raises(Exception, match="no character named 'C'"):
            w.export_animation(out / "C.bvh", character="C")
        # the window's composition is the CLI's
        with Database.open(db_path, read_only=True) as db:
            cli_cast, _specs = compose_cast_file(project, db)
        for name in (na, nb):
            np.testing.assert_allclose(cast.member(name).composed.positions,
                                       cli_cast.member(name).composed.positions, atol=1e-9, err_msg=name)
            assert cast.member(name).start_s == cli_cast.member(name).start_s
        inter = w.cast_ctl.interactions()
        assert len(inter) == 1 and inter[0].contacts, "A and B walk through each other: a contact"
        assert inter[0].closing_speed[np.isfinite(inter[0].closing_speed)].max() > 1.0  # approaching
    finally:
        qtbot.waitUntil(lambda: not w.runner.busy, timeout=60000)
        w.close()
    cli = tmp_path / "cli"
    cli.mkdir()
    for name, extra in (("scene.glb", []), ("A.bvh", ["--character", "A"]), ("B.bvh", ["--character", "B"])):
        rc = main(["export", str(project), "--db", str(db_path), "--out", str(cli / name), *extra])
        err = capsys.readouterr().err
        assert rc == 0 and "Traceback" not in err, err
        assert (cli / name).read_bytes() == (out / name).read_bytes(), name
    rc = main(["export", str(project), "--db", str(db_path), "--out", str(cli / "both.bvh")])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err and "A" in err and "B" in err


def test_remove_rename_track_click_and_a_hostile_file(qtbot, window, tmp_path):
    """Removing a character drops its state (never the last one); a rename follows into the
    relative placements; a click on another track selects it; a project whose two character
    lists disagree is refused in one line naming the file and the place, the window unchanged."""
    w = window
    add_block(w, "02/02_01.amc", 0.0, 200)
    w.cast_ctl.add(), w.cast_ctl.add()  # B, C
    w.timeline_view.track_clicked.emit(2)
    assert w.cast_model.selected == 2 and len(w.sequence) == 0
    add_block(w, "16/16_15.amc", 0.2, 200)
    assert w.cast_ctl.place_relative(0, "A", 2.0, 90.0, "same")
    w.cast_ctl.select(0)
    assert not w.cast_ctl.place_relative(0, "C", 1.0)  # C is placed relative to A: a cycle
    assert "cycle" in w.cast_panel.info.text()
    assert w.cast_ctl.rename(0, "Walker")
    assert w.cast_ctl.slots[2].relative[0]["character"] == "Walker"
    assert w.cast_ctl.scene_cast().names == ("Walker", "C")
    # the list widget: an inline rename (a taken name put back), the Hide box, the Solo button
    w.cast_panel.list.item(1).setText("Driver")
    assert w.cast_model.names == ("Walker", "Driver", "C")
    w.cast_panel.list.item(1).setText("C")
    assert w.cast_model.names == ("Walker", "Driver", "C") and w.cast_panel.list.item(1).text() == "Driver"
    w.cast_panel.list.setCurrentRow(2)
    w.cast_panel.hidden_box.setChecked(True)
    assert w.cast_model.characters[2].hidden and w.cast_ctl.scene_cast().names == ("Walker",)
    w.cast_panel.solo_button.click()
    assert w.cast_model.solo == 2 and w.cast_ctl.scene_cast().names == ("C",)
    w.cast_panel.solo_button.click()
    w.cast_panel.hidden_box.setChecked(False)
    assert w.cast_model.solo is None and w.cast_ctl.scene_cast().names == ("Walker", "C")
    assert w.cast_ctl.remove(2)  # the selected one: the one before is selected
    assert w.cast_model.names == ("Walker", "Driver") and w.cast_model.selected == 1 and len(w.sequence) == 0
    assert w.cast_ctl.remove(1) and w.cast_model.names == ("Walker",) and len(w.sequence) == 1
    assert not w.cast_ctl.remove(0) and "at least one character" in w.cast_panel.info.text()
    assert w.cast_ctl.character() is None
    # one character not the default "A": the characters form, read back as it was
    one = w.save_project(tmp_path / "walker.sketchanim")
    doc = json.loads(one.read_text())
    assert [c["name"] for c in doc["characters"]] == ["Walker"] and doc["sketches"] == []
    assert {e["character"] for e in doc["characters"][0]["edits"]} == {"Walker"}  # the characters form
    w.cast_ctl.rename(0, "A")
    legacy = w.save_project(tmp_path / "a.sketchanim")
    assert "characters" not in json.loads(legacy.read_text())  # the default "A": the single form
    w.open_project(one)
    assert w.cast_model.names == ("Walker",) and len(w.sequence) == 1 and not w.dirty

    w.cast_ctl.add()
    w.cast_ctl.set_hidden(1, True)
    path = w.save_project(tmp_path / "pair.sketchanim")
    doc = json.loads(path.read_text())
    assert [(c["name"], c["hidden"]) for c in doc["characters"]] == [("Walker", False), ("A", True)]
    # an unsaved change in the second character is in the autosave, and recovered with both characters
    w.cast_ctl.select(1)
    add_block(w, "16/16_15.amc", 0.0, 120)
    w.autosaver.save_now()
    w.open_project(path, recover_autosave=True)
    assert w.cast_model.names == ("Walker", "A") and w.cast_model.characters[1].hidden and w.dirty
    assert len(w.cast_ctl.timeline_of(1)) == 1 and len(w.sequence) == 1
    w.open_project(path, recover_autosave=False)
    assert len(w.cast_ctl.timeline_of(1)) == 0 and not w.dirty
    w.new_project()
    assert w.cast_model.names == ("A",) and len(w.sequence) == 0 and w.cast_ctl.scene_cast() is None
    w.open_project(path)
    doc["sequence"]["characters"][1]["name"] = "Z"
    bad = tmp_path / "bad.sketchanim"
    bad.write_text(json.dumps(doc))
    before = (w.cast_model.names, w.sequence.timeline)
    w._guarded(lambda: w.open_project(bad))
    assert w.last_error is not None and "\n" not in w.last_error and "Traceback" not in w.last_error
    assert "bad.sketchanim" in w.last_error and "$.sequence.characters[1].name" in w.last_error
    assert (w.cast_model.names, w.sequence.timeline) == before
