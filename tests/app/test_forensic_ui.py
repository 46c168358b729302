"""Forensic work in the window, on the session library of real CMU takes (tests/app/conftest.py).

The audit log records the edits, saves and exports of a project (buffered before its first save)
and a tampered log is reported on reopening; the calibration dialog sets the exported BVH's
stature (core.calibrate's definition) exactly; a measurement made in the animation panel equals
core.measure on the composed positions and is in the report; a floor plan laid on the ground and a
placed block show in the animation view; retrieved-frames-only mode marks the joins that need
synthesis and hides synthesised frames. Screenshots go to tests/screenshots/forensic_*.png.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QSettings, Qt  # noqa: E402

from _window import show_window  # noqa: E402  (tests/app is on sys.path)

_n = itertools.count()


def open_window(qtbot, mocap_db, tmp_path):
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    settings = QSettings(str(tmp_path / f"settings{next(_n)}.ini"), QSettings.Format.IniFormat)
    w = show_window(qtbot, MainWindow(Library(mocap_db), settings=settings))
    w.docks["forensic"].raise_()
    return w


@pytest.fixture
def window(qtbot, mocap_db, data_dir, tmp_path):
    w = open_window(qtbot, mocap_db, tmp_path)
    yield w
    w.close()


def add_blocks(w, seconds: float = 1.0, gap_s: float = 0.0):
    """Blocks of the two longest clips at one frame rate, ``seconds`` long each; the second one
    ``gap_s`` after the first ends."""
    clips = sorted(w.library.clips(), key=lambda c: -c.n_frames)
    pair = next((a, b) for a in clips for b in clips if a.id != b.id and a.fps == b.fps)
    for c in pair:
        n = int(round(seconds * c.fps))
        lo = (c.n_frames - n) // 2
        w.sequence.append(c.id, c.source, lo, lo + n - 1, c.fps, lo + n // 2, n_source_frames=c.n_frames)
    if gap_s:
        w.sequence.do("move", 1, w.sequence.blocks[1].start + gap_s, label="gap")
    w.timeline_view.fit()
    return pair


def actions(entries) -> list[str]:
    return [e["action"] for e in entries]


def test_audit_log_records_edits_saves_exports_and_reports_tampering(qtbot, window, mocap_db, tmp_path):
    from sketchanim.storage.audit import audit_path, read_entries, verify

    w = window
    add_blocks(w)
    w.sequence.do("trim_start", 0, w.sequence.blocks[0].from_frame + 5, label="trim")
    # untitled: buffered, nothing on disk yet
    assert w.audit.log is None
    assert actions(w.audit.entries) == ["timeline.append", "timeline.append", "timeline.trim_start"]
    assert w.audit.entries[2]["params"]["label"] == "trim"
    path = w.save_project(tmp_path / "case.sketchanim")
    log = audit_path(path)
    entries = read_entries(log)
    assert actions(entries) == ["timeline.append", "timeline.append", "timeline.trim_start", "project.save"]
    assert entries[0]["params"]["recorded_at"] <= entries[3]["time"]
    w.sequence.undo()
    w.export_animation(tmp_path / "out.bvh")
    entries = read_entries(log)
    assert actions(entries)[4:] == ["timeline.undo", "export"]
    assert entries[5]["params"]["path"].endswith("out.bvh") and entries[5]["params"]["units"] == "m"
    w.save_project()
    doc = json.loads(path.read_text())
    anchor = doc["settings"]["audit_anchor"]
    # the anchor names the log before the save; the signed save entry names the bytes saved
    entries = read_entries(log)
    assert anchor["entries"] == 6 and anchor["head"] == entries[5]["hash"] == entries[6]["prev"]
    assert entries[6]["action"] == "project.save" and entries[6]["params"]["path"] == path.name
    import hashlib

    assert entries[6]["params"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    v = verify(log, anchor=anchor, project_path=path)
    assert v.ok and v.status == "verified" and v.project_ok and all(e["sig"] for e in entries)
    w.close()

    # reopened intact: verified in the status bar, no warning
    w2 = open_window(qtbot, mocap_db, tmp_path)
    warnings: list[str] = []
    w2.warn_tampered = warnings.append
    w2.open_project(path)
    assert warnings == [] and w2.audit.verification.ok
    assert "audit log verified: 7 entries" in w2.statusBar().currentMessage()
    assert actions(read_entries(log))[-1] == "project.open"
    w2.close()

    # an entry edited: the chain breaks at that entry; reported, the log is not appended to
    lines = log.read_text().splitlines()
    original = list(lines)
    e = json.loads(lines[2])
    e["params"]["label"] = "innocent"
    lines[2] = json.dumps(e)
    log.write_text("\n".join(lines) + "\n")
    w3 = open_window(qtbot, mocap_db, tmp_path)
    w3.open_project(path)
    assert not w3.audit.verification.ok and w3.audit.verification.first_bad_index == 2
    assert w3.audit_banner.isVisible() and "does not verify" in w3.audit_banner.text.text()
    assert "AUDIT LOG FAILED at entry 2" in w3.statusBar().currentMessage()
    n = len(log.read_text().splitlines())
    w3.sequence.undo()
    assert len(log.read_text().splitlines()) == n
    assert [a for a, _ in w3.audit.pending][-1] == "timeline.undo"
    w3.close()

    # entries removed from the end leave a valid chain: the saved anchor catches it
    log.write_text("\n".join(original[:4]) + "\n")
    w4 = open_window(qtbot, mocap_db, tmp_path)
    w4.warn_tampered = warnings.append
    w4.open_project(path, recover_autosave=False)
    assert len(warnings) == 1 and "entries removed from the end" in warnings[0]
    w4.close()


def test_project_edited_outside_is_reported_on_opening_and_recorded(qtbot, window, mocap_db, tmp_path):
    from sketchanim.storage.audit import audit_path, read_entries, verify

    w = window
    add_blocks(w)
    path = w.save_project(tmp_path / "case.sketchanim")
    w.close()
    doc = json.loads(path.read_text())
    doc["sequence"]["blocks"][0]["start"] = 3.5  # a block moved by hand, outside the program
    path.write_text(json.dumps(doc, indent=1))
    w2 = open_window(qtbot, mocap_db, tmp_path)
    warnings: list[str] = []
    w2.warn_tampered = warnings.append
    w2.open_project(path, recover_autosave=False)
    v = w2.audit.verification
    assert v.status == "failed" and v.project_ok is False
    assert len(warnings) == 1 and "changed after its last recorded save" in warnings[0]
    assert "verified" not in warnings[0] and "AUDIT LOG FAILED" in w2.statusBar().currentMessage()
    # the log itself is intact: the finding goes into it, signed
    last = read_entries(audit_path(path))[-1]
    assert last["action"] == "project.open" and "changed after its last recorded save" in last["params"]["audit"]
    assert last["sig"] and w2.audit.writable
    # saving adopts the content on record
    w2.save_project()
    anchor = json.loads(path.read_text())["settings"]["audit_anchor"]
    assert verify(audit_path(path), anchor=anchor, project_path=path).ok
    w2.close()


def test_calibration_dialog_sets_the_exported_stature(qtbot, window, tmp_path):
    from sketchanim.core.calibrate import STATURE_DEFINITION
    from sketchanim.core.snapshots import stature
    from sketchanim.storage.bvh import read_bvh

    assert "head joint's height above the ankle joints" in STATURE_DEFINITION  # the definition used below
    w = window
    add_blocks(w)
    w.export_animation(tmp_path / "plain.bvh")
    h0 = stature(offsets=read_bvh(tmp_path / "plain.bvh").skeleton.offsets)
    assert abs(h0 - 1.80) > 0.05
    dlg = w.calibration_dialog_show()
    assert not dlg.isModal() and dlg.isVisible()
    dlg.height.setValue(1.80)
    qtbot.mouseClick(dlg.apply_button, Qt.MouseButton.LeftButton)
    assert w.calibration is not None and w.calibration.height_m == pytest.approx(1.80)
    assert "calibrated to 1.800 m" in w.units_label.text()
    assert "calibrated: subject 1.800 m" in w.animation.info.text()
    w.export_animation(tmp_path / "cal.bvh")
    w.export_animation(tmp_path / "cal_cm.bvh", units="cm")
    h = stature(offsets=read_bvh(tmp_path / "cal.bvh").skeleton.offsets)
    h_cm = stature(offsets=read_bvh(tmp_path / "cal_cm.bvh").skeleton.offsets) / 100.0
    assert abs(h - 1.80) < 1e-5 and abs(h_cm - 1.80) < 1e-5
    assert w.audit.entries[-3]["action"] == "calibration.set"
    assert w.audit.entries[-3]["params"]["calibration"] == {"height_m": 1.8, "limbs_m": {}}
    # stored in the project and restored on reopening
    path = w.save_project(tmp_path / "cal.sketchanim")
    assert json.loads(path.read_text())["settings"]["calibration"] == {"height_m": 1.8, "limbs_m": {}}
    dlg.close()


def test_measurement_matches_core_measure_and_is_in_the_report(qtbot, window, tmp_path):
    from sketchanim.core.measure import measure

    w = window
    add_blocks(w)
    w.animation.seek(17)
    panel = w.measure_panel
    panel.a.setCurrentText("l_hand")
    panel.b.setCurrentText("r_foot")
    qtbot.mouseClick(panel.button, Qt.MouseButton.LeftButton)
    c = w.animation.composed
    want = measure(c.positions, 17, "l_hand", "r_foot", fps=c.fps)
    assert "= %.4f m" % want.distance_m in panel.result.text()
    panel.a.setCurrentText("head")
    panel.b.setCurrentText("ground")
    m2 = panel.measure()
    assert m2.distance_m == pytest.approx(float(c.positions[17, _j("head"), 1]), abs=1e-9)
    assert w.measurements == [{"frame": 17, "a": "l_hand", "b": "r_foot", "label": ""},
                              {"frame": 17, "a": "head", "b": None, "label": "", "ground_y": 0.0}]
    assert actions(w.audit.entries)[-1] == "measurement.add"
    w.save_project(tmp_path / "m.sketchanim")
    doc = json.loads(w.write_report(tmp_path / "m.json", render=False).read_text())
    got = doc["measurements"]
    assert [g["a"] for g in got] == ["l_hand", "head"]
    assert got[0]["distance_m"] == pytest.approx(want.distance_m, abs=1e-9)
    assert got[1]["distance_m"] == pytest.approx(m2.distance_m, abs=1e-9)


def _j(name: str) -> int:
    from sketchanim.core.skeleton import CANONICAL_INDEX

    return CANONICAL_INDEX[name]


PLAN_RGB = (230, 40, 200)  # a magenta nothing else in the view has


def _floor_plan(path, size=300):
    from PIL import Image

    a = np.zeros((size, size, 3), np.uint8)
    a[:] = PLAN_RGB
    a[::50, :] = (20, 20, 20)  # walls every 0.5 m
    a[:, ::50] = (20, 20, 20)
    Image.fromarray(a).save(path)
    return path


def test_floor_plan_and_placement_show_in_the_animation(qtbot, window, tmp_path, screenshots):
    from sketchanim.core.skeleton import CANONICAL_INDEX

    w = window
    add_blocks(w)
    item = w.import_floor_plan(_floor_plan(tmp_path / "plan.png"), 0.01, position=(1.0, 2.0))
    assert item.size_px == (300, 300)
    w.place_block(0, (1.0, 2.0), 90.0)
    w.animation.set_view(30.0, 35.0)
    w.animation.seek(0)
    qtbot.wait(50)
    c = w.animation.composed
    root = c.positions[0, CANONICAL_INDEX["pelvis"]]
    assert root[0] == pytest.approx(1.0, abs=1e-6) and root[2] == pytest.approx(2.0, abs=1e-6)
    img = w.animation.last_image
    f = img.reshape(-1, 3).astype(int)
    plan = (np.abs(f - np.array(PLAN_RGB)).max(axis=1) < 30).mean()
    assert plan > 0.05, f"floor plan pixels: {plan:.3f} of the view"
    assert f.std(axis=0).max() > 10
    w.animation.grab().save(str(screenshots / "forensic_floor_plan.png"))
    w.grab().save(str(screenshots / "forensic_window.png"))
    assert "plan.png" in w.scene_panel.info.text() and "block 0 at (1.00, 2.00)" in w.scene_panel.info.text()
    # the panel's place button: another facing for block 0 replaces the placement
    w.forensic.setCurrentWidget(w.scene_panel)
    qtbot.wait(20)
    w.scene_panel.facing.setValue(0.0)
    w.scene_panel.x.setValue(1.0)
    w.scene_panel.z.setValue(2.0)
    qtbot.mouseClick(w.scene_panel.button, Qt.MouseButton.LeftButton)
    assert [p.facing_deg for p in w.scene_context.placements] == [0.0]
    assert [e["action"] for e in w.audit.entries][-3:] == ["scene.import_image", "scene.place", "scene.place"]
    # stored and in the report
    (tmp_path / "scene").mkdir()
    path = w.save_project(tmp_path / "scene" / "s.sketchanim")
    saved = json.loads(path.read_text())["settings"]["scene"]
    assert saved["images"][0]["metres_per_pixel"] == 0.01 and saved["placements"][0]["block"] == 0
    doc = json.loads(w.write_report(tmp_path / "s.json", render=False).read_text())
    assert doc["settings"]["scene"]["images"][0]["sha256"] == item.sha256


def test_retrieved_only_marks_joins_and_hides_synthesised_frames(qtbot, window, screenshots):
    w = window
    add_blocks(w, gap_s=0.5)
    kinds = w.animation.composed.provenance.kind
    interp = np.flatnonzero(kinds == 2)
    assert len(interp) > 0
    # the flag is refused (the gap needs interpolation): the join is marked in red
    assert not w.timeline_view.set_retrieved_only(True)
    assert w.timeline_view.mark_synthesis
    marks = w.timeline_view.synthesis_marks()
    assert [m[0] for m in marks] == ["gap"]
    w.timeline_view.repaint()
    shot = w.timeline_view.grab()
    shot.save(str(screenshots / "forensic_timeline_marks.png"))
    img = shot.toImage()
    x = int(round(w.timeline_view.time_to_x(marks[0][1])))
    reds = sum(1 for y in range(img.height()) if (lambda c: c.red() > 180 and c.green() < 40 and c.blue() < 40)(
        img.pixelColor(x, y)))
    assert reds > 20
    # the animation in retrieved-only mode: a synthesised frame is a gap, not a pose
    w.animation.set_retrieved_only(True)
    w.animation.seek(int(interp[len(interp) // 2]))
    assert w.animation.showing_gap and not w.animation.scene.figures[0].bone_actor.GetVisibility()
    assert "not shown in retrieved-frames-only mode" in w.animation.info.text()
    w.animation.grab().save(str(screenshots / "forensic_gap.png"))
    w.animation.seek(0)
    assert not w.animation.showing_gap and w.animation.scene.figures[0].bone_actor.GetVisibility()
    # closing the gap: the flag is accepted and the animation follows it
    w.sequence.do("move", 1, w.sequence.blocks[0].end, label="close gap")
    assert w.timeline_view.set_retrieved_only(True) and w.animation.retrieved_only
    assert (w.animation.composed.provenance.kind == 0).all()


def test_save_as_carries_the_audit_history_to_the_new_file(qtbot, window, tmp_path):
    from sketchanim.storage.audit import audit_path, read_entries, verify

    w = window
    add_blocks(w)
    first = w.save_project(tmp_path / "a" / "case.sketchanim")
    before = read_entries(audit_path(first))
    w.sequence.do("trim_start", 0, w.sequence.blocks[0].from_frame + 3, label="trim")
    second = w.save_project(tmp_path / "b" / "case-copy.sketchanim")
    after = read_entries(audit_path(second))
    # The copy's log starts with the whole earlier history and goes on from it, unbroken.
    assert [e["hash"] for e in after[: len(before)]] == [e["hash"] for e in before]
    assert "timeline.trim_start" in actions(after[len(before):])
    assert verify(audit_path(second)).ok


def _click_image(qtbot, label, x: float, y: float) -> None:
    """A left click on ``label`` (a SceneLabel) at pixel ``(x, y)`` of the image it shows."""
    from PyQt6.QtCore import QPoint

    r = label.contentsRect()
    pm = label.pixmap()
    img_w = label._image_size[0]
    k = pm.width() / img_w
    px = r.x() + (r.width() - pm.width()) / 2.0 + x * k
    py = r.y() + (r.height() - pm.height()) / 2.0 + y * k
    qtbot.mouseClick(label, Qt.MouseButton.LeftButton, pos=QPoint(int(round(px)), int(round(py))))


def _vtk_pixel(anim, p):
    """Image pixel of world point ``p`` by VTK's own world-to-display (independent of the panel)."""
    ren = anim.scene.renderer(0)
    ren.SetWorldPoint(float(p[0]), float(p[1]), float(p[2]), 1.0)
    ren.WorldToDisplay()
    x, y, _ = ren.GetDisplayPoint()
    return x, anim.last_image.shape[0] - y


def test_measure_by_picking_joints_in_the_3d_view(qtbot, window, tmp_path, screenshots):
    from sketchanim.core.measure import measure

    w = window
    add_blocks(w)
    anim = w.animation
    anim.set_view(30.0, 20.0)
    anim.seek(17)
    w.forensic.setCurrentWidget(w.measure_panel)
    qtbot.mouseClick(w.measure_panel.pick_button, Qt.MouseButton.LeftButton)
    assert anim.pick_mode and w.measure_panel.pick_button.isChecked()
    c = anim.composed
    pos = c.positions[17]
    # the panel's projection of the joints is VTK's (what the image shows)
    vtk = np.array([_vtk_pixel(anim, p) for p in pos])
    np.testing.assert_allclose(anim.joints_in_view(), vtk, atol=0.5)
    # a joint: a click 4 px off its dot picks it; then a second joint
    x, y = vtk[_j("l_hand")]
    _click_image(qtbot, anim.view, x + 3, y - 2)
    assert anim.picked == _j("l_hand") and "l_hand picked" in anim.info.text()
    assert anim._pick_actor.GetVisibility()
    anim.grab().save(str(screenshots / "forensic_pick.png"))
    x, y = vtk[_j("r_foot")]
    _click_image(qtbot, anim.view, x, y)
    want = measure(c.positions, 17, "l_hand", "r_foot", fps=c.fps)
    assert w.measurements[-1] == {"frame": 17, "a": "l_hand", "b": "r_foot", "label": ""}
    assert "= %.4f m" % want.distance_m in w.measure_panel.result.text()
    assert "picked in the 3D view" in w.measure_panel.result.text()
    assert w.measure_panel.a.currentText() == "l_hand" and w.measure_panel.b.currentText() == "r_foot"
    assert actions(w.audit.entries)[-1] == "measurement.add" and anim.picked is None
    # a joint and the ground: a click on the drawn ground, away from the figure
    x, y = vtk[_j("head")]
    _click_image(qtbot, anim.view, x, y)
    pel = pos[_j("pelvis")]
    gx, gy = _vtk_pixel(anim, (pel[0] + 1.2, anim.floor, pel[2] + 0.6))
    assert anim.nearest_joint(gx, gy) is None and anim.ground_at(gx, gy) is not None
    w.measure_panel.label.setText("head height")
    _click_image(qtbot, anim.view, gx, gy)
    assert w.measurements[-1] == {"frame": 17, "a": "head", "b": None, "label": "head height", "ground_y": 0.0}
    assert w.measure_panel.last.distance_m == pytest.approx(float(pos[_j("head"), 1]), abs=1e-9)
    # a click on nothing (above the horizon of a level view) measures nothing
    n = len(w.measurements)
    anim.set_view(0.0, 2.0)
    _click_image(qtbot, anim.view, vtk[_j("head")][0], 2.0)
    assert anim.picked is None and "no joint there" in anim.info.text()
    x, y = anim.joints_in_view()[_j("r_hand")]
    _click_image(qtbot, anim.view, x, y)
    _click_image(qtbot, anim.view, 3.0, 2.0)
    assert len(w.measurements) == n and anim.picked == _j("r_hand")
    # off: clicks orbit/select again, nothing picked
    qtbot.mouseClick(w.measure_panel.pick_button, Qt.MouseButton.LeftButton)
    assert not anim.pick_mode and anim.picked is None
    _click_image(qtbot, anim.view, x, y)
    assert len(w.measurements) == n
    # the picked measurements are in the report, as the combo boxes' are
    w.save_project(tmp_path / "pick.sketchanim")
    doc = json.loads(w.write_report(tmp_path / "pick.json", render=False).read_text())
    got = doc["measurements"]
    assert [(g["a"], g["b"]) for g in got] == [("l_hand", "r_foot"), ("head", None)]
    assert got[0]["distance_m"] == pytest.approx(want.distance_m, abs=1e-9)
    assert got[1]["distance_m"] == pytest.approx(float(pos[_j("head"), 1]), abs=1e-9) and got[1]["label"] == "head height"


def test_placed_blocks_in_the_animation_and_retrieved_only_refusal(qtbot, window, tmp_path):
    import math

    from sketchanim.core import quat
    from sketchanim.storage.export import ExportError

    w = window
    add_blocks(w)  # two adjacent one-second blocks
    w.place_block(0, (1.0, 2.0), 90.0)
    w.place_block(1, (-1.0, 4.0), 180.0)
    c = w.animation.composed
    for p in w.scene_context.placements:
        f0 = c.layout.first[p.block]
        r = c.motion.root_positions[f0]
        assert math.hypot(r[0] - p.position[0], r[2] - p.position[1]) < 1e-3
        face = math.degrees(float(quat.yaw(c.motion.rotations[f0, 0])))
        assert abs((face - p.facing_deg + 180) % 360 - 180) < 0.1
    rep = c.placements[1]
    assert rep.jumps and "jumps at frame" in w.animation.info.text() and "2 placed" in w.animation.info.text()
    # retrieved frames only: that placement would need synthesised frames; shown, marked, not exportable
    assert w.timeline_view.set_retrieved_only(True)
    assert w.animation.refusal and "block 1 is placed" in w.animation.refusal
    assert "NOT EXPORTABLE" in w.animation.info.text()
    assert w.animation.composed is not None and w.animation.composed.refusal
    marks = w.timeline_view.synthesis_marks()
    assert [m[0] for m in marks] == ["placement"] and marks[0][1] == pytest.approx(w.sequence.blocks[1].start)
    with pytest.raises(ExportError, match="not exported: retrieved_only: block 1 is placed"):
        w.export_animation(tmp_path / "x.bvh")
    # placed where the pivot puts it, the join needs no synthesis: exportable again
    w.place_block(1, rep.pivot_position, rep.pivot_facing_deg)
    assert w.animation.refusal is None and w.timeline_view.synthesis_marks() == []
    assert w.export_animation(tmp_path / "ok.bvh").is_file()


class _Animation:
    composed = None
    frame = 0
    error = None


def test_forensic_controller_without_a_window(qapp, tmp_path):
    """The context, its text for the window, the audit of timeline edits and every refusal as
    one line (ForensicController is used here with the models only)."""
    from sketchanim.app.controllers.forensic_controller import ForensicController
    from sketchanim.app.models.sequence_model import SequenceModel
    from sketchanim.core.calibrate import Calibration
    from sketchanim.storage.project import Project
    from sketchanim.storage.scene import SceneError

    seq = SequenceModel()
    ctl = ForensicController(seq, _Animation(), lambda: tmp_path / "lib.sqlite")
    changed, errors = [], []
    ctl.changed.connect(changed.append)
    ctl.error.connect(lambda m, d: errors.append(m))
    assert ctl.units_text() == "units: metres; subject uncalibrated" and ctl.scene_text() == "No scene imported."
    seq.append(1, "/data/a.bvh", 0, 29, 30.0)
    seq.do("move", 0, 0.5, label="later")
    assert actions(ctl.audit.entries) == ["timeline.append", "timeline.move"]
    assert ctl.audit.entries[-1]["params"]["label"] == "later"
    seq.reset()  # a new history (open, new project): its replayed edits are not recorded again
    assert len(ctl.audit.entries) == 2
    with pytest.raises(SceneError, match=r"no block 0 \(the sequence has 0\)"):
        ctl.place_block(0, (1.0, 2.0), 90.0)
    seq.append(1, "/data/a.bvh", 0, 29, 30.0)
    ctl.place_block(0, (1.0, 2.0), 90.0)
    ctl.set_calibration(Calibration(height_m=1.8))
    assert changed == [True, True]  # the person's edits
    assert ctl.units_text() == "units: metres; subject calibrated to 1.800 m"
    assert ctl.scene_text() == "block 0 at (1.00, 2.00) m facing 90 deg"
    for call, what in ((lambda: ctl.measure("l_hand"), "Nothing to measure"),
                       (lambda: ctl.export_animation(tmp_path / "x.bvh"), "Nothing to export")):
        with pytest.raises(ValueError, match=what):
            call()
    with pytest.raises(ValueError, match="Save the project first"):
        ctl.write_report(tmp_path / "r.json", tmp_path / "p.sketchanim", saved=False)
    # into a project and back: the context of an opened project is not an edit
    project = ctl.into(Project(settings={"top_k": 5}), tmp_path)
    assert project.settings["calibration"]["height_m"] == pytest.approx(1.8)
    other = ForensicController(SequenceModel(), _Animation(), lambda: tmp_path / "lib.sqlite")
    seen = []
    other.changed.connect(seen.append)
    ctl.kept_settings = {"case_note": "scene 4"}
    other.context_of(ctl.into(Project(settings={}), tmp_path), tmp_path, "p.sketchanim")()
    assert seen == [False] and other.calibration.height_m == pytest.approx(1.8)
    assert other.scene_context.placements == ctl.scene_context.placements
    assert other.kept_settings == {"case_note": "scene 4"} and errors == []
    # a calibration that cannot be used: one line naming the project, the rest is restored
    bad = Project(settings={"calibration": {"height_m": "tall"}, "case_note": "kept"})
    other.context_of(bad, tmp_path, "p.sketchanim")()
    other.error.connect(lambda m, d: errors.append(m))
    other.context_of(bad, tmp_path, "p.sketchanim")()
    assert errors and errors[-1].startswith("p.sketchanim: ") and "(scene / calibration not used)" in errors[-1]
    assert other.calibration is None and other.kept_settings == {"case_note": "kept"}


def _sha256(path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_bone_lengths_mode_is_the_projects_in_window_report_and_export(qtbot, window, tmp_path, capsys):
    """A new project composes with each block's own bone lengths and saves that mode; the report
    of the saved project composes the same (its measurement is the window's) and
    ``sketchanim export PROJECT`` with no flag rebuilds the report's BVH byte for byte. The Edit
    menu's action switches the project to common bones: dirty, recomposed, saved, reopened."""
    from sketchanim.cli import main
    from sketchanim.core.measure import measure

    w = window
    assert w.project_ctl.bone_lengths == "own" and w.act_own_bone_lengths.isChecked()
    add_blocks(w)
    own = w.animation.composed
    assert own.bone_lengths == "own" and w.animation.bone_lengths == "own"
    w.animation.seek(17)
    w.measure_panel.a.setCurrentText("l_hand")
    w.measure_panel.b.setCurrentText("r_foot")
    qtbot.mouseClick(w.measure_panel.button, Qt.MouseButton.LeftButton)
    want = measure(own.positions, 17, "l_hand", "r_foot", fps=own.fps).distance_m
    proj = w.save_project(tmp_path / "own.sketchanim")
    assert json.loads(proj.read_text())["settings"]["bone_lengths"] == "own"
    doc = json.loads(w.write_report(tmp_path / "own.json", render=False).read_text())
    assert doc["retargeting"]["bone_lengths"] == "own"
    assert doc["measurements"][0]["distance_m"] == pytest.approx(want, abs=1e-9)
    assert "--bone-lengths own" in doc["export"]["command"]
    bvh = tmp_path / "own.bvh"
    assert main(["export", str(proj), "--out", str(bvh)]) == 0
    assert "bone lengths: own" in capsys.readouterr().out
    assert _sha256(bvh) == doc["export"]["bvh_sha256"]

    # Unchecked: common bones, an edit recorded in the audit log, composed again.
    w.act_own_bone_lengths.trigger()
    assert not w.act_own_bone_lengths.isChecked() and w.project_ctl.bone_lengths == "common"
    assert w.project_ctl.dirty and actions(w.audit.entries)[-1] == "settings.bone_lengths"
    common = w.animation.composed
    assert common.bone_lengths == "common"
    # the second clip's bones are not the first's: re-proportioned onto them, its joints move
    assert float(np.abs(common.positions - own.positions).max()) > 1e-3
    w.save_project(proj)
    assert json.loads(proj.read_text())["settings"]["bone_lengths"] == "common"
    doc = json.loads(w.write_report(tmp_path / "common.json", render=False).read_text())
    assert doc["retargeting"]["bone_lengths"] == "common"
    assert "--bone-lengths" not in doc["export"]["command"]  # what export picks for this project
    assert main(["export", str(proj), "--out", str(bvh)]) == 0
    assert _sha256(bvh) == doc["export"]["bvh_sha256"]

    # A new project is "own" again; opening the saved one restores "common", not as an edit.
    from sketchanim.storage.project import DatabaseRef, Project, blocks_from_timeline, save_project

    old = save_project(tmp_path / "old.sketchanim", Project(blocks=blocks_from_timeline(w.sequence.timeline),
                                                            database=DatabaseRef.of(w.library.db())))
    w.new_project()
    assert w.project_ctl.bone_lengths == "own" and w.act_own_bone_lengths.isChecked()
    w.open_project(proj)
    assert w.project_ctl.bone_lengths == "common" and not w.act_own_bone_lengths.isChecked()
    assert not w.project_ctl.dirty and w.animation.composed.bone_lengths == "common"
    assert "bone_lengths" not in w.kept_settings  # the controller's own setting, saved from it
    # a project that states no mode composes as its report does: own
    w.open_project(old)
    assert w.project_ctl.bone_lengths == "own" and w.animation.composed.bone_lengths == "own"
    assert not w.project_ctl.dirty
