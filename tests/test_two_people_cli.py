"""Issue 18's "Must show" on the command line: a two-character reconstruction from the shared CMU
data, run as a user runs it (``python -m sketchanim ...`` in subprocesses).

The scene is ``tests/_two_people.py``'s: two takes (``02/02_01.amc`` as A from 0 s,
``16/16_15.amc`` as B from 0.5 s), B placed 1.2 m in front of A facing it (``relative_to``), the
two walking toward each other into a contact; measured pelvis to pelvis (0.3 m) and between
their nearest joints (0.1 m). From its sequence file:

- ``export --out scene.glb``: the Khronos glTF validator reports 0 errors; Blender's own glTF
  importer (headless) finds exactly two armatures, A and B, each with the 18 canonical bones,
  whose joints stand where the characters' BVHs put them;
- ``export --out A.bvh --character A`` (and B) and ``report --out scene.json``: each BVH has
  its character's provenance frames at its fps; every ``retrieved`` frame of the provenance is
  the source frame it names, read afresh from the shared file with the importer's reader
  (:func:`sketchanim.storage.loader.load_clip`), only moved and turned: one turn about +Y and
  one move per block, fitted here by least squares to the BVH that the report's own export
  command (``characters[].export.command``, ``--bone-lengths own``) rebuilds, leaves every
  joint of every retrieved frame within 1 mm, and agrees with the report's ``deviation_mm``;
  the default export (``common`` bone lengths) is as far from those placed source frames as
  the report's ``deviation_mm.common`` says;
- the report's contact intervals (scene frames) agree within one frame with the runs under the
  threshold of distances computed here with plain numpy from the joints of the two BVHs the
  report's export commands rebuild (the composition it measured), on the scene clock;
- the same scene as a project file exports the same ``.glb`` bytes and verifies (exit 0);
  after one byte is appended to B's source (a copy, imported from there), ``verify`` exits 3
  with the problem named for B.

Blender and the validator are optional (skipped with the reason); ``SKETCHANIM_REQUIRE_BLENDER=1``
and ``SKETCHANIM_REQUIRE_GLTF_VALIDATOR=1`` turn those skips into failures.
"""

from __future__ import annotations

import hashlib
import json
import math
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import _blender
import numpy as np
import pytest
from _gltf_checks import khronos_validate
from _two_people import (
    B_START_S,
    DISTANCE_M,
    FILES,
    INTERACTIONS,
    build_two_people,
    two_people_document,
)
from sketchanim.core.skeleton import CANONICAL_NAMES, world_positions
from sketchanim.storage.bvh import read_bvh

REPO = Path(__file__).resolve().parents[1]
TOL_M = 1e-3
PELVIS = CANONICAL_NAMES.index("pelvis")


def _cli(*args, cwd=None) -> subprocess.CompletedProcess:
    """``python -m sketchanim ARGS`` in a subprocess; never a traceback."""
    proc = subprocess.run([sys.executable, "-m", "sketchanim", *map(str, args)], capture_output=True, text=True,
                          check=False, timeout=300, cwd=cwd or REPO)
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    return proc


def _ok(*args, cwd=None) -> list[str]:
    """The stdout lines of a command that must exit 0 and print nothing on stderr."""
    proc = _cli(*args, cwd=cwd)
    assert proc.returncode == 0 and proc.stderr == "", (proc.returncode, proc.stdout, proc.stderr)
    return proc.stdout.splitlines()


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The database and the sequence file of the two-people scene, then every command's output
    (each command run once): ``SimpleNamespace`` of paths, stdout lines and the report."""
    folder = tmp_path_factory.mktemp("two_people_cli")
    db, seq = build_two_people(folder)
    out = folder / "out"
    out.mkdir()
    ns = SimpleNamespace(folder=folder, db=db, seq=seq, out=out, glb=out / "scene.glb",
                         bvh={n: out / f"{n}.bvh" for n in ("A", "B")}, report_path=out / "scene.json")
    ns.glb_lines = _ok("export", seq, "--db", db, "--out", ns.glb)
    ns.bvh_lines = {n: _ok("export", seq, "--db", db, "--out", p, "--character", n) for n, p in ns.bvh.items()}
    ns.report_lines = _ok("report", seq, "--db", db, "--out", ns.report_path)
    ns.report = json.loads(ns.report_path.read_text(encoding="utf-8"))
    ns.chars = {c["name"]: c for c in ns.report["characters"]}
    # every character's BVH rebuilt with the command the report states for it, run as printed
    rebuilt = out / "rebuilt"
    rebuilt.mkdir()
    ns.rebuilt = {}
    for name, c in ns.chars.items():
        argv = shlex.split(c["export"]["command"])
        assert argv[0] == "sketchanim" and argv[argv.index("--character") + 1] == name, argv
        _ok(*argv[1:], cwd=rebuilt)
        ns.rebuilt[name] = rebuilt / argv[argv.index("--out") + 1]
    return ns


def _bvh_positions(path: Path) -> tuple[np.ndarray, object]:
    """``(joint world positions [F, 18, 3] metres, BvhDocument)`` of a metre BVH, read back."""
    doc = read_bvh(path)
    assert doc.skeleton.names == CANONICAL_NAMES
    return world_positions(doc.motion), doc


# ----------------------------------------------------------------------------- the scene file


def test_the_sequence_is_two_takes_b_placed_relative_to_a(scene, mocap):
    doc = json.loads(scene.seq.read_text())
    a, b = doc["characters"]
    assert (a["name"], b["name"]) == ("A", "B") and "blocks" not in doc
    assert a["blocks"][0]["clip_id"] != b["blocks"][0]["clip_id"]
    assert b["blocks"][0]["start"] == B_START_S
    assert b["placements"] == [{"block": 0, "relative_to": {"character": "A", "distance_m": DISTANCE_M,
                                                            "bearing_deg": 0.0, "facing": "toward"}}]
    assert doc["interactions"] == [dict(i) for i in INTERACTIONS]
    # the report names the two shared files, one per character, unchanged since import
    srcs = scene.report["sources"]
    assert [Path(s["abs_path"]).resolve() for s in srcs.values()] == [(mocap / f).resolve() for f in FILES]
    assert all(s["verified"] and s["sha256_now"] == s["sha256"] for s in srcs.values())
    assert [s["characters"] for s in srcs.values()] == [["A"], ["B"]]


# ----------------------------------------------------------------------------- the .glb


def test_glb_export_lines_and_the_khronos_validator(scene):
    out = scene.glb
    assert scene.glb_lines[0] == f"{out}: A: 343 frames at 120 fps from 1 blocks (343 retrieved), from 0.000 s"
    assert scene.glb_lines[2] == f"{out}: B: 471 frames at 120 fps from 1 blocks (471 retrieved), from 0.500 s"
    assert scene.glb_lines[4] == f"{out}: glTF of 2 characters (A, B): 531 scene frames at 120 fps from 0.000 s"
    assert scene.glb_lines[1].startswith(f"{out}: A: bone lengths: common")
    assert scene.glb_lines[3].startswith(f"{out}: B: bone lengths: common")
    assert len(scene.glb_lines) == 5 and scene.glb.read_bytes()[:4] == b"glTF"
    (report,) = khronos_validate([out])
    issues = report["issues"]
    print(f"glTF validator {report.get('validatorVersion')}: {issues['numErrors']} errors, "
          f"{issues['numWarnings']} warnings, {issues['numInfos']} infos")
    assert issues["numErrors"] == 0, issues["messages"]
    assert report["info"]["animationCount"] == 1 and report["info"]["hasSkins"]


blender = _blender.blender  # the fixture


def _to_ours(b: np.ndarray) -> np.ndarray:
    """Blender world (Z up) back to glTF axes (Y up): ``(x, y, z) -> (x, z, -y)``."""
    return np.stack([b[..., 0], b[..., 2], -b[..., 1]], axis=-1)


def _character_frame(c: dict, clock: dict, k: int) -> int:
    """The frame of character ``c`` (report entry) nearest scene frame ``k``, clamped to its frames."""
    i = round((clock["start_s"] + k / clock["fps"] - c["start_s"]) * c["fps"])
    return min(max(int(i), 0), c["frames"] - 1)


def test_blender_opens_the_glb_as_two_armatures_a_and_b(scene, blender, tmp_path):
    clock = scene.report["scene_clock"]
    # B enters; the pelvis contact's closest approach; A's last frame; B's last frame
    frames = (0, 60, scene.report["interactions"][0]["min_frame"], 342, clock["frames"] - 1)
    doc = _blender.glb_armatures(blender, scene.glb, tmp_path / "blender.json", clock["fps"], frames)
    assert sorted(doc["armatures"]) == ["A", "B"], doc["armatures"].keys()
    for name, bones in doc["armatures"].items():
        assert len(bones) == 18 and sorted(bones) == sorted(CANONICAL_NAMES), (name, bones)
        assert doc["actions"][name] is not None
    # each armature's joints are where that character's BVH (the same composition) has them
    worst = 0.0
    for name in ("A", "B"):
        want, _ = _bvh_positions(scene.bvh[name])
        for k in frames:
            got = _to_ours(np.array([doc["frames"][str(k)][name][j] for j in CANONICAL_NAMES]))
            c = scene.chars[name]
            i = round((clock["start_s"] + k / clock["fps"] - c["start_s"]) * c["fps"])
            # outside its span a character is absent in the .glb: root scale 0, every joint at the origin
            target = want[i] if 0 <= i < c["frames"] else np.zeros_like(want[0])
            err = np.linalg.norm(got - target, axis=-1)
            worst = max(worst, float(err.max()))
            assert err.max() < TOL_M, (name, k, CANONICAL_NAMES[int(np.argmax(err))], err.max())
    print(f"Blender {doc['blender']}: armatures {sorted(doc['armatures'])}, max joint error against the BVHs "
          f"{worst * 1e3:.4f} mm at scene frames {frames}")


# ----------------------------------------------------------------------------- BVH and provenance


def _fit_turn_and_move(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The turn about +Y and the move ``(R [3, 3], t [3])`` taking points ``src [N, 3]`` nearest
    to ``dst [N, 3]`` (least squares): ``dst ~ src @ R.T + t``."""
    ps, qs = src.mean(axis=0), dst.mean(axis=0)
    p, q = src - ps, dst - qs
    # R_y(a) p = (c px + s pz, py, -s px + c pz); q . R p = c (qx px + qz pz) + s (qx pz - qz px) + const
    a = math.atan2(float(np.sum(q[:, 0] * p[:, 2] - q[:, 2] * p[:, 0])), float(np.sum(q[:, 0] * p[:, 0] + q[:, 2] * p[:, 2])))
    c, s = math.cos(a), math.sin(a)
    r = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return r, qs - r @ ps


def _sources_afresh(scene) -> dict:
    """``{source key: positions [F, 18, 3]}`` of every source the report names, read from its file
    again with the importer's reader, after checking the file is the one the report hashed."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.loader import load_clip

    with Database.open(scene.db, read_only=True) as db:
        units = db.skeleton_units()
    out = {}
    for key, s in scene.report["sources"].items():
        path = Path(s["abs_path"])
        assert hashlib.sha256(path.read_bytes()).hexdigest() == s["sha256"]
        out[key] = load_clip(path, skeleton_units=units).positions
    return out


def test_each_characters_bvh_is_its_provenance(scene):
    report = scene.report
    assert scene.report_lines[0] == (f"{scene.report_path}: 2 characters, 531 scene frames, 2 interactions with "
                                     f"{sum(len(i['contacts']) for i in report['interactions'])} contacts; audit log "
                                     "none (a sequence file)")
    assert report["verification"]["ok"] and list(scene.chars) == ["A", "B"]
    sources = _sources_afresh(scene)
    for name, c in scene.chars.items():
        assert scene.bvh_lines[name][-1] == f"{scene.bvh[name]}: BVH of character {name} (of A, B)"
        start = f"{scene.bvh[name]}: {name}: {c['frames']} frames at {c['fps']:g} fps from 1 blocks"
        assert scene.bvh_lines[name][0].startswith(start) and scene.bvh_lines[name][0].endswith(f"from {c['start_s']:.3f} s")
        rebuilt, rdoc = _bvh_positions(scene.rebuilt[name])
        default, ddoc = _bvh_positions(scene.bvh[name])
        assert hashlib.sha256(scene.rebuilt[name].read_bytes()).hexdigest() == c["export"]["bvh_sha256"]
        pf = c["per_frame"]
        for doc in (rdoc, ddoc):
            assert doc.n_frames == len(pf) == c["frames"]
            assert doc.frame_time == pytest.approx(1.0 / c["fps"], rel=1e-6)
        assert [e["i"] for e in pf] == list(range(len(pf)))
        retrieved = [e for e in pf if e["kind"] == "retrieved"]
        assert len(retrieved) == len(pf)  # one whole take each: nothing blended or synthesised
        devs = [b["deviation_mm"] for b in report["blocks"] if b["character"] == name]
        for k, dev in enumerate(devs):
            frames = [e for e in retrieved if e["block"] == k]
            assert len({e["source"] for e in frames}) == 1
            src = sources[frames[0]["source"]][[e["frame"] for e in frames]]  # [n, 18, 3]
            comp = np.array([e["i"] for e in frames])
            # one turn about +Y and one move for the whole block: the source frame only moved and turned
            r, t = _fit_turn_and_move(src.reshape(-1, 3), rebuilt[comp].reshape(-1, 3))
            placed = src @ r.T + t
            err = np.linalg.norm(placed - rebuilt[comp], axis=-1) * 1000.0  # [n, 18] mm
            worst = np.unravel_index(int(np.argmax(err)), err.shape)
            print(f"{name} block {k}: {len(frames)} retrieved frames, own bone lengths: max {err.max():.5f} mm "
                  f"(report {dev['max']:.5f}), turned {math.degrees(math.atan2(r[0, 2], r[0, 0])):.2f} deg")
            assert err.max() < 1.0, f"{name} frame {comp[worst[0]]} {CANONICAL_NAMES[worst[1]]}: {err.max():.3f} mm"
            assert dev["bone_lengths"] == "own" and dev["frames"] == len(frames) and dev["max"] < 1.0
            assert abs(err.max() - dev["max"]) < 0.01 and abs(np.median(err) - dev["median"]) < 0.01
            # not vacuous: one frame off is far more than 1 mm
            shifted = np.linalg.norm(placed[1:] - rebuilt[comp][:-1], axis=-1).max() * 1000.0
            assert shifted > 5.0, shifted
            # the default export (common bone lengths) is as far from them as the report says
            common = np.linalg.norm(placed - default[comp], axis=-1) * 1000.0
            print(f"{name} block {k}: common bone lengths: median {np.median(common):.3f} mm, max {common.max():.3f} mm "
                  f"(report {dev['common']['median']:.3f}, {dev['common']['max']:.3f})")
            assert abs(common.max() - dev["common"]["max"]) < 0.05
            assert abs(np.median(common) - dev["common"]["median"]) < 0.05
            assert np.abs(default[comp][:, PELVIS] - rebuilt[comp][:, PELVIS]).max() < 1e-5  # same root


def _heading_deg(doc, frame: int) -> float:
    """Where the BVH's root rotation turns +Z, degrees about +Y (0: +Z, 90: +X)."""
    from scipy.spatial.transform import Rotation

    w, x, y, z = doc.motion.rotations[frame, 0]
    f = Rotation.from_quat([x, y, z, w]).apply([0.0, 0.0, 1.0])
    return math.degrees(math.atan2(f[0], f[2]))


def test_b_enters_in_front_of_a_facing_it(scene):
    """B's first frame: 1.2 m in front of A's root at that scene time (A's heading), facing A."""
    clock = scene.report["scene_clock"]
    a_pos, a_doc = _bvh_positions(scene.rebuilt["A"])
    b_pos, b_doc = _bvh_positions(scene.rebuilt["B"])
    k = round((scene.chars["B"]["start_s"] - clock["start_s"]) * clock["fps"])
    ia = _character_frame(scene.chars["A"], clock, k)
    assert (k, ia) == (60, 60)
    h = math.radians(_heading_deg(a_doc, ia))
    want = a_pos[ia, PELVIS, [0, 2]] + DISTANCE_M * np.array([math.sin(h), math.cos(h)])
    np.testing.assert_allclose(b_pos[0, PELVIS, [0, 2]], want, atol=TOL_M)
    to_a = a_pos[ia, PELVIS, [0, 2]] - b_pos[0, PELVIS, [0, 2]]
    toward = math.degrees(math.atan2(to_a[0], to_a[1]))
    assert abs((_heading_deg(b_doc, 0) - toward + 180.0) % 360.0 - 180.0) < 0.1


# ----------------------------------------------------------------------------- contacts


def _on_scene_clock(pos: np.ndarray, c: dict, times: np.ndarray) -> np.ndarray:
    """Joint positions ``[T, 18, 3]`` of character ``c`` (its BVH's ``pos``) at scene ``times``:
    linear between its frames, NaN where it is not in the scene."""
    f = (times - c["start_s"]) * c["fps"]
    n = len(pos)
    fc = np.clip(f, 0.0, n - 1)
    lo = np.floor(fc).astype(int)
    hi = np.minimum(lo + 1, n - 1)
    w = (fc - lo)[:, None, None]
    out = pos[lo] * (1.0 - w) + pos[hi] * w
    out[(f < -1e-6) | (f > n - 1 + 1e-6)] = np.nan
    return out


def _runs_under(d: np.ndarray, threshold: float) -> list[tuple[int, int]]:
    with np.errstate(invalid="ignore"):
        under = np.concatenate([[False], d < threshold, [False]])
    change = np.flatnonzero(under[1:] != under[:-1])
    return [(int(a), int(b) - 1) for a, b in zip(change[0::2], change[1::2])]


def test_report_contacts_agree_with_distances_from_the_bvhs(scene):
    report = scene.report
    clock = report["scene_clock"]
    times = clock["start_s"] + np.arange(clock["frames"]) / clock["fps"]
    ends = [c["start_s"] + (c["frames"] - 1) / c["fps"] for c in scene.chars.values()]
    assert clock["frames"] == math.floor((max(ends) - clock["start_s"]) * clock["fps"] + 1e-6) + 1 == 531
    pa = _on_scene_clock(_bvh_positions(scene.rebuilt["A"])[0], scene.chars["A"], times)
    pb = _on_scene_clock(_bvh_positions(scene.rebuilt["B"])[0], scene.chars["B"], times)
    assert len(report["interactions"]) == len(INTERACTIONS)
    for spec, inter in zip(INTERACTIONS, report["interactions"]):
        assert {k: inter[k] for k in spec} == spec
        if spec["joint_a"] == "any":
            d = np.linalg.norm(pa[:, :, None, :] - pb[:, None, :, :], axis=-1).min(axis=(1, 2))  # 18 x 18 pairs
        else:
            ja, jb = CANONICAL_NAMES.index(spec["joint_a"]), CANONICAL_NAMES.index(spec["joint_b"])
            d = np.linalg.norm(pa[:, ja] - pb[:, jb], axis=-1)
        mine = _runs_under(d, spec["threshold_m"])
        theirs = [tuple(c["frames"]) for c in inter["contacts"]]
        print(f"{spec['label']}: contacts (scene frames) report {theirs}, from the BVHs {mine}; "
              f"closest {np.nanmin(d):.4f} m at frame {int(np.nanargmin(d))} (report {inter['min_distance_m']} "
              f"at {inter['min_frame']})")
        assert theirs, f"{spec['label']}: the report has no contact"
        assert len(mine) == len(theirs), (mine, theirs)
        for (a0, a1), (b0, b1), c in zip(mine, theirs, inter["contacts"]):
            assert abs(a0 - b0) <= 1 and abs(a1 - b1) <= 1, (mine, theirs)
            assert c["start_s"] == pytest.approx(clock["start_s"] + b0 / clock["fps"], abs=1e-6)
            assert c["end_s"] == pytest.approx(clock["start_s"] + b1 / clock["fps"], abs=1e-6)
            assert np.nanmin(d[a0:a1 + 1]) == pytest.approx(c["min_distance_m"], abs=TOL_M)
        # a distance only while both are in the scene: from B's entry (frame 60) to A's last frame (342)
        assert np.isnan(d[:60]).all() and np.isfinite(d[60:343]).all() and np.isnan(d[343:]).all()
    # an approach: pelvis to pelvis from about 1.2 m when B enters, closing, to the contact
    d = np.linalg.norm(pa[:, PELVIS] - pb[:, PELVIS], axis=-1)
    first = report["interactions"][0]["contacts"][0]["frames"][0]
    assert 1.1 < d[60] < 1.3 and d[first] < 0.3
    assert (np.diff(d[60:first + 1]) < 0).all()
    assert report["interactions"][0]["max_closing_speed_m_s"] > 1.0


# ----------------------------------------------------------------------------- the project form


def _project(path: Path, db: Path, doc: dict) -> Path:
    """A two-character project of the scene ``doc`` (a sequence document of ``db``'s clips):
    each character's blocks and its ``settings.scene.placements`` (B's relative to A), the
    interactions in the shared settings, saved with its audit log."""
    from sketchanim.storage.audit import save_project_logged
    from sketchanim.storage.cast import Character, is_several, with_characters
    from sketchanim.storage.project import DatabaseRef, Project, load_project

    people = []
    for ch in doc["characters"]:
        settings = {"scene": {"placements": ch["placements"]}} if "placements" in ch else {}
        people.append(Character(ch["name"], ch["colour"], Project(blocks=tuple(ch["blocks"]), settings=settings)))
    base = Project(database=DatabaseRef.of(db), settings={"interactions": [dict(i) for i in doc["interactions"]]})
    saved, _ = save_project_logged(path, with_characters(base, people))
    assert is_several(load_project(saved))
    return saved


def test_the_project_form_exports_the_same_glb_and_verifies(scene):
    pp = _project(scene.folder / "two.sketchanim", scene.db, json.loads(scene.seq.read_text()))
    text = json.loads(pp.read_text())
    assert [c["name"] for c in text["characters"]] == ["A", "B"] and text["sequence"]["characters"]
    assert text["characters"][1]["settings"]["scene"]["placements"][0]["relative_to"]["character"] == "A"
    glb = scene.out / "project.glb"
    lines = _ok("export", pp, "--out", glb)  # no --db: the project's
    assert glb.read_bytes() == scene.glb.read_bytes()
    assert [line.replace(str(glb), "OUT") for line in lines] == [line.replace(str(scene.glb), "OUT")
                                                                 for line in scene.glb_lines]
    lines = _ok("verify", pp, "--db", scene.db)
    assert lines[0].startswith(f"{pp.resolve()}: verified")
    assert "character A: sources s1; verified" in lines and "character B: sources s2; verified" in lines


def test_verify_names_b_when_its_source_copy_changes(scene, mocap, tmp_path):
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    copies = []
    for rel in FILES:
        dst = tmp_path / "mocap" / rel
        dst.parent.mkdir(parents=True)
        shutil.copy2(mocap / rel, dst)
        for asf in (mocap / rel).parent.glob("*.asf"):
            shutil.copy2(asf, dst.parent / asf.name)
        copies.append(dst)
    db = tmp_path / "copies.sqlite"
    with Database.open(db) as opened:
        assert import_paths(opened, copies, jobs=1, progress=False).ok
        ids = {Path(c.source).resolve(): c.id for c in opened.clips()}
    doc = two_people_document(scene.db)
    for ch, path in zip(doc["characters"], copies):
        ch["blocks"][0]["clip_id"] = ids[path.resolve()]
    pp = _project(tmp_path / "copies.sketchanim", db, doc)
    lines = _ok("verify", pp, "--db", db)
    assert lines[0].startswith(f"{pp.resolve()}: verified")
    with open(copies[1], "ab") as f:  # B's take
        f.write(b"\n")
    proc = _cli("verify", pp, "--db", db)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    problems = [line.strip()[len("problem: "):] for line in lines if line.strip().startswith("problem: ")]
    assert problems and all(p.startswith("B: ") for p in problems), problems
    assert any(p.startswith(f"B: s2: {copies[1].resolve()} changed since import") for p in problems), problems
    assert "character A: sources s1; verified" in lines and "character B: sources s2; 1 problem" in lines
    assert lines[0].startswith(f"{pp.resolve()}: verification FAILED")
