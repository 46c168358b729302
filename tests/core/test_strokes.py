"""Stroke cleaning: duplicates, hooks, resampling, smoothing, corners (analytic strokes)."""

import numpy as np
import pytest

from sketchanim.core.strokes import (
    StrokeError,
    arc_length,
    clean_stroke,
    drop_duplicates,
    find_corners,
    point_at_fraction,
    remove_hooks,
    resample,
    smooth,
    turning_angles,
)


def polyline(*verts, step=2.0):
    """Points every ``step`` pixels along straight segments through ``verts`` ([n, 4])."""
    v = np.asarray(verts, float)
    out = [v[0]]
    for a, b in zip(v[:-1], v[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        out += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    xy = np.array(out)
    t = np.linspace(0, 0.5, len(xy))
    return np.column_stack([xy, t, np.ones(len(xy))])


def test_drop_duplicates_keeps_first_of_each_run():
    p = np.array([[0, 0, 0, 1], [0, 0, 0.1, 1], [1, 0, 0.2, 1], [1, 0, 0.3, 1], [2, 0, 0.4, 1]], float)
    out = drop_duplicates(p)
    assert out[:, 0].tolist() == [0, 1, 2]
    assert out[:, 2].tolist() == [0.0, 0.2, 0.4]


def test_resample_is_even_and_keeps_ends_and_length():
    # Uneven input spacing (slow start, fast end), like a tablet sampling by time.
    u = np.linspace(0, 1, 40) ** 2
    xy = np.column_stack([300 * u, 100 * u])
    out = resample(xy, 50)
    d = np.hypot(*np.diff(out, axis=0).T)
    assert np.allclose(d, d.mean(), rtol=1e-9)
    assert np.allclose(out[[0, -1]], xy[[0, -1]])
    assert arc_length(out)[-1] == pytest.approx(np.hypot(300, 100), rel=1e-9)


def test_smooth_reduces_jitter_and_keeps_end_points():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 200, 101)
    xy = np.column_stack([x, rng.normal(0, 1.0, x.size)])
    out = smooth(xy, 2.0)
    assert np.abs(out[1:-1, 1]).std() < 0.5 * np.abs(xy[1:-1, 1]).std()
    assert np.allclose(out[[0, -1]], xy[[0, -1]])


def test_turning_angle_of_a_right_angle():
    xy = resample(polyline((0, 0), (100, 0), (100, 100))[:, :2], 101)
    ang = turning_angles(xy, 5)
    assert np.rad2deg(ang[50]) == pytest.approx(90, abs=1)
    assert np.rad2deg(ang[20]) == pytest.approx(0, abs=1e-6)


@pytest.mark.parametrize("where", ["end", "start", "both"])
def test_hooks_are_removed(where):
    line = polyline((0, 0), (300, 0))
    hook_end = polyline((300, 0), (293, 5))[1:]        # ~3% tail turned back by ~145 degrees
    hook_start = polyline((7, 5), (0, 0))[:-1]
    parts = [line]
    if where in ("end", "both"):
        parts.append(hook_end)
    if where in ("start", "both"):
        parts.insert(0, hook_start)
    raw = np.vstack(parts)
    cs = clean_stroke(raw)
    assert np.allclose(cs.points[0], [0, 0], atol=1.0)
    assert np.allclose(cs.points[-1], [300, 0], atol=1.0)
    assert (cs.hooks[0] > 0) == (where in ("start", "both"))
    assert (cs.hooks[1] > 0) == (where in ("end", "both"))
    assert np.abs(cs.points[:, 1]).max() < 0.5


def test_no_hook_no_cut_and_real_corners_survive():
    raw = polyline((0, 0), (40, 0), (40, 200))  # a 90-degree corner at 17% of the length
    out, cut = remove_hooks(raw)
    assert cut == (0, 0) and len(out) == len(raw)
    straight = polyline((0, 0), (300, 0))
    assert remove_hooks(straight)[1] == (0, 0)


def test_corner_found_at_the_vertex():
    cs = clean_stroke(polyline((0, 0), (120, 0), (180, 90)))
    c = find_corners(cs.points)
    assert len(c.index) == 1
    assert np.hypot(*(cs.points[c.index[0]] - [120, 0])) < 3
    assert np.rad2deg(c.angle[0]) == pytest.approx(np.rad2deg(np.arctan2(90, 60)), abs=10)
    assert c.fraction[0] == pytest.approx(120 / (120 + np.hypot(60, 90)), abs=0.02)


def test_two_corners_in_order_and_none_on_a_straight_or_gently_curved_stroke():
    cs = clean_stroke(polyline((0, 0), (50, 0), (50, 150), (150, 150)))
    c = find_corners(cs.points)
    assert len(c.index) == 2 and c.index[0] < c.index[1]
    assert np.hypot(*(cs.points[c.index[0]] - [50, 0])) < 3
    assert np.hypot(*(cs.points[c.index[1]] - [50, 150])) < 3
    assert len(find_corners(clean_stroke(polyline((0, 0), (300, 10))).points).index) == 0
    th = np.linspace(0, np.pi / 4, 80)  # a gentle arc turning 45 degrees over its length
    arc = np.column_stack([400 * np.sin(th), 400 * (1 - np.cos(th))])
    assert len(find_corners(clean_stroke(arc).points).index) == 0


def test_wobble_does_not_split_a_corner():
    rng = np.random.default_rng(3)
    raw = polyline((0, 0), (100, 0), (100, 100), step=1.0)
    raw[:, :2] += rng.normal(0, 0.6, raw[:, :2].shape)
    c = find_corners(clean_stroke(raw).points)
    assert len(c.index) == 1


def test_point_at_fraction_on_a_polyline():
    xy = polyline((0, 0), (100, 0), (100, 100))[:, :2]
    assert np.allclose(point_at_fraction(xy, 0.5), [100, 0])
    assert np.allclose(point_at_fraction(xy, 0.75), [100, 50])


def test_clean_stroke_errors_name_the_stroke():
    with pytest.raises(StrokeError, match="stroke 3 \\(arm\\).*dot"):
        clean_stroke([[5, 5, 0, 1]] * 4, name="stroke 3 (arm)")
    with pytest.raises(StrokeError, match="stroke 1 \\(head\\).*2 distinct points"):
        clean_stroke([[0, 0, 0, 1], [10, 0, 0.1, 1]], name="stroke 1 (head)")
    with pytest.raises(StrokeError, match="point 1 has a non-finite"):
        clean_stroke([[0, 0, 0, 1], [np.nan, 0, 0, 1], [3, 3, 0, 1]], name="s")
    with pytest.raises(StrokeError, match="shape"):
        clean_stroke(np.zeros((4, 7)), name="s")


def test_clean_stroke_accepts_xy_only_and_interpolates_pressure():
    xy = polyline((0, 0), (100, 0))[:, :2]
    cs = clean_stroke(xy, n=32)
    assert cs.points.shape == (32, 2) and cs.t.shape == (32,)
    assert np.allclose(cs.pressure, 1.0)
    assert cs.length == pytest.approx(100, abs=1e-6)
