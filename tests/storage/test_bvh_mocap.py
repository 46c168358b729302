"""The BVH reader and writer on every BVH file of the shared motion-capture folder.

Each file is read once (a module-scoped parametrised fixture, so pytest runs all tests of one
file before reading the next) and checked three ways:

- against MANIFEST.tsv (frame count, frame time, joints, End Sites, channels, rotation orders);
- world positions of ALL joints against the independent reader bvhio (test-only dependency), on
  every 10th frame plus the last. bvhio is pure Python over per-joint objects, so it reads a copy
  of the file holding only those rows (header and rows copied verbatim, ``Frames:`` adjusted).
  Tolerance: 1 mm on a 1.7 m figure, scaled by the skeleton's size, i.e.
  ``tol = 1e-3 * extent / 1.7`` in the file's own units, where ``extent`` is the largest side of
  the rest pose's bounding box. This needs no guess of the file's units (cm, m, inches, CMU
  units) and holds for the non-human skeletons too. Observed: below 1.3e-6 * extent on every
  file, which is bvhio's float32 arithmetic (glm.vec3);
- round trip: read A -> write B with A's channels -> read B gives every rotation within 1e-4
  degrees (quaternion angle) and every position within the %.6f rounding; writing B again gives
  B byte for byte, so B's Euler angles come back exactly. A write with the default channels
  (root 6, others 3) reproduces A's world positions.
"""

from __future__ import annotations

import csv
import os
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from sketchanim.core import quat
from sketchanim.core.skeleton import world_positions
from sketchanim.storage.bvh import format_bvh, parse_bvh, read_bvh, write_document

# Same lookup as tests/conftest.py's mocap fixture; needed at collection time for the ids.
_REPO = Path(__file__).resolve().parents[2]
_ROOT = Path(os.environ.get("SKETCHANIM_TEST_DATA", _REPO.parent / "shared" / "mocap")).resolve()
FILES = sorted(_ROOT.rglob("*.bvh")) if (_ROOT / "MANIFEST.tsv").is_file() else []
IDS = [p.relative_to(_ROOT).as_posix() for p in FILES]
SUBSAMPLE = 10


def _manifest() -> dict:
    if not FILES:
        return {}
    with open(_ROOT / "MANIFEST.tsv", newline="") as f:
        return {row["staged"]: row for row in csv.DictReader(f, delimiter="\t")}


MANIFEST = _manifest()


@pytest.fixture(scope="module", params=FILES or [None], ids=IDS or ["no-mocap-data"])
def loaded(request, mocap):
    path = request.param
    return path, read_bvh(path)


def tolerance(doc) -> float:
    extent = float(np.ptp(doc.skeleton.rest_positions(), axis=0).max())
    return 1e-3 * max(extent, 1e-3) / 1.7


def test_every_file_parses_as_the_manifest_says(loaded):
    path, doc = loaded
    rel = path.relative_to(_ROOT).as_posix()
    m = doc.motion
    assert doc.n_frames >= 1
    assert m.rotations.shape == (doc.n_frames, doc.skeleton.n_joints, 4)
    np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=-1), 1.0, atol=1e-12)
    assert np.isfinite(m.root_positions).all()
    assert doc.values.shape == (doc.n_frames, sum(len(c) for c in doc.channels))
    assert m.fps == pytest.approx(1.0 / doc.frame_time)
    row = MANIFEST.get(rel)
    if row is None:  # cmu-iclone files are described in the README, not the manifest
        # 100 joints from CC_Base_Hip, some takes with an extra RL_BoneRoot above it.
        assert doc.skeleton.n_joints in (100, 101) and "CC_Base_Hip" in doc.skeleton.names[:2]
        assert doc.frame_time == pytest.approx(1 / 60, rel=1e-4)
        assert doc.warnings == ()
        return
    assert doc.frame_time == float(row["frame_time"])
    declared = int(row["frames"])
    if "data rows" in row["issues_and_notes"]:  # Boxing_Toes: see test_boxing_toes_warning
        assert doc.n_frames == declared + 1
    else:
        assert doc.n_frames == declared
        assert doc.warnings == ()
    s = re.search(r"(\d+) joints, (\d+) end sites, (\d+) channels", row["structure"])
    assert (doc.skeleton.n_joints, len(doc.end_sites), doc.values.shape[1]) == tuple(int(g) for g in s.groups())
    root_channels = re.search(r"\[(.*)\]", row["structure"]).group(1).split()
    assert list(doc.channels[0]) == root_channels
    expected_orders = Counter()
    for part in row["rotation_orders"].split(","):
        order, count = part.strip().split(" x")
        expected_orders[order] += int(count)
    assert Counter(doc.skeleton.orders) == expected_orders


def test_boxing_toes_warning(mocap):
    path = mocap / "bvh-other" / "assimp" / "Boxing_Toes.bvh"
    doc = read_bvh(path)
    assert doc.n_frames == 3070
    (w,) = doc.warnings
    assert str(path) in w and "3069" in w and "3070" in w
    assert w == f"{path}: declares 3069 frames but holds 3070 rows; all 3070 read"


def _subsampled_copy(path: Path, out: Path) -> list[int]:
    """Write ``out``: ``path``'s header and every SUBSAMPLE-th row (and the last) verbatim."""
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    k = next(i for i, line in enumerate(lines) if re.match(r"\s*frame\s*time", line, re.I))
    rows = [line for line in lines[k + 1 :] if line.strip()]
    keep = sorted(set(range(0, len(rows), SUBSAMPLE)) | {len(rows) - 1})
    head = [
        re.sub(r"(?i)(frames\s*:?\s*)\d+", lambda mm: mm.group(1) + str(len(keep)), line)
        if re.match(r"\s*frames\b", line, re.I)
        else line
        for line in lines[: k + 1]
    ]
    out.write_text("\n".join(head + [rows[i] for i in keep]) + "\n")
    return keep


def test_world_positions_match_bvhio(loaded, tmp_path):
    bvhio = pytest.importorskip("bvhio")
    path, doc = loaded
    copy = tmp_path / path.name
    keep = _subsampled_copy(path, copy)
    root = bvhio.readAsHierarchy(str(copy))
    joints = [j for j, _, _ in root.layout()]
    # bvhio keeps only the first word of a name; order is the file's, like ours.
    assert [j.Name for j in joints] == [n.split()[0] for n in doc.skeleton.names]
    ref = np.empty((len(keep), len(joints), 3))
    for f in range(len(keep)):
        root.loadPose(f)
        ref[f] = [tuple(j.PositionWorld) for j in joints]
    ours = world_positions(doc.motion)[keep]
    err = np.abs(ours - ref).max()
    assert err <= tolerance(doc), f"{path}: max deviation {err:.3g} > {tolerance(doc):.3g} (file units)"


def _rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    d = quat.mul(quat.conj(a), b)
    # atan2 keeps resolution near zero, where arccos(|w|) loses it.
    return float(np.degrees(2 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))).max())


def test_round_trip(loaded, tmp_path):
    path, doc = loaded
    b_path = tmp_path / "b.bvh"
    write_document(b_path, doc)
    b = read_bvh(b_path)
    assert b.warnings == ()
    assert b.skeleton.names == doc.skeleton.names and b.channels == doc.channels
    assert b.skeleton.orders == doc.skeleton.orders
    np.testing.assert_allclose(b.skeleton.offsets, doc.skeleton.offsets, atol=5.1e-7)
    assert b.n_frames == doc.n_frames and b.frame_time == doc.frame_time
    assert _rotation_error_deg(doc.motion.rotations, b.motion.rotations) < 1e-4
    np.testing.assert_allclose(b.motion.root_positions, doc.motion.root_positions, atol=5.1e-7)
    if doc.motion.translations is not None:
        np.testing.assert_allclose(b.motion.translations, doc.motion.translations, atol=5.1e-7)
    pos_a, pos_b = world_positions(doc.motion), world_positions(b.motion)
    assert np.abs(pos_a - pos_b).max() <= tolerance(doc)

    # The 61 cmu-iclone takes share one skeleton and exporter: two of them stand for the rest
    # in the two checks below, which repeat the same code path (keeps the suite fast).
    if path.parent.name == "cmu-iclone" and path.name not in ("001_01.bvh", "005_18.bvh"):
        return
    # Our own file comes back byte for byte: the same Euler angles, exactly.
    text_b = b_path.read_text()
    assert format_bvh(b.skeleton, b.motion, b.end_sites, b.channels, 6, b.frame_time) == text_b

    # Default channels (root 6, others 3 in each joint's order; positions where translations).
    d = parse_bvh(format_bvh(doc.skeleton, doc.motion, doc.end_sites), "default.bvh")
    assert np.abs(world_positions(d.motion) - pos_a).max() <= tolerance(doc)


@pytest.mark.parametrize(
    "rel",
    [
        "bvh-other/assimp/Boxing_Toes.bvh",  # one row more than declared
        "cmu-bvh-variants/cgspeed-3dsmax/131_01.bvh",  # mixed CRLF/LF
        "bvh-other/bvh-python/test_mocapbank.bvh",  # CRLF, tabs
        "bvh-other/minimal/arm.bvh",  # no trailing newline
    ],
)
def test_compiled_and_numpy_scanners_agree(mocap, monkeypatch, rel):
    from sketchanim.storage import bvh

    if not bvh._kernel_enabled():
        pytest.skip("numba JIT disabled")
    fast = read_bvh(mocap / rel)
    monkeypatch.setattr(bvh, "_kernel_enabled", lambda: False)
    ref = read_bvh(mocap / rel)
    assert np.array_equal(fast.values, ref.values)
    assert fast.warnings == ref.warnings
