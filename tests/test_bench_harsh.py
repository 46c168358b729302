"""bench/robustness.py --harsh: the distortions do what they say, the held-out library is 30 fps."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import _harsh  # noqa: E402
import _heldout  # noqa: E402
import robustness  # noqa: E402

from sketchanim.core import camera  # noqa: E402
from sketchanim.core.skeleton import CANONICAL, CANONICAL_INDEX as CI  # noqa: E402


def _pose() -> np.ndarray:
    """The rest pose in stature units, an arm and a leg bent a little, the collar raised."""
    p = np.asarray(CANONICAL.rest_positions(), np.float64)
    p = p / (p[:, 1].max() - p[:, 1].min())
    p[CI["l_hand"]] += (0.05, 0.1, 0.08)
    p[CI["r_knee"]] += (0.0, 0.0, 0.06)
    p[CI["collar"]] += (0.0, 0.03, -0.01)  # a library's collar above the shoulders (the neck base)
    return p - p[CI["pelvis"]]


def test_head_centre_moves_only_the_head_by_the_stated_amount():
    p = _pose()
    for shift in (0.05, 0.08):
        q = _harsh.head_centre(p, shift)
        moved = np.linalg.norm(q - p, axis=1)
        assert moved[CI["head"]] == pytest.approx(shift, abs=1e-12)
        assert np.count_nonzero(moved > 1e-12) == 1
        # along neck -> head: the drawn neck is longer by exactly the shift
        old, new = (np.linalg.norm(x[CI["head"]] - x[CI["neck"]]) for x in (p, q))
        assert new - old == pytest.approx(shift, abs=1e-12)


def test_collar_and_hips_go_where_a_person_draws_them():
    p = _pose()
    q = _harsh.drawn_joints(p, 0.05)
    np.testing.assert_allclose(q[CI["collar"]], 0.5 * (p[CI["l_shoulder"]] + p[CI["r_shoulder"]]))
    np.testing.assert_array_equal(q[CI["l_hip"]], p[CI["pelvis"]])
    np.testing.assert_array_equal(q[CI["r_hip"]], p[CI["pelvis"]])
    changed = {n for n, i in CI.items() if not np.array_equal(p[i], q[i])}
    assert changed == {"head", "collar", "l_hip", "r_hip"}


def test_bone_lengths_stay_within_30_percent_in_3d_and_on_the_drawing():
    p = _pose()
    ratios = []
    for seed in range(40):
        q, f = _harsh.scale_bones(p, 0.3, np.random.default_rng(seed))
        az, el = seed * 0.7, (seed % 7 - 3) * 0.15
        a, b = camera.project(p, az, el), camera.project(q, az, el)
        for child, parent in _harsh.DRAWN_PARENT.items():
            c, r = CI[child], CI[parent]
            r3 = np.linalg.norm(q[c] - q[r]) / np.linalg.norm(p[c] - p[r])
            assert r3 == pytest.approx(f[child], rel=1e-9)
            l2 = np.linalg.norm(a[c] - a[r])
            if l2 > 1e-3:  # orthographic: the drawn bone is off by the same factor
                assert np.linalg.norm(b[c] - b[r]) / l2 == pytest.approx(f[child], rel=1e-6)
            # direction kept
            u, v = p[c] - p[r], q[c] - q[r]
            assert np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)) == pytest.approx(1.0, abs=1e-9)
            ratios.append(f[child])
    assert 0.7 <= min(ratios) < 0.75 and 1.25 < max(ratios) <= 1.3


def test_every_level_shares_the_trials_draws():
    """Same trial, two levels: the drawing error is the same directions scaled by the level."""
    p = _harsh.drawn_joints(_pose())
    a = _harsh.drawing("exact", p, 0.4, 0.2, 0.05, 1, 7).points
    b = _harsh.drawing("exact", p, 0.4, 0.2, 0.10, 1, 7).points
    z = _harsh.drawing("exact", p, 0.4, 0.2, 0.0, 1, 7).points
    ok = np.isfinite(z[:, 0])
    np.testing.assert_allclose((b - z)[ok], 2 * (a - z)[ok], atol=1e-9)
    d = np.linalg.norm((a - z)[ok], axis=1)
    assert d.max() <= 0.05 * robustness.CANVAS_HEIGHT + 1e-9 and d.max() > 0


def test_resample_indices_and_wilson():
    np.testing.assert_array_equal(_heldout.resample_indices(141, 120.0, 30.0), np.arange(0, 141, 4))
    np.testing.assert_array_equal(_heldout.resample_indices(50, 30.003, 30.0), np.arange(50))
    assert len(_heldout.resample_indices(1001, 100.0, 30.0)) == 301
    lo, hi = _harsh.wilson(0, 200)
    assert lo == 0.0 and hi == pytest.approx(0.0188, abs=2e-4)
    lo, hi = _harsh.wilson(150, 200)
    assert (lo, hi) == pytest.approx((0.6857, 0.8049), abs=2e-4)  # worked by hand


def test_twin_keys_name_the_same_take_in_every_format():
    k = _heldout.twin_key
    assert k("/m/cmu-iclone/002_01.bvh") == k("/m/cmu-asfamc/02/02_01.amc") == (2, 1)
    assert k("/m/cmu-asfamc/02/crlf-variant/walk_01.amc") == (2, 1)
    assert k("/m/cmu-bvh-variants/cgspeed-3dsmax/scaled_131_01.bvh") == (131, 1)
    assert k("/m/cmu-asfamc/02/02_01.amc#d3") is None
    assert k("/m/bvh-other/perfume/A_test.bvh") is None


def test_heldout_library_is_imported_at_30_fps(tmp_path, mocap, monkeypatch, capsys):
    """The real builder and the real CLI on a one-take mocap folder: 120 fps in, 30 fps stored,
    the frames those of every 4th source frame; figures printed with their intervals."""
    src = mocap / "cmu-asfamc" / "09"
    root = tmp_path / "mocap" / "cmu-asfamc" / "09"
    root.mkdir(parents=True)
    for name in ("09.asf", "09_06.amc"):
        (root / name).symlink_to(src / name)
    monkeypatch.setenv("SKETCHANIM_TEST_DATA", str(tmp_path / "mocap"))
    db = tmp_path / "h.sqlite"
    assert robustness.main(["--harsh", "--db", str(db), "--n", "3", "--jitter", "0", "--cases", "exact,harsh"]) == 0
    out = capsys.readouterr().out
    assert "1 takes (36 frames at 30 fps)" in out and "| harsh | 0 % |" in out
    from sketchanim.storage.db import Database
    from sketchanim.storage.loader import load_clip

    with Database.open(db, read_only=True) as d:
        (info,) = d.clips()
        clip = d.clip_motion(info.id)
    assert info.fps == 30.0 and info.n_frames == 36
    full = load_clip(str(src / "09_06.amc"))
    assert full.fps == 120.0
    np.testing.assert_allclose(clip.positions, full.positions[::4], atol=1e-5)


def test_bad_variant_is_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        robustness.main(["--harsh", "--variant", "refine-wide,bogus"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "'bogus' is neither a preset" in err and "refine-wide" in err and "Traceback" not in err


def test_variants_take_presets_query_keywords_and_plan_fields():
    v = _harsh.parse_variant("refine-wide,keep_fraction=0.05,pool=30")
    assert v.query_kw["refine_top"] == 1000 and v.query_kw["window_s"] == 1.0
    assert v.query_kw["plan"].keep_fraction == 0.05 and v.pool == 30 and not v.distinct
    assert _harsh.parse_variant("distinct").distinct


def test_a_variant_sets_joint_fit_settings_only_around_its_queries(monkeypatch):
    from sketchanim.core import joint_fit

    monkeypatch.setattr(_harsh.SketchQuery, "of_pose", staticmethod(lambda pose, top: (pose, top)))

    v = _harsh.parse_variant("old")
    assert v.query_kw["plan"].refine_margin is None and v.joint_fit == {"CONVENTIONS": False, "BONES": 0.0}
    assert v.query_kw["fit_pool"] == 40 and v.expected_hits == {"ON": False}
    assert v.sketch == {"FIGURE_SCALE": 0.0, "SHOULDER_MAX_FRACTION_TWO": 0.42, "DRAW_OUTWARDS_MARGIN": 0.0,
                        "SHOULDER_SYMMETRY": 0}
    seen = []

    class Lib:
        def query(self, q, **kw):
            seen.append((joint_fit.CONVENTIONS, kw["plan"].refine_margin))
            raise RuntimeError("no library here")

    before = joint_fit.CONVENTIONS
    with pytest.raises(RuntimeError):
        _harsh.ask(Lib(), None, v)
    assert seen == [(False, None)] and joint_fit.CONVENTIONS == before
    with pytest.raises(ValueError, match="no setting 'NOPE'"):
        _harsh.parse_variant("jf.NOPE=1")
