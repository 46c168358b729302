"""Project files: round trip, validation naming file and JSON path, versions, paths, atomic
save, autosave and crash recovery (a real process killed with SIGKILL)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from sketchanim.storage import project as pj
from sketchanim.storage.db import Database
from sketchanim.storage.project import (
    Autosaver,
    DatabaseRef,
    Project,
    ProjectError,
    ProjectVersionError,
    autosave_path,
    database_sha256,
    load_project,
    recover,
    recovery_available,
    resolve_path,
    save_project,
    untitled_recoveries,
)
from sketchanim.storage.starter import starter_clip

SKETCH = {"format": "sketchanim.sketch/1", "canvas": [1200, 900], "strokes": [
    {"role": "spine", "points": [[600, 300, 0.0, 1.0], [600, 500, 0.2, 1.0]]},
    {"role": "head", "points": [[600, 260, 0.0, 0.5], [620, 280, 0.1, 0.5]]},
    {"role": "motion", "points": [[700, 400], [760, 380]], "joint": "r_hand"}], "time": 0.5}

MATCHES = {"format": "sketchanim.matches/1", "query_index": 0, "elapsed_ms": 42.0, "results": [
    {"clip_id": 2, "source": "starter:walk", "frame": 12, "time": 0.4, "score": 0.93,
     "camera": {"azimuth_deg": 35.0, "elevation_deg": 10.0}, "swap": "none"},
    {"clip_id": 1, "source": "starter:run", "frame": 3, "time": 0.1, "score": 0.5,
     "camera": {"azimuth_deg": 0.0, "elevation_deg": 0.0}, "swap": "arms"}]}

BLOCKS = [
    {"clip_id": 2, "source": "starter:walk", "from_frame": 0, "to_frame": 40, "start": 0.0, "fps": 30.0},
    {"source": "starter:run", "from_frame": 5, "to_frame": 25, "start": 1.2, "duration": 1.0, "yaw_deg": 90.0},
]
EDITS = [
    {"op": "add_block", "params": {"clip_id": 2, "from_frame": 0, "to_frame": 40, "start": 0.0}},
    {"op": "add_block", "params": {"source": "starter:run", "from_frame": 5, "to_frame": 25, "start": 1.2}},
    {"op": "set_yaw", "params": {"index": 1, "yaw_deg": 90.0}},
]


def _project(**kw) -> Project:
    base = dict(sketches=(SKETCH,), queries=({"sketches": [0], "matches": MATCHES},), blocks=tuple(BLOCKS),
                edits=tuple(EDITS), settings={"autosave_s": 30, "view": {"azimuth": 20.0}})
    base.update(kw)
    return Project(**base)


@pytest.fixture(scope="module")
def small_db(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("db") / "library.sqlite"
    with Database.open(path) as db:
        for name in ("walk", "wave"):
            db.add_clip(starter_clip(name), sha256=hashlib.sha256(name.encode()).hexdigest(), library="starter")
    return path


# ----------------------------------------------------------------------------- round trip


def test_round_trip_keeps_everything(tmp_path, small_db):
    ref = DatabaseRef.of(small_db)
    proj = _project(database=ref, extra={"future_field": {"x": 1}})
    path = tmp_path / "scene.sketchanim"
    save_project(path, proj)
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert doc["format"] == "sketchanim.project/1"
    assert doc["software"]["name"] == "sketchanim"
    assert doc["sequence"] == {"format": "sketchanim.sequence/1", "blocks": BLOCKS, "retrieved_only": False}
    assert doc["future_field"] == {"x": 1}
    back = load_project(path)
    assert back.sketches == (SKETCH,) and back.queries == ({"sketches": [0], "matches": MATCHES},)
    assert back.blocks == tuple(BLOCKS) and back.edits == tuple(EDITS)
    assert back.settings == proj.settings and back.extra == {"future_field": {"x": 1}}
    assert back.database == ref and back.database.clips == 2
    assert back.sequence()["blocks"][1]["yaw_deg"] == 90.0
    # Saving what was read gives the same file.
    save_project(tmp_path / "again.sketchanim", back)
    assert (tmp_path / "again.sketchanim").read_text() == path.read_text()


def test_database_identity_is_content_not_location(tmp_path, small_db):
    with Database.open(small_db, create=False) as db:
        want = hashlib.sha256("\n".join(sorted(db.source_hashes())).encode()).hexdigest()
        assert database_sha256(db) == want == database_sha256(small_db)
    copy = tmp_path / "copy.sqlite"
    copy.write_bytes(small_db.read_bytes())
    assert database_sha256(copy) == want
    ref = DatabaseRef.of(small_db)
    assert ref.mismatch(copy) is None
    with Database.open(copy) as db:
        db.add_clip(starter_clip("run"), sha256="f" * 64, library="starter")
    msg = ref.mismatch(copy)
    assert msg is not None and "2 clips then, 3 now" in msg and str(copy.resolve()) in msg
    with Database.open(tmp_path / "empty.sqlite") as db:
        assert database_sha256(db) == hashlib.sha256(b"").hexdigest()


# ----------------------------------------------------------------------------- paths


def test_database_inside_project_folder_is_stored_relative(tmp_path, small_db):
    folder = tmp_path / "bundle"
    folder.mkdir()
    db = folder / "data" / "lib.sqlite"
    db.parent.mkdir()
    db.write_bytes(small_db.read_bytes())
    save_project(folder / "p.sketchanim", _project(database=DatabaseRef.of(db)))
    doc = json.loads((folder / "p.sketchanim").read_text())
    assert doc["database"]["path"] == "data/lib.sqlite"
    # The whole folder moves: the reference follows it.
    moved = tmp_path / "moved"
    folder.rename(moved)
    back = load_project(moved / "p.sketchanim")
    assert back.database.path == (moved / "data" / "lib.sqlite").resolve()
    assert back.database.mismatch(back.database.path) is None
    # A database elsewhere is stored absolute.
    save_project(moved / "q.sketchanim", _project(database=DatabaseRef.of(small_db)))
    assert json.loads((moved / "q.sketchanim").read_text())["database"]["path"] == str(small_db.resolve())


def test_relative_paths_may_not_escape_the_project_folder(tmp_path):
    doc = _project().to_dict()
    doc["database"] = {"path": "../../etc/passwd"}
    p = tmp_path / "sub" / "evil.sketchanim"
    p.parent.mkdir()
    p.write_text(json.dumps(doc))
    with pytest.raises(ProjectError, match=r"evil\.sketchanim: \$\.database\.path: relative path "
                                           r"'\.\./\.\./etc/passwd' escapes the project's folder"):
        load_project(p)
    outside = tmp_path / "outside.sqlite"
    outside.write_bytes(b"")
    (p.parent / "link.sqlite").symlink_to(outside)
    with pytest.raises(ProjectError, match="escapes"):
        resolve_path("link.sqlite", p.parent)
    assert resolve_path("a/../b.sqlite", p.parent) == (p.parent / "b.sqlite").resolve()
    with pytest.raises(ProjectError, match="non-empty path"):
        resolve_path("", p.parent)


# ----------------------------------------------------------------------------- validation


def _write(tmp_path, doc, name="bad.sketchanim") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(doc) if not isinstance(doc, str) else doc, encoding="utf-8")
    return p


@pytest.mark.parametrize("mutate, pointer, message", [
    (lambda d: d["sequence"]["blocks"][1].__setitem__("to_frame", 2), r"\$\.sequence\.blocks\[1\]\.to_frame",
     r"must be >= from_frame \(5\), got 2"),
    (lambda d: d["sequence"]["blocks"][0].pop("start"), r"\$\.sequence\.blocks\[0\]\.start", "missing"),
    (lambda d: d["sequence"]["blocks"][0].pop("clip_id") and d["sequence"]["blocks"][0].pop("source"),
     r"\$\.sequence\.blocks\[0\]", "needs a clip_id or a source"),
    (lambda d: d["sequence"]["blocks"][1].__setitem__("duration", 0), r"\$\.sequence\.blocks\[1\]\.duration",
     "must be > 0"),
    (lambda d: d["sequence"]["blocks"][0].__setitem__("fps", 0), r"\$\.sequence\.blocks\[0\]\.fps", "must be > 0"),
    (lambda d: d["sequence"]["blocks"][0].__setitem__("n_source_frames", 40),
     r"\$\.sequence\.blocks\[0\]\.to_frame", "40 is past the clip's last frame 39"),
    (lambda d: d["sequence"]["blocks"][0].__setitem__("start", "soon"), r"\$\.sequence\.blocks\[0\]\.start",
     "must be a finite number"),
    (lambda d: d["sequence"]["blocks"][0].__setitem__("from_frame", True), r"\$\.sequence\.blocks\[0\]\.from_frame",
     "must be an integer"),
    (lambda d: d["sequence"].__setitem__("retrieved_only", "yes"), r"\$\.sequence\.retrieved_only",
     "must be true or false"),
    (lambda d: d["queries"][0]["matches"]["results"][1].__setitem__("score", 1.5),
     r"\$\.queries\[0\]\.matches\.results\[1\]\.score", r"must be in \[0, 1\]"),
    (lambda d: d["queries"][0]["matches"]["results"][1].__setitem__("score", 0.99),
     r"\$\.queries\[0\]\.matches\.results\[1\]\.score", "sorted by score"),
    (lambda d: d["queries"][0]["matches"]["results"][0].__setitem__("swap", "legs_and_arms"),
     r"\$\.queries\[0\]\.matches\.results\[0\]\.swap", "must be one of none, arms, legs, both"),
    (lambda d: d["queries"][0]["matches"].__setitem__("format", "sketchanim.matches/9"),
     r"\$\.queries\[0\]\.matches\.format", "expected 'sketchanim.matches/1'"),
    (lambda d: d["queries"][0].__setitem__("sketches", [0, 3]), r"\$\.queries\[0\]\.sketches\[1\]",
     r"sketch index 3 is out of range \(the project has 1 sketches\)"),
    (lambda d: d["sketches"][0]["strokes"][2].__setitem__("joint", "tail"), r"\$\.sketches\[0\]",
     r"stroke 2 \(motion\): unknown joint 'tail'"),
    (lambda d: d["edits"][2].__setitem__("op", ""), r"\$\.edits\[2\]\.op", "must be a non-empty string"),
    (lambda d: d["edits"][0].__setitem__("params", [1]), r"\$\.edits\[0\]\.params", "must be a JSON object"),
    (lambda d: d.__setitem__("settings", []), r"\$\.settings", "must be a JSON object, got a list"),
    (lambda d: d.__setitem__("database", {"sha256": "XYZ"}), r"\$\.database\.sha256", "64 lower-case hex"),
])
def test_bad_fields_are_named_by_file_and_json_path(tmp_path, mutate, pointer, message):
    doc = json.loads(json.dumps(_project().to_dict()))
    mutate(doc)
    p = _write(tmp_path, doc)
    with pytest.raises(ProjectError, match=rf"bad\.sketchanim: {pointer}: .*{message}") as info:
        load_project(p)
    assert info.value.file == str(p) and info.value.pointer is not None


def test_whole_file_problems(tmp_path):
    with pytest.raises(ProjectError, match=r"nope\.sketchanim: no such file"):
        load_project(tmp_path / "nope.sketchanim")
    with pytest.raises(ProjectError, match=r"line 2, column 1: not valid JSON"):
        load_project(_write(tmp_path, '{"format":\n}'))
    with pytest.raises(ProjectError, match="not a sketchanim project"):
        load_project(_write(tmp_path, [1, 2]))
    with pytest.raises(ProjectError, match=r"\$\.format: is 'sketchanim.sequence/1': not a sketchanim project"):
        load_project(_write(tmp_path, {"format": "sketchanim.sequence/1", "blocks": []}))
    bin_file = tmp_path / "bin.sketchanim"
    bin_file.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ProjectError, match="not UTF-8"):
        load_project(bin_file)


def test_future_versions_are_refused_clearly(tmp_path):
    doc = _project().to_dict()
    doc["format"] = "sketchanim.project/2"
    with pytest.raises(ProjectVersionError, match=r"future\.sketchanim: \$\.format: 'sketchanim.project/2' is "
                                                  r"not a version this sketchanim reads .*newer sketchanim"):
        load_project(_write(tmp_path, doc, "future.sketchanim"))


def test_minimal_document_has_defaults(tmp_path):
    p = load_project(_write(tmp_path, {"format": "sketchanim.project/1"}))
    assert p == Project()
    assert p.sequence() == {"format": "sketchanim.sequence/1", "blocks": [], "retrieved_only": False}


def test_unwritable_values_are_refused_before_writing(tmp_path):
    path = tmp_path / "p.sketchanim"
    with pytest.raises(ProjectError, match=r"p\.sketchanim: cannot be written as JSON"):
        save_project(path, _project(settings={"when": object()}))
    with pytest.raises(ProjectError, match="cannot be written as JSON"):
        save_project(path, _project(settings={"x": float("nan")}))
    assert not path.exists() and list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- atomic save


def test_failed_save_keeps_the_previous_file(tmp_path, monkeypatch):
    path = tmp_path / "p.sketchanim"
    save_project(path, _project())
    before = path.read_bytes()

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    with pytest.raises(OSError, match="No space"):
        save_project(path, _project(settings={"changed": True}))
    assert path.read_bytes() == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["p.sketchanim"]  # no temp file left


def test_save_fsyncs_file_and_folder(tmp_path, monkeypatch):
    synced = []
    real = os.fsync

    def spy(fd):
        synced.append(os.path.isdir(f"/proc/self/fd/{fd}") if os.path.exists("/proc/self/fd") else None)
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    save_project(tmp_path / "p.sketchanim", _project())
    assert len(synced) == 2
    if synced[0] is not None:
        assert synced == [False, True]  # the file's data, then the folder's entry


# ----------------------------------------------------------------------------- autosave and recovery


class _Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def test_autosaver_writes_when_dirty_and_due(tmp_path):
    path = tmp_path / "p.sketchanim"
    state = {"proj": _project()}
    clock = _Clock()
    saver = Autosaver(lambda: state["proj"], path, interval_s=30.0, clock=clock)
    assert saver.autosave_path == tmp_path / "p.sketchanim.autosave" == autosave_path(path)
    assert saver.maybe_save() is None  # clean: nothing to do
    saver.mark_dirty()
    clock.t += 10
    saver.mark_dirty()  # later changes do not push the deadline back
    clock.t += 19.9
    assert saver.maybe_save() is None and not saver.autosave_path.exists()
    clock.t += 0.2
    assert saver.maybe_save() == saver.autosave_path
    assert not saver.dirty and load_project(saver.autosave_path).blocks == tuple(BLOCKS)
    clock.t += 100
    assert saver.maybe_save() is None  # nothing changed since
    # The project file was never written: the autosave is what a crash leaves behind.
    assert recovery_available(path)
    assert recover(path).edits == tuple(EDITS)
    # An explicit save makes the autosave obsolete.
    save_project(path, state["proj"])
    saver.mark_saved()
    assert not recovery_available(path) and not saver.autosave_path.exists()


def test_autosave_older_than_project_is_not_offered(tmp_path):
    path = tmp_path / "p.sketchanim"
    a = autosave_path(path)
    a.write_text(json.dumps(_project().to_dict()))
    path.write_text(json.dumps(_project(settings={"newer": 1}).to_dict()))
    os.utime(a, ns=(10**18, 10**18 - 10**9))
    os.utime(path, ns=(10**18, 10**18))
    assert not recovery_available(path)
    os.utime(a, ns=(10**18, 10**18 + 10**9))
    assert recovery_available(path)
    with pytest.raises(ProjectError, match=r"q\.sketchanim\.autosave: no autosave to recover q\.sketchanim"):
        recover(tmp_path / "q.sketchanim")


def test_autosave_failure_is_kept_not_raised(tmp_path):
    clock = _Clock()
    folder = tmp_path / "gone"
    folder.mkdir()
    saver = Autosaver(_project, folder / "p.sketchanim", interval_s=5.0, clock=clock)
    saver.mark_dirty()
    clock.t += 6
    folder.rmdir()
    (tmp_path / "gone").write_text("a file where the folder was")
    assert saver.maybe_save() is None
    assert isinstance(saver.last_error, OSError) and saver.dirty
    (tmp_path / "gone").unlink()
    folder.mkdir()
    assert saver.maybe_save() is not None and saver.last_error is None


def test_untitled_project_autosaves_to_recovery_dir_and_moves_on_save_as(tmp_path):
    rec = tmp_path / "recovery"
    clock = _Clock()
    saver = Autosaver(lambda: _project(database=DatabaseRef(tmp_path / "lib.sqlite")), None,
                      interval_s=1.0, recovery_dir=rec, clock=clock)
    saver.mark_dirty()
    clock.t += 2
    written = saver.maybe_save()
    assert written is not None and written.parent == rec and written.name.startswith("untitled-")
    assert untitled_recoveries(rec) == [written]
    # No project folder: the database path is written absolute, and reads back.
    assert load_project(written).database.path == (tmp_path / "lib.sqlite").resolve()
    target = tmp_path / "named.sketchanim"
    save_project(target, saver._snapshot())
    saver.mark_saved(target)
    assert untitled_recoveries(rec) == [] and saver.autosave_path == autosave_path(target)


def test_default_recovery_dir_honours_data_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(tmp_path / "data"))
    assert pj.recovery_dir() == tmp_path / "data" / "recovery"
    assert Autosaver(Project).autosave_path.parent == tmp_path / "data" / "recovery"


def test_recovery_after_the_process_is_killed(tmp_path):
    """A real session: save, edit, autosave, keep editing, then SIGKILL; the next session sees
    the autosave and recovers the autosaved edits."""
    path = tmp_path / "crash.sketchanim"
    script = textwrap.dedent(f"""
        import os, signal, sys
        from sketchanim.core.timeline import Block
        from sketchanim.storage.project import Autosaver, Project, RecordingHistory, save_project
        path = {str(path)!r}
        h = RecordingHistory()
        snapshot = lambda: Project().with_timeline(h.current, h.edits)
        save_project(path, snapshot())
        t = [0.0]
        saver = Autosaver(snapshot, path, interval_s=10.0, clock=lambda: t[0])
        h.do("add", Block(0, 9, 0.0, 30.0, clip_id=1))
        h.do("rotate", 0, 45.0)
        saver.mark_dirty()
        t[0] = 11.0
        assert saver.maybe_save() is not None
        h.do("remove", 0)  # not yet autosaved
        saver.mark_dirty()
        sys.stdout.write("ready\\n"); sys.stdout.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert proc.stdout == "ready\n"
    assert load_project(path).edits == ()
    assert recovery_available(path)
    got = recover(path)
    assert [e["op"] for e in got.edits] == ["add", "rotate"]
    assert got.history().current == got.timeline() and got.timeline()[0].yaw_deg == 45.0
    assert not [q for q in tmp_path.iterdir() if q.suffix == ".tmp"]


def test_editor_fields_and_negative_start_are_accepted(tmp_path):
    block = {"clip_id": 3, "from_frame": 2, "to_frame": 9, "start": -0.5, "fps": 120.0,
             "n_source_frames": 10, "match_frame": 4}
    path = tmp_path / "p.sketchanim"
    save_project(path, Project(blocks=(block,)))
    assert load_project(path).blocks == (block,)


# ----------------------------------------------------------------------------- timeline and edit log


def _blocks():
    from sketchanim.core.timeline import Block

    a = Block(0, 59, 0.0, 30.0, clip_id=2, source="starter:walk", n_source_frames=79, info={"match_frame": 12})
    b = Block(10, 40, 2.0, 120.0, clip_id=5, source="cmu/02_01.amc", n_source_frames=343)
    return a, b


def test_recorded_history_replays_to_the_same_timeline_and_undo_states(tmp_path):
    import numpy as np

    from sketchanim.storage.project import RecordingHistory

    a, b = _blocks()
    h = RecordingHistory()
    h.do("add", a)
    h.do("append", b)
    h.do("trim_start", 1, 15)
    h.do("rotate", 1, 30.0, relative=True)
    h.do("resample", 0, 2.5, label="stretch")
    h.do("set_info", 0, {"match_frame": np.int64(14), "curve": np.array([0.5, 1.0])})
    h.undo()
    h.undo()
    h.redo()
    h.do("move", 1, 3.25)
    h.do("trim_end", 1, 35)
    h.undo()  # leaves one redo state
    path = tmp_path / "edits.sketchanim"
    save_project(path, Project().with_timeline(h.current, h.edits))
    back = load_project(path)
    assert back.timeline() == h.current  # blocks rebuilt without a database
    g = back.history()
    assert g.current == h.current and g.edits == back.edits
    assert (g.can_undo, g.can_redo, g.undo_label, g.redo_label) == (h.can_undo, h.can_redo, h.undo_label, h.redo_label)
    g.redo()
    h.redo()
    assert g.current == h.current and g.current[1].to_frame == 35
    while h.can_undo:
        h.undo()
        g.undo()
        assert g.current == h.current
    assert g.current.blocks == ()
    # The sequence the project exports is the saved timeline's.
    seq = back.sequence()
    assert [bl["from_frame"] for bl in seq["blocks"]] == [0, 15] and seq["blocks"][1]["yaw_deg"] == 30.0


def test_history_started_from_a_timeline_and_pushes_replay(tmp_path):
    from sketchanim.core.timeline import Timeline
    from sketchanim.storage.project import RecordingHistory

    a, b = _blocks()
    h = RecordingHistory(Timeline((a,)))
    h.push(h.current.add(b).with_retrieved_only(True), "paste")
    g = RecordingHistory.replay(h.edits)
    assert g.current == h.current and g.current.retrieved_only and g.undo_label == "paste"
    g.undo()
    assert g.current == Timeline((a,)) and not g.can_undo


def test_bad_edit_logs_are_named_by_json_path(tmp_path):
    a, _ = _blocks()
    from sketchanim.storage.project import block_to_dict, edit_record

    doc = Project().to_dict()
    doc["edits"] = [edit_record("add", a), {"op": "remove", "params": {"args": [3]}}]
    with pytest.raises(ProjectError, match=r"log\.sketchanim: \$\.edits\[1\]: remove cannot be replayed: no block 3"):
        load_project(_write(tmp_path, doc, "log.sketchanim")).history(file="log.sketchanim")
    doc["edits"] = [{"op": "explode", "params": {}}]
    with pytest.raises(ProjectError, match=r"\$\.edits\[0\]\.op: unknown timeline operation 'explode'"):
        Project.from_dict(doc).history()
    bad = block_to_dict(a)
    bad.pop("fps")
    doc["edits"] = [{"op": "add", "params": {"args": [{"sketchanim.block": bad}]}}]
    with pytest.raises(ProjectError, match=r"\$\.edits\[0\]\.params\.args\[0\]\.sketchanim\.block\.fps: missing"):
        Project.from_dict(doc).history()
    doc = Project().to_dict()
    doc["sequence"]["blocks"] = [{"clip_id": 1, "from_frame": 0, "to_frame": 3, "start": 0.0}]
    with pytest.raises(ProjectError, match=r"\$\.sequence\.blocks\[0\]\.fps: missing"):
        Project.from_dict(doc).timeline()


def test_block_info_is_written_beside_the_fields_as_storage_sequence_does(tmp_path, small_db):
    from sketchanim.core.timeline import Timeline
    from sketchanim.storage.project import block_to_dict
    from sketchanim.storage.sequence import timeline_from_document

    a, _ = _blocks()
    d = block_to_dict(a)
    assert d["match_frame"] == 12 and "info" not in d and d["fps"] == 30.0 and d["n_source_frames"] == 79
    with Database.open(small_db, create=False) as db:
        clip = db.clips()[0]
    a2 = type(a)(0, 20, 0.0, clip.fps, clip_id=clip.id, source=clip.source, n_source_frames=clip.n_frames,
                 info={"match_frame": 7, "chosen_by": {"sketches": [0]}})
    proj = Project().with_timeline(Timeline((a2,)))
    with Database.open(small_db, create=False) as db:
        via_db = timeline_from_document(proj.sequence(), db)
    mine = proj.timeline()[0]
    theirs = via_db[0]
    for attr in ("from_frame", "to_frame", "start", "fps", "clip_id", "source", "duration", "yaw_deg",
                 "n_source_frames"):
        assert getattr(theirs, attr) == getattr(mine, attr), attr
    # storage.sequence takes n_source_frames from the database and (as of writing) also keeps the
    # project's copy as an info entry; every other info entry comes through unchanged.
    info = {k: v for k, v in theirs.info.items() if k != "n_source_frames"}
    assert info == dict(mine.info) == {"match_frame": 7, "chosen_by": {"sketches": [0]}}
