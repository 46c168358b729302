"""Two results added end to end join with a blend whose speed stays within the two motions'.

A figure of CMU 16_15 frame 390 is drawn with QTabletEvents on the window's canvas
(tests/app/_pen.py) over the session's library of 8 CMU takes; two results of different clips
are chosen from the results and added with Results > Add (Enter). The second starts a blend over
the end of the first (core.joins.blend_length of the two motions); with Sequence > Join added
results with a hard cut checked, the next one is a hard cut, which the report flags.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from PyQt6.QtCore import QSettings  # noqa: E402

from _pen import stylus_device  # noqa: E402  (tests/app is on sys.path)
from _window import show_window  # noqa: E402
from test_window_queries import camera_for, draw_figure, wait_answer  # noqa: E402
from sketchanim.app.controllers.result_blocks import join_blend_s  # noqa: E402
from sketchanim.core.composed import BLEND  # noqa: E402
from sketchanim.core.joins import BLEND_MAX_S, BLEND_MIN_S, SPEED_WINDOW_S  # noqa: E402
from sketchanim.report.flags import flags, joint_speeds  # noqa: E402

AROUND_S = SPEED_WINDOW_S  # the inputs' speed range: over the frames used and this long either side


@pytest.fixture
def window(qtbot, mocap_db, data_dir, tmp_path):
    from sketchanim.app.main_window import MainWindow
    from sketchanim.storage.library import Library

    settings = QSettings(str(tmp_path / "settings.ini"), QSettings.Format.IniFormat)
    w = show_window(qtbot, MainWindow(Library(mocap_db), settings=settings), synthetic_clock=True)
    yield w
    w.close()


def input_peak(lib, block, first: int, last: int) -> np.ndarray:
    """Per joint [18], the peak speed (m/s) of ``block``'s clip over source frames
    ``first..last`` widened by AROUND_S either side (at the clip's rate)."""
    pos = np.asarray(lib.clip_positions(block.clip_id), dtype=np.float64)
    pad = int(round(AROUND_S * block.fps))
    a, z = max(0, first - pad), min(len(pos) - 1, last + pad)
    return joint_speeds(pos[a: z + 1], block.fps).max(axis=0)


def composed_of(qtbot, w, n_blocks):
    qtbot.waitUntil(lambda: w.animation.composed is not None
                    and len(w.animation.composed.timeline.blocks) == n_blocks, timeout=10000)
    return w.animation.composed


def test_two_results_end_to_end_blend_and_a_chosen_hard_cut_cuts(qtbot, window, screenshots):
    w = window
    lib = w.library
    target = next(c for c in lib.clips() if c.source.endswith("16_15.amc"))
    world = lib.clip_positions(target.id)
    cam = camera_for(world[390], w.canvas.width(), w.canvas.height())
    draw_figure(w, stylus_device(), world[390], cam, seed=3)
    outcome = wait_answer(qtbot, w)
    results = list(outcome.results)
    r1 = results[0]
    k2 = next(i for i, r in enumerate(results) if r.clip_id != r1.clip_id)
    assert w.blocks.join == "blend" and not w.act_join_hard_cut.isChecked()  # the default

    w.results_model.select(0)
    w.act_add.trigger()
    first = w.sequence.blocks[0]
    expected = join_blend_s(lib, w.sequence, results[k2].clip_id, *results[k2].window()[:1], results[k2].fps)
    w.results_model.select(k2)
    w.act_add.trigger()
    a, b = w.sequence.blocks
    assert a == first
    overlap = a.end - b.start
    assert BLEND_MIN_S - 1e-9 <= overlap <= BLEND_MAX_S + 1e-9
    assert overlap == pytest.approx(expected, abs=1e-9)

    comp = composed_of(qtbot, w, 2)
    (join,) = comp.layout.joins
    assert join.kind == "overlap", join
    f0, f1 = join.frames
    L = f1 - f0 + 1
    assert L == round(overlap * comp.fps) or abs(L - overlap * comp.fps) <= 1
    assert set(np.asarray(comp.provenance.kind[f0: f1 + 1]).tolist()) == {BLEND}  # every frame a blend
    assert [f for f in flags(comp) if f["kind"] == "cut"] == []
    w.grab().save(str(screenshots / "join_blend.png"))

    # The speed at the join: every joint's peak speed over the blend frames (composed) lies
    # within what that joint does in the two inputs around the frames the blend uses.
    speed = joint_speeds(np.asarray(comp.positions, dtype=np.float64), comp.fps)  # [F, 18]
    blend_peak = speed[f0: f1 + 1].max(axis=0)
    peak_a = input_peak(lib, a, a.to_frame - L + 1, a.to_frame)
    peak_b = input_peak(lib, b, b.from_frame, b.from_frame + L - 1)
    ceiling = np.maximum(peak_a, peak_b)
    assert np.all(blend_peak <= ceiling * 1.10 + 0.05), (blend_peak - ceiling).round(2)
    assert blend_peak.max() <= ceiling.max()

    # With "hard cut" chosen, the next result follows the last block end to end: a cut.
    w.act_join_hard_cut.trigger()
    assert w.act_join_hard_cut.isChecked() and w.blocks.join == "cut"
    w.results_model.select(0)
    w.act_add.trigger()
    c = w.sequence.blocks[2]
    assert c.start == pytest.approx(b.end, abs=1e-12)
    comp = composed_of(qtbot, w, 3)
    assert comp.layout.joins[-1].kind == "adjacent"
    cuts = [f for f in flags(comp) if f["kind"] == "cut"]
    assert len(cuts) == 1 and cuts[0]["frames"] == [int(comp.layout.first[2]) - 1, int(comp.layout.first[2])]
    # Unchecked again: blends again.
    w.act_join_hard_cut.trigger()
    w.results_model.select(k2)
    w.act_add.trigger()
    d = w.sequence.blocks[3]
    assert d.start < c.end - BLEND_MIN_S / 2


def _pairs(qtbot, w):
    """Ordered pairs of the first 6 results of different clips for a figure of 05_03 frame 60."""
    lib = w.library
    target = next(c for c in lib.clips() if c.source.endswith("05_03.amc"))
    world = lib.clip_positions(target.id)
    cam = camera_for(world[60], w.canvas.width(), w.canvas.height())
    draw_figure(w, stylus_device(), world[60], cam, seed=5)
    results = list(wait_answer(qtbot, w).results)[:6]
    return [(r, s) for r in results for s in results if r.clip_id != s.clip_id]


def _joined(w, r, s, foot_lock):
    """Results ``r`` then ``s`` joined as the window joins them, composed; (blocks, composed,
    blend peak speed, inputs' peak speed) in m/s."""
    from sketchanim.app.models.sequence_model import SequenceModel

    lib = w.library
    seq = SequenceModel()
    for x in (r, s):
        lo, hi = x.window()
        seq.append(x.clip_id, x.source, lo, hi, x.fps, x.frame, n_source_frames=x.n_frames,
                   blend_s=join_blend_s(lib, seq, x.clip_id, lo, x.fps))
    a, b = seq.blocks
    comp = w.animation.motions.compose(seq.timeline, foot_lock=foot_lock)
    (join,) = comp.layout.joins
    assert join.kind == "overlap"
    f0, f1 = join.frames
    L = f1 - f0 + 1
    peak = joint_speeds(np.asarray(comp.positions, dtype=np.float64), comp.fps)[f0: f1 + 1].max()
    ceiling = max(input_peak(lib, a, a.to_frame - L + 1, a.to_frame).max(),
                  input_peak(lib, b, b.from_frame, b.from_frame + L - 1).max())
    return (a, b), comp, float(peak), float(ceiling)


def test_every_pair_of_results_blends_within_the_inputs_speeds(qtbot, window):
    """Every ordered pair of the answer's first 6 results of different clips, joined as the
    window joins them (SequenceModel.append with join_blend_s) and composed without foot
    locking: the blend's peak joint speed stays within 15 % of the two inputs' peak around the
    frames it uses (the blend slerps rotations, the fitted length simulates lerped positions)."""
    pairs = _pairs(qtbot, window)
    assert len(pairs) >= 6
    ratios = []
    for r, s in pairs:
        _, _, peak, ceiling = _joined(window, r, s, foot_lock=False)
        ratios.append(peak / ceiling)
    assert max(ratios) <= 1.15, np.round(ratios, 2)
    assert np.median(ratios) <= 1.0, np.round(ratios, 2)


def test_foot_locking_keeps_blends_within_the_inputs_speeds(qtbot, window):
    pairs = _pairs(qtbot, window)
    over = [(r.clip_id, r.frame, s.clip_id, s.frame, round(p, 1), round(c, 1))
            for r, s in pairs for _, _, p, c in [_joined(window, r, s, foot_lock=True)] if p > 1.15 * c]
    assert over == [], over


def test_sequence_append_places_the_blend(tmp_path):
    """SequenceModel.append(blend_s=...): the overlap is the blend asked for, kept below half of
    either block; none on an empty timeline or with retrieved_only; bad values name themselves."""
    from sketchanim.app.models.sequence_model import SequenceError, SequenceModel

    seq = SequenceModel()
    seq.append(1, "a.bvh", 0, 239, 120.0, blend_s=0.4)  # 2 s
    assert seq.blocks[0].start == 0.0
    seq.append(2, "b.bvh", 0, 239, 120.0, blend_s=0.4)
    assert seq.blocks[1].start == pytest.approx(2.0 - 0.4)
    assert seq.timeline.joins()[0].kind == "overlap"
    seq.append(3, "c.bvh", 0, 23, 120.0, blend_s=0.4)  # 0.2 s: at most 0.1 s less a frame
    assert seq.blocks[2].start == pytest.approx(seq.blocks[1].end - (0.1 - 1 / 120))
    seq.append(4, "d.bvh", 0, 239, 120.0)  # the default: a hard cut
    assert seq.blocks[3].start == pytest.approx(seq.blocks[2].end)
    for bad in (-0.1, float("nan"), "x"):
        with pytest.raises(SequenceError, match="blend_s must be a number of seconds"):
            seq.append(5, "e.bvh", 0, 239, 120.0, blend_s=bad)
    assert len(seq) == 4
    only = SequenceModel()
    only.set_retrieved_only(True)
    only.append(1, "a.bvh", 0, 239, 120.0)
    only.append(2, "b.bvh", 0, 239, 120.0, blend_s=0.4)
    assert only.timeline.joins()[0].kind == "adjacent"


def test_a_result_playing_the_last_block_on_is_not_blended(mocap_db):
    from sketchanim.app.models.sequence_model import SequenceModel
    from sketchanim.storage.library import Library

    lib = Library(mocap_db)
    try:
        c = next(iter(lib.clips()))
        seq = SequenceModel()
        seq.append(c.id, c.source, 0, 99, c.fps)
        assert join_blend_s(lib, seq, c.id, 100, c.fps) == 0.0
        assert BLEND_MIN_S <= join_blend_s(lib, seq, c.id, 150, c.fps) <= 1.0
    finally:
        lib.close()
