"""Blender's own BVH importer reads the joint positions our BVH export means.

Each case exports a canonical motion with :func:`sketchanim.storage.export.export`, runs
``blender -b`` on ``tests/blender_bvh_positions.py`` (Blender 3.4's ``io_anim_bvh`` importer,
its default axes ``axis_forward='-Z'``, ``axis_up='Y'``, one BVH frame per Blender frame) and
compares the posed bones' heads (the joints) and the leaf bones' tails (the End Sites) at every
frame with our forward kinematics of the motion that was exported, to 1 mm.

Blender world is Z up: the importer maps a file point ``(x, y, z)`` to ``(x, -z, y)``, so ours
is ``(bx, bz, -by)``; a centimetre file imported at scale 1 gives centimetres.

Cases: the whole CMU walk ``02/02_01.amc`` in metres; a composition of two CMU walks
(``02_01`` then ``16_15``, half a second of overlap blended, the second turned 30 degrees) in
centimetres; the same composition in metres with a different Euler order on several joints.

Blender is optional here (skipped with the reason when ``blender`` is not on PATH); CI installs
Debian's ``blender`` and sets ``SKETCHANIM_REQUIRE_BLENDER=1``, which turns the skip into a failure.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import _blender
import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.compose import compose
from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, forward_kinematics
from sketchanim.core.timeline import Block, Timeline
from sketchanim.storage.export import UNITS, export, export_skeleton

SCRIPT = Path(__file__).resolve().parents[1] / "blender_bvh_positions.py"
TOL_M = 1e-3
# Per-joint Euler orders for the mixed case (the rest stay ZYX): every order Blender has.
MIXED_ORDERS = {"pelvis": "YXZ", "spine_lower": "XYZ", "l_shoulder": "ZXY", "r_elbow": "YZX",
                "l_hip": "XZY", "r_knee": "XYZ", "l_foot": "ZXY", "head": "YZX"}
blender = _blender.blender  # the fixture (checked before the clips are loaded)


@pytest.fixture(scope="module")
def clips(mocap):
    from sketchanim.storage.loader import load_clip

    return [load_clip(mocap / p) for p in ("cmu-asfamc/02/02_01.amc", "cmu-asfamc/16/16_15.amc")]


@pytest.fixture(scope="module")
def composed(clips):
    a, b = clips
    first = Block(0, 200, 0.0, a.fps, source=a.source, n_source_frames=a.n_frames)
    second = Block(50, 250, first.end - 0.5, b.fps, source=b.source, n_source_frames=b.n_frames, yaw_deg=30.0)
    c = compose(Timeline((first, second)), {a.source: a.motion, b.source: b.motion})
    kinds = {c.provenance.kind_name(i) for i in range(c.n_frames)}
    assert "blend" in kinds and "retrieved" in kinds
    return c


def _blender_positions(blender: str, bvh: Path, out: Path, n_frames: int) -> dict:
    proc = subprocess.run(
        [blender, "-b", "--factory-startup", "-noaudio", "--python-exit-code", "1",
         "--python", str(SCRIPT), "--", str(bvh), str(out), *map(str, range(n_frames))],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0 and out.is_file(), proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(out.read_text())


def _to_ours(b: np.ndarray) -> np.ndarray:
    """Blender world (Z up) ``[..., 3]`` back to the file's axes (Y up)."""
    return np.stack([b[..., 0], b[..., 2], -b[..., 1]], axis=-1)


@pytest.mark.parametrize("case,units,orders", [("clip", "m", "ZYX"), ("composed", "cm", "ZYX"),
                                                ("composed", "m", "mixed")])
def test_blender_reads_our_joint_positions(blender, tmp_path, clips, composed, case, units, orders):
    motion = clips[0].motion if case == "clip" else composed.motion
    order = MIXED_ORDERS if orders == "mixed" else orders
    bvh = export(tmp_path / f"{case}.bvh", composed if case == "composed" else motion, units=units,
                 rotation_order=order)
    doc = _blender_positions(blender, bvh, tmp_path / "blender.json", motion.n_frames)

    # Blender keeps our joint names and hierarchy; the leaves are the End Site joints.
    _, ends = export_skeleton(motion, "m")
    leaves = sorted(CANONICAL_NAMES[j] for j in ends)
    assert doc["bones"] == list(CANONICAL_NAMES)
    assert doc["blender"].startswith("3.") and doc["frame_start"] == 1
    assert sorted(doc["frames"]["0"]["tails"]) == leaves

    scale = UNITS[units]
    frames = range(motion.n_frames)
    heads = np.array([[doc["frames"][str(f)]["heads"][n] for n in CANONICAL_NAMES] for f in frames])
    tails = np.array([[doc["frames"][str(f)]["tails"][n] for n in leaves] for f in frames])
    heads, tails = _to_ours(heads) / scale, _to_ours(tails) / scale

    grot, gpos = forward_kinematics(motion)
    idx = [CANONICAL_INDEX[n] for n in leaves]
    end_off = np.array([ends[j] for j in idx])  # [E, 3] metres, in each joint's frame
    want_tails = gpos[:, idx] + quat.rotate(grot[:, idx], np.broadcast_to(end_off, (motion.n_frames, len(idx), 3)))

    err_heads = np.linalg.norm(heads - gpos, axis=-1)
    err_tails = np.linalg.norm(tails - want_tails, axis=-1)
    print(f"{case} {units} {orders}: {motion.n_frames} frames, max joint error {err_heads.max() * 1e3:.4f} mm, "
          f"max End Site error {err_tails.max() * 1e3:.4f} mm")
    worst = np.unravel_index(np.argmax(err_heads), err_heads.shape)
    assert err_heads.max() < TOL_M, f"frame {worst[0]}, {CANONICAL_NAMES[worst[1]]}: {err_heads.max() * 1e3:.3f} mm"
    assert err_tails.max() < TOL_M, f"End Sites: {err_tails.max() * 1e3:.3f} mm"
    # The check is not vacuous: the figure walks, and the frames differ.
    assert np.ptp(gpos[:, 0, [0, 2]], axis=0).max() > 1.0
