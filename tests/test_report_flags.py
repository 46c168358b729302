"""The report's flags (FORMATS.md Provenance ``flags[]``) on real compositions of the shared CMU
data: a 7-frame walk->run blend whose hands outrun both inputs, two blocks end to end (a hard
cut), a long gap, a gap a placement stretches past any walk, and clean compositions with none;
the HTML lists them first and links each to its frames and to the speed plot."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from _three_blocks import build_three_blocks
from sketchanim.core.compose import BlockPlacement, compose
from sketchanim.core.skeleton import CANONICAL_NAMES, Motion, forward_kinematics
from sketchanim.storage.db import Database
from sketchanim.storage.sequence import clip_motions, timeline_from_document

from sketchanim.cli import main
from sketchanim.report import build_report, render_html
from sketchanim.report.flags import (
    JOINT_CEILING_M_S,
    NEIGHBOURHOOD_S,
    SPEED_MARGIN_M_S,
    SPEED_RATIO,
    flags,
    joint_speeds,
)

WALK, RUN = "cmu-asfamc/02/02_01.amc", "cmu-asfamc/09/09_06.amc"  # both 120 fps


@pytest.fixture(scope="module")
def lib(mocap, tmp_path_factory):
    from sketchanim.storage.importer import import_paths

    folder = tmp_path_factory.mktemp("flags-lib")
    path = folder / "lib.sqlite"
    with Database.open(path) as db:
        rep = import_paths(db, [mocap / WALK, mocap / RUN], jobs=1, progress=False)
        assert rep.ok, [o.reason for o in rep.failed]
        ids = {c.source.rsplit("/", 1)[-1]: c.id for c in db.clips()}
    return path, ids["02_01.amc"], ids["09_06.amc"]


def _sequence(folder, name, blocks) -> str:
    p = folder / name
    p.write_text(json.dumps({"format": "sketchanim.sequence/1", "blocks": blocks}))
    return str(p)


def _walk_run_blend(walk, run):
    # walk frames 100-220 (1.008 s), the run starting 7 frames before the walk ends: a 7-frame blend
    return [{"clip_id": walk, "from_frame": 100, "to_frame": 220, "start": 0.0},
            {"clip_id": run, "from_frame": 20, "to_frame": 120, "start": (121 - 7) / 120}]


SPEED_MSG = re.compile(r"^(\w+) (\d+\.\d) m/s in a blend \(frame (\d+)\); inputs at most (\d+\.\d) m/s")


def test_walk_to_run_blend_flags_a_hand_faster_than_its_inputs(lib, tmp_path):
    db, walk, run = lib
    # on one skeleton (export's default), as a walk->run blend is usually exported
    rep = build_report(_sequence(tmp_path, "blend.json", _walk_run_blend(walk, run)), db, render=False,
                       bone_lengths="common")
    doc = rep.document
    assert [j["kind"] for j in doc["joins"]] == ["overlap"] and doc["joins"][0]["frames"] == [114, 120]
    fl = doc["flags"]
    assert [f["kind"] for f in fl] == ["speed"], fl  # one flag for the blend, nothing else
    f = fl[0]
    assert set(f) == {"frames", "kind", "message"}
    assert 114 <= f["frames"][0] <= f["frames"][1] <= 120
    m = SPEED_MSG.match(f["message"])
    assert m, f["message"]
    joint, v, peak, top = m.group(1), float(m.group(2)), int(m.group(3)), float(m.group(4))
    assert joint in ("l_hand", "r_hand") and "l_hand" in f["message"] and "r_hand" in f["message"]
    assert v > SPEED_RATIO * top and v - top > SPEED_MARGIN_M_S
    # The printed speed is the composed joint's, and the inputs' figure covers every source
    # frame the blend was made from, each clip read at its own rate (120 fps).
    j = CANONICAL_NAMES.index(joint)
    sp = joint_speeds(rep.composed.positions, 120.0)
    assert sp[peak, j] == pytest.approx(v, abs=0.051)
    assert sp[peak, j] == pytest.approx(sp[114:121, j].max())
    with Database.open(db, create=False) as d:
        tl = timeline_from_document({"format": "sketchanim.sequence/1", "blocks": _walk_run_blend(walk, run)}, d)
        motions = clip_motions(tl, d)
    skel = rep.composed.motion.skeleton
    used = {"s1": range(214, 221), "s2": range(20, 27)}  # walk frames 214-220, run frames 20-26
    tops = []
    for key, cid in (("s1", walk), ("s2", run)):
        mo = motions[cid]
        leg = lambda sk: sk.rest_positions()[0, 1] - min(sk.rest_positions()[14, 1], sk.rest_positions()[17, 1])
        posed = Motion(skel, mo.rotations, mo.root_positions * (leg(skel) / leg(mo.skeleton)), mo.fps)
        src = joint_speeds(forward_kinematics(posed)[1], mo.fps)[:, j]
        r = round(NEIGHBOURHOOD_S * mo.fps)
        near = src[max(0, used[key][0] - r):used[key][-1] + r + 1].max()
        assert top + 0.05 >= near >= src[list(used[key])].max()
        tops.append(near)
    assert max(tops) == pytest.approx(top, abs=0.051)  # the larger of the two neighbourhoods


def test_blocks_end_to_end_flag_a_hard_cut_with_its_jump(lib, tmp_path):
    db, walk, run = lib
    blocks = [{"clip_id": walk, "from_frame": 100, "to_frame": 220, "start": 0.0},
              {"clip_id": run, "from_frame": 20, "to_frame": 120, "start": 121 / 120}]
    out = tmp_path / "cut.json"
    assert main(["report", _sequence(tmp_path, "cut-seq.json", blocks), "--db", str(db), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    cuts = [f for f in doc["flags"] if f["kind"] == "cut"]
    assert len(cuts) == 1 and cuts[0]["frames"] == [120, 121]
    m = re.match(r"hard cut between block 0 and block 1 \(frames 120–121\): pelvis jumps (\d+\.\d\d) m in one "
                 r"frame \((\d+\.\d) m/s; (\d+\.\d) m/s the frame before\); fastest joint (\w+) (\d+\.\d) m/s",
                 cuts[0]["message"])
    assert m, cuts[0]["message"]
    rep = build_report(out.with_name("cut-seq.json"), db, render=False)
    pos = rep.composed.positions
    jump = float(np.linalg.norm(pos[121, 0] - pos[120, 0]))
    assert float(m.group(1)) == pytest.approx(jump, abs=0.006)
    assert float(m.group(2)) == pytest.approx(jump * 120, abs=0.06)
    step = np.linalg.norm(pos[121] - pos[120], axis=-1) * 120
    assert m.group(4) == CANONICAL_NAMES[int(np.argmax(step))]
    assert float(m.group(5)) == pytest.approx(step.max(), abs=0.06) and step.max() > 3 * float(m.group(3))


def test_a_long_gap_is_flagged(lib, tmp_path):
    db, walk, _ = lib
    blocks = [{"clip_id": walk, "from_frame": 50, "to_frame": 150, "start": 0.0},
              {"clip_id": walk, "from_frame": 200, "to_frame": 300, "start": 101 / 120 + 1.5}]
    doc = build_report(_sequence(tmp_path, "gap.json", blocks), db, render=False).document
    (join,) = doc["joins"]
    assert join["kind"] == "gap" and join["n_frames"] == 180
    gaps = [f for f in doc["flags"] if f["kind"] == "gap"]
    assert len(gaps) == 1 and gaps[0]["frames"] == join["frames"]
    assert re.match(r"gap between block 0 and block 1 \(180 frames\): 1\.51 s interpolated between two poses: no "
                    r"steps are made over it \(the pelvis moves \d+\.\d\d m", gaps[0]["message"]), gaps[0]["message"]


def test_a_placement_that_stretches_a_gap_is_flagged_twice(lib):
    db, walk, _ = lib
    blocks = [{"clip_id": walk, "from_frame": 50, "to_frame": 150, "start": 0.0},
              {"clip_id": walk, "from_frame": 200, "to_frame": 300, "start": 101 / 120 + 0.3}]
    with Database.open(db, create=False) as d:
        tl = timeline_from_document({"format": "sketchanim.sequence/1", "blocks": blocks}, d)
        motions = clip_motions(tl, d)
    plain = compose(tl, motions)
    assert flags(plain) == []  # a 0.3 s gap carried on by the walk's own speed is plausible
    pos = plain.positions
    f1 = plain.layout.first[1]
    placed = compose(tl, motions, placements=[
        BlockPlacement(0, (float(pos[0, 0, 0]), float(pos[0, 0, 2])), 0.0),
        BlockPlacement(1, (float(pos[f1, 0, 0]) + 3.0, float(pos[f1, 0, 2])), 0.0)])
    fl = {f["kind"]: f for f in flags(placed)}
    g = plain.layout.joins[0].frames
    assert fl["placement"]["frames"] == list(g) and "block 1 placed at" in fl["placement"]["message"]
    m = re.search(r"the pelvis must cover (\d+\.\d\d) m in 0\.31 s \((\d+\.\d) m/s\) but the motion either side moves "
                  r"at most (\d+\.\d) m/s", fl["gap"]["message"])
    assert m and float(m.group(1)) > 2.5 and float(m.group(2)) > 2 * float(m.group(3)), fl["gap"]["message"]
    assert fl["speed"]["frames"][0] >= g[0] and "in interpolated frames" in fl["speed"]["message"]


def test_clean_compositions_have_no_flags(lib, tmp_path):
    db, walk, _ = lib
    # one block; the walk blended with itself over 11 frames; the walk continued by its next frames
    for n, blocks in enumerate((
            [{"clip_id": walk, "from_frame": 50, "to_frame": 250, "start": 0.0}],
            [{"clip_id": walk, "from_frame": 50, "to_frame": 200, "start": 0.0},
             {"clip_id": walk, "from_frame": 190, "to_frame": 300, "start": 140 / 120}],
            [{"clip_id": walk, "from_frame": 50, "to_frame": 150, "start": 0.0},
             {"clip_id": walk, "from_frame": 151, "to_frame": 300, "start": 101 / 120}])):
        rep = build_report(_sequence(tmp_path, f"clean{n}.json", blocks), db, render=False)
        assert rep.document["flags"] == [], (n, rep.document["flags"])
        html = render_html(rep)
        assert "Flags: what a reviewer should look at (0)" in html and "No flags:" in html


def test_html_lists_flags_first_and_links_each_to_its_frames_and_the_plot(lib, tmp_path):
    db, walk, run = lib
    blocks = _walk_run_blend(walk, run) + [{"clip_id": walk, "from_frame": 20, "to_frame": 120,
                                            "start": (121 - 7 + 101) / 120}]
    rep = build_report(_sequence(tmp_path, "both.json", blocks), db, render=True, max_keyframes=2, size=(160, 120))
    fl = rep.document["flags"]
    assert [f["kind"] for f in fl] == ["speed", "cut"], fl
    html = render_html(rep)
    start = html.index('id="flags"')
    assert html.index('id="verification"') < start < html.index("<h2>1. Key frames</h2>")
    section = html[start:html.index("</div>", start)]
    for n, f in enumerate(fl, start=1):
        item = section[section.index(f'<li id="flag-{n}">'):]
        item = item[:item.index("</li>")]
        a, b = f["frames"]
        assert f'href="#frame-{a}"' in item and f'href="#frame-{b}"' in item and 'href="#speed-plot"' in item
        assert f"mark {n} on the speed plot" in item and f["kind"] in item
        # every frame anchor a flag names exists, in the per-frame table, and so do the range rows
        for i in (a, b):
            assert html.count(f' id="frame-{i}">') == 1
        for row in re.findall(r'href="#frames-(\d+)"', item):
            assert html.count(f' id="frames-{row}">') == 1
    assert html.count('id="speed-plot"') == 1 and "Traceback" not in html
    # The plot carries the flags' numbers.
    from matplotlib.figure import Figure

    from sketchanim.report.plots import _mark_flags

    ax = Figure().add_subplot(111)
    _mark_flags(ax, fl + [dict(fl[1])], rep.composed.fps, rep.composed.n_frames / rep.composed.fps)
    assert sorted(t.get_text() for t in ax.texts) == ["1", "2, 3"]


def test_three_blocks_of_two_actors_flag_the_blend(tmp_path, mocap):
    db, seq = build_three_blocks(tmp_path)
    out = tmp_path / "three-report.json"
    assert main(["report", str(seq), "--db", str(db), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    overlap, gap = doc["joins"][0], doc["joins"][1]
    assert overlap["kind"] == "overlap" and gap["kind"] == "gap"
    kinds = [f["kind"] for f in doc["flags"]]
    assert "cut" not in kinds and "placement" not in kinds
    blend = [f for f in doc["flags"] if "in a blend" in f["message"]]
    assert len(blend) == 1 and overlap["frames"][0] <= blend[0]["frames"][0] <= blend[0]["frames"][1] <= overlap["frames"][1]
    assert all(set(f) == {"frames", "kind", "message"} for f in doc["flags"])


def test_a_composition_without_its_motions_skips_the_speed_rule(lib):
    from dataclasses import replace

    db, walk, run = lib
    with Database.open(db, create=False) as d:
        tl = timeline_from_document({"format": "sketchanim.sequence/1", "blocks": _walk_run_blend(walk, run)}, d)
        c = compose(tl, clip_motions(tl, d))
    assert [f["kind"] for f in flags(c)] == ["speed"]
    assert flags(replace(c, motions=None)) == []


# --------------------------------------------------------------------------------------------
# A cut hidden as a continuation: the same clip's next frame, turned or moved (attacks on the
# cut rule), on the bundled starter library's "idle" (30 fps, 145 frames, hands at 0.06 m/s).

IDLE_SPLIT = 61  # block 0: frames 0-60 at 0 s; block 1: frames 61-144 at 61/30 s
TURN_MSG = re.compile(r"; the body turns ([+-]\d+\.\d)° in that frame")
FASTEST_MSG = re.compile(r"fastest joint (\w+) (\d+\.\d) m/s across the cut")


@pytest.fixture(scope="module")
def starter(tmp_path_factory):
    from sketchanim.storage.library import build_starter_database

    db = build_starter_database(tmp_path_factory.mktemp("flags-starter") / "starter.sqlite")
    with Database.open(db, create=False) as d:
        idle = next(c.id for c in d.clips() if c.source == "starter:idle")
    return db, idle


def _idle_blocks(idle, yaw=None, second_from=IDLE_SPLIT):
    b1 = {"clip_id": idle, "from_frame": second_from, "to_frame": 144, "start": IDLE_SPLIT / 30}
    if yaw is not None:
        b1["yaw_deg"] = yaw
    return [{"clip_id": idle, "from_frame": 0, "to_frame": IDLE_SPLIT - 1, "start": 0.0}, b1]


def _composed(db, blocks, **kw):
    with Database.open(db, create=False) as d:
        tl = timeline_from_document({"format": "sketchanim.sequence/1", "blocks": blocks}, d)
        return compose(tl, clip_motions(tl, d), **kw)


def _heading_deg(c, i):
    from sketchanim.core import quat

    return float(np.degrees(quat.yaw(np.asarray(c.motion.rotations)[i, 0])))


@pytest.mark.parametrize("yaw", [180, 90, 30])
def test_the_next_frame_of_the_same_clip_turned_is_a_cut_with_its_turn_and_speed(starter, tmp_path, capsys, yaw):
    db, idle = starter
    seq = _sequence(tmp_path, f"idle-yaw{yaw}.json", _idle_blocks(idle, yaw))
    out = tmp_path / f"idle-yaw{yaw}-report.json"
    assert main(["report", seq, "--db", str(db), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "Traceback" not in captured.out + captured.err
    fl = json.loads(out.read_text())["flags"]
    assert [(f["kind"], f["frames"]) for f in fl] == [("cut", [60, 61])], fl
    msg = fl[0]["message"]
    assert msg.startswith("hard cut between block 0 and block 1 (frames 60–61): pelvis jumps 0.00 m in one frame")
    # the measured turn of the body in that one frame: the root heading's change, +-yaw
    c = _composed(db, _idle_blocks(idle, yaw))
    measured = (_heading_deg(c, 61) - _heading_deg(c, 60) + 180) % 360 - 180
    assert abs(abs(measured) - yaw) < 1.0
    turn = float(TURN_MSG.search(msg).group(1))
    assert turn == pytest.approx(measured, abs=0.051)
    assert re.search(rf"its alignment is turned [+-]{yaw}\.0° and moves a joint \d+\.\d cm from block 0's", msg), msg
    # the fastest joint's one-frame step, against its 0.1 m/s either side
    pos = c.positions
    step = np.linalg.norm(pos[61] - pos[60], axis=-1) * 30
    m = FASTEST_MSG.search(msg)
    assert m.group(1) == CANONICAL_NAMES[int(np.argmax(step))] and m.group(1).endswith("hand")
    assert float(m.group(2)) == pytest.approx(step.max(), abs=0.051)
    assert step.max() > 4.0 and np.linalg.norm(pos[60] - pos[59], axis=-1).max() * 30 < 0.1
    assert f"implausible steps: {m.group(1)} {m.group(2)} m/s (" in msg
    # the same blocks without the turn, or turned a whole circle (the same frames), continue
    for same in (None, 0, 360):
        s = _composed(db, _idle_blocks(idle, same))
        assert flags(s) == [], (same, flags(s))
    assert np.allclose(_composed(db, _idle_blocks(idle, 360)).positions, _composed(db, _idle_blocks(idle)).positions,
                       atol=1e-6)


def test_the_next_frame_of_the_same_clip_moved_1_m_is_a_cut(starter):
    from sketchanim.core import quat

    db, idle = starter
    plain = _composed(db, _idle_blocks(idle))
    assert flags(plain) == []
    root = np.asarray(plain.motion.root_positions)
    placed = _composed(db, _idle_blocks(idle), placements=[
        BlockPlacement(0, (float(root[0, 0]), float(root[0, 2])), _heading_deg(plain, 0)),
        BlockPlacement(1, (float(root[61, 0]) + 1.0, float(root[61, 2])), _heading_deg(plain, 61))])
    assert np.ptp(quat.yaw(np.asarray(placed.motion.rotations)[:, 0])) < 0.05  # not turned
    fl = {f["kind"]: f for f in flags(placed)}
    assert set(fl) == {"cut", "placement"} and fl["cut"]["frames"] == [60, 61]
    m = re.match(r"hard cut between block 0 and block 1 \(frames 60–61\): pelvis jumps (\d\.\d\d) m in one frame "
                 r"\((\d+\.\d) m/s; (\d\.\d) m/s the frame before\)", fl["cut"]["message"])
    assert m, fl["cut"]["message"]
    assert float(m.group(1)) == pytest.approx(1.0, abs=0.006) and float(m.group(2)) == pytest.approx(30.0, abs=0.2)
    assert float(m.group(3)) < 0.1
    mv = re.search(r"its alignment is turned ([+-]\d+\.\d)° and moves a joint (\d+\.\d) cm", fl["cut"]["message"])
    assert mv and abs(float(mv.group(1))) < 0.1 and float(mv.group(2)) == pytest.approx(100.0, abs=0.6)


def test_a_frame_jump_within_one_clip_is_a_cut(starter):
    db, idle = starter
    c = _composed(db, _idle_blocks(idle, second_from=80))  # frames 61-79 left out
    (f,) = flags(c)
    assert f["kind"] == "cut" and f["frames"] == [60, 61]
    assert f"block 1 does not continue the frame before (clip {idle} frame 80 after clip {idle} frame 60)" in f["message"]


def test_a_joint_that_jumps_at_a_continuing_join_is_a_cut(starter):
    """Alignments and provenance say "continues", but the composed right elbow turns 90 degrees
    from the join on: the step of every joint is compared with its steps either side."""
    from dataclasses import replace

    from sketchanim.core import quat

    db, idle = starter
    c = _composed(db, _idle_blocks(idle))
    rot = np.array(c.motion.rotations)
    e = CANONICAL_NAMES.index("r_elbow")
    q = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # 90 deg about X (w, x, y, z)
    rot[61:, e] = quat.mul(np.broadcast_to(q, rot[61:, e].shape), rot[61:, e])
    forged = replace(c, motion=replace(c.motion, rotations=rot))
    (f,) = flags(forged)
    assert f["kind"] == "cut" and f["frames"] == [60, 61]
    m = re.search(r"implausible steps: r_hand (\d+\.\d) m/s \((\d\.\d\d) m/s before, (\d\.\d\d) m/s after\)", f["message"])
    assert m, f["message"]
    assert float(m.group(1)) > 3 * max(float(m.group(2)), float(m.group(3))) + 0.5
    assert "does not continue" not in f["message"] and "alignment is turned" not in f["message"]


def test_a_capture_glitch_at_a_continuing_join_is_not_a_cut(mocap, tmp_path):
    """CMU 01_06 has an r_knee glitch of about 70 m/s at frame 4755: a clip split there and
    continued by its own next frame shows the source's own step, so it is not the composition's cut."""
    from sketchanim.storage.importer import import_paths

    path = tmp_path / "glitch.sqlite"
    with Database.open(path) as d:
        assert import_paths(d, [mocap / "cmu-asfamc/01/01_06.amc"], jobs=1, progress=False).ok
        cid = d.clips()[0].id
    one = _composed(path, [{"clip_id": cid, "from_frame": 4700, "to_frame": 4800, "start": 0.0}])
    step = np.linalg.norm(one.positions[55] - one.positions[54], axis=-1) * 120  # source 4754 -> 4755
    assert step[CANONICAL_NAMES.index("r_knee")] > 4 * JOINT_CEILING_M_S
    split = _composed(path, [{"clip_id": cid, "from_frame": 4700, "to_frame": 4754, "start": 0.0},
                             {"clip_id": cid, "from_frame": 4755, "to_frame": 4800, "start": 55 / 120}])
    assert split.layout.joins[0].kind == "adjacent" and int(split.layout.first[1]) == 55
    assert [f for f in flags(split) if f["kind"] == "cut"] == []
    # the same glitch one frame off its source is a cut
    off = _composed(path, [{"clip_id": cid, "from_frame": 4700, "to_frame": 4754, "start": 0.0},
                           {"clip_id": cid, "from_frame": 4756, "to_frame": 4800, "start": 55 / 120}])
    assert [f["frames"] for f in flags(off) if f["kind"] == "cut"] == [[54, 55]]
