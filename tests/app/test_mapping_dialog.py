"""The mapping dialog in the window's import: a file that cannot be mapped opens it, choices made
in its combos change the stick-figure preview, OK saves the mapping and imports the file with it,
and a later file of the same skeleton imports without asking. The import's message lists every
failure."""

from __future__ import annotations

import importlib.util
import json
import sqlite3
import types
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtWidgets import QDialogButtonBox
from sketchanim.app.controllers.library_controller import (
    MAX_LISTED_FAILURES,
    LibraryController,
)
from sketchanim.app.mapping_dialog import PREVIEW_SIZE, MappingDialog
from sketchanim.app.models.mapping_model import INTERPOLATE, MappingModel
from sketchanim.core.skeleton import CANONICAL_NAMES, world_positions
from sketchanim.storage.library import DatabaseChoice
from sketchanim.storage.loader import read_source
from sketchanim.storage.mappings_store import find_mapping, store_path

# The synthetic unmappable humanoid of the store's tests (one writer for both test files).
_spec = importlib.util.spec_from_file_location(
    "_mitt_fixture", Path(__file__).resolve().parents[1] / "storage" / "test_mappings_store.py")
_mitt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_mitt)
mitt_bvh, HANDS = _mitt.mitt_bvh, _mitt.HANDS

SHOTS = Path(__file__).resolve().parents[1] / "screenshots"


def _pixels(img) -> np.ndarray:
    img = img.convertToFormat(img.Format.Format_RGB32)
    ptr = img.constBits()
    ptr.setsize(img.sizeInBytes())
    rows = np.frombuffer(ptr, np.uint8).reshape(img.height(), img.bytesPerLine())
    return rows[:, : img.width() * 4].reshape(img.height(), img.width(), 4).copy()  # B, G, R, A


def _choose(dlg: MappingDialog, canonical: str, value: str) -> None:
    combo = dlg.combos[canonical]
    i = combo.findData(value)
    assert i >= 0, (canonical, value)
    combo.setCurrentIndex(i)


def _model(path) -> MappingModel:
    src = read_source(path)
    return MappingModel(src.skeleton, world_positions(src.motion), source=str(path))


def test_choices_change_the_preview_and_ok_needs_all_joints(qtbot, tmp_path):
    p = tmp_path / "mitt_walk.bvh"
    p.write_text(mitt_bvh(neck=False))
    dlg = MappingDialog(_model(p))
    qtbot.addWidget(dlg)
    dlg.show()
    assert dlg.tree.topLevelItemCount() == 1 and dlg.tree.topLevelItem(0).text(0) == "Hips"
    assert sorted(dlg.combos) == sorted(CANONICAL_NAMES) and not dlg.ok_button.isEnabled()
    assert "no joint found for" in dlg.status.text() and dlg.resolved["l_hand"].text() == "not placed"
    before = _pixels(dlg.preview_image())
    assert dlg.preview.pixmap().width() == PREVIEW_SIZE
    _choose(dlg, "l_hand", "LeftMitt")
    one = _pixels(dlg.preview_image())
    assert (one != before).any() and not dlg.ok_button.isEnabled()
    assert "r_hand" in dlg.status.text() and "l_hand" not in dlg.status.text()
    _choose(dlg, "r_hand", "RightMitt")
    _choose(dlg, "neck", INTERPOLATE)
    both = _pixels(dlg.preview_image())
    # all 18 joints now: the canonical figure (blue) covers far more of the image than one hand did
    blue = lambda a: int(((a[..., 0] > 150) & (a[..., 2] < 80)).sum())
    assert blue(both) > 3 * max(blue(one), 1)
    assert dlg.ok_button.isEnabled() and dlg.status.text() == "All 18 joints are placed."
    assert dlg.resolved["l_elbow"].text() == "→ LeftForeArm" and dlg.resolved["neck"].text() == "→ Chest..Head@0.70"
    assert dlg.model.mapping() == HANDS
    SHOTS.mkdir(exist_ok=True)
    assert dlg.grab().save(str(SHOTS / "mapping_dialog.png"))
    _choose(dlg, "l_foot", "RightFoot")  # a clash: OK goes off again and the reason is shown
    assert not dlg.ok_button.isEnabled() and "both 'RightFoot'" in dlg.status.text()


@pytest.fixture
def data(tmp_path, monkeypatch):
    d = tmp_path / "data"
    d.mkdir()
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(d))
    return d


def make(tmp_path):
    own = tmp_path / "own.sqlite"
    current = types.SimpleNamespace(path=tmp_path / "shown.sqlite", close=lambda: None)
    ctl = LibraryController(lambda: current, DatabaseChoice(current.path, True, True, own), lambda a, p: None)
    seen: dict = {"errors": [], "messages": [], "switched": []}
    ctl.error.connect(lambda m, d: seen["errors"].append(m))
    ctl.message.connect(lambda m, ms: seen["messages"].append(m))
    ctl.switched.connect(seen["switched"].append)
    return ctl, seen, own


def _clips(db: Path) -> list[str]:
    with sqlite3.connect(db) as c:
        return sorted(Path(r[0]).name for r in c.execute("SELECT path FROM sources"))


def test_an_unmappable_file_opens_the_dialog_ok_saves_and_the_next_file_maps_without_asking(qtbot, tmp_path, data):
    first, second = tmp_path / "take1.bvh", tmp_path / "take2.bvh"
    first.write_text(mitt_bvh())
    second.write_text(mitt_bvh(frames=4, shift=20.0))  # the same skeleton, other content
    ctl, seen, own = make(tmp_path)
    ctl.start_import([str(first)])
    qtbot.waitUntil(lambda: ctl.mapping_dialog is not None, timeout=60000)
    dlg = ctl.mapping_dialog
    qtbot.addWidget(dlg)
    (err,) = seen["errors"]
    assert err.startswith("Imported 0 files; 1 failed:\n") and f"{first}: cannot map" in err
    assert dlg.model.source == str(first) and not dlg.ok_button.isEnabled()
    for canon, joint in HANDS.items():
        _choose(dlg, canon, joint)
    dlg.buttons.button(QDialogButtonBox.StandardButton.Ok).click()
    qtbot.waitUntil(lambda: "Imported 1 files with a joint mapping" in seen["messages"], timeout=60000)
    assert ctl.mapping_dialog is None
    saved = json.loads(store_path().read_text())["mappings"]
    (entry,) = saved.values()
    assert entry["mapping"] == HANDS and entry["source"] == str(first) and "Cape6" in entry["joints"]
    assert find_mapping(read_source(second).skeleton.names) == HANDS
    qtbot.waitUntil(lambda: len(seen["switched"]) >= 1 and not ctl.is_loading, timeout=60000)
    assert _clips(own) == ["take1.bvh"]
    # a later import of a file with this skeleton: the importer itself takes the saved mapping
    # (storage.importer.SavedMappings): no failure, no dialog
    seen["messages"].clear()
    n_errors = len(seen["errors"])
    worker = ctl.start_import([str(second)])
    # the worker thread done (it records the skeleton's unit after the clip's commit), then the read
    # of the library that follows it: a QThread must not outlive the test
    qtbot.waitUntil(lambda: worker.isFinished(), timeout=60000)
    qtbot.waitUntil(lambda: not ctl.is_loading and not ctl._mapped, timeout=60000)
    assert _clips(own) == ["take1.bvh", "take2.bvh"]
    assert ctl.mapping_dialog is None and len(seen["errors"]) == n_errors
    for w in seen["switched"]:
        w.close()


def test_a_hostile_store_is_named_and_kept_and_the_dialog_still_maps(qtbot, tmp_path, data):
    store = store_path()
    store.write_bytes(b'{"format": "sketchanim.mappings/1", "mappings": [')
    take = tmp_path / "take.bvh"
    take.write_text(mitt_bvh())
    ctl, seen, own = make(tmp_path)
    ctl.show_error_dialogs = False
    ctl.start_import([str(take)])
    qtbot.waitUntil(lambda: ctl.mapping_dialog is not None, timeout=60000)
    dlg = ctl.mapping_dialog
    qtbot.addWidget(dlg)
    (err,) = seen["errors"]
    assert err.startswith(f"1 files did not import with a joint mapping:\n  {store}: ") and "saved mappings are not used" in err
    for canon, joint in HANDS.items():
        _choose(dlg, canon, joint)
    dlg.ok_button.click()
    qtbot.waitUntil(lambda: "Imported 1 files with a joint mapping" in seen["messages"], timeout=60000)
    assert seen["errors"][-1].startswith(f"The joint mapping is used but not saved: {store}: ")
    assert "\n" not in seen["errors"][-1] and "Traceback" not in "".join(seen["errors"])
    assert store.read_bytes() == b'{"format": "sketchanim.mappings/1", "mappings": ['  # not lost
    qtbot.waitUntil(lambda: not ctl.is_loading and not ctl._mapped, timeout=60000)
    assert _clips(own) == ["take.bvh"]
    for w in seen["switched"]:
        w.close()


def test_the_import_message_lists_every_failure(qtbot, tmp_path, data):
    bad = []
    for k, text in enumerate(["not a bvh at all", "HIERARCHY\nROOT Hips\n{\n", "HIERARCHY\nMOTION\n"]):
        p = tmp_path / f"broken{k}.bvh"
        p.write_text(text)
        bad.append(p)
    mitt = tmp_path / "mitt.bvh"
    mitt.write_text(mitt_bvh())
    bad.append(mitt)
    ctl, seen, _ = make(tmp_path)
    ctl.ask_mappings = False
    worker = ctl.start_import([str(p) for p in bad])
    qtbot.waitUntil(lambda: len(seen["errors"]) == 1 and worker.isFinished(), timeout=60000)
    (err,) = seen["errors"]
    head, *lines = err.split("\n")
    assert head == "Imported 0 files; 4 failed:" and len(lines) == 4
    assert sorted(next(str(p) for p in bad if ln.startswith(f"  {p}")) for ln in lines) == sorted(map(str, bad))
    assert ctl.last_import_message == err and "Traceback" not in err and ctl.mapping_dialog is None
    assert seen["messages"][-1] == "Imported 0 files; 4 failed (each listed in the import message and the log file)"


def test_a_long_failure_list_says_how_many_more():
    from sketchanim.app.controllers.library_controller import failure_lines

    text = failure_lines([f"f{k}.bvh: bad" for k in range(MAX_LISTED_FAILURES + 7)])
    lines = text.split("\n")
    assert len(lines) == MAX_LISTED_FAILURES + 1 and lines[-1] == "  ... and 7 more (all in the log file)"
