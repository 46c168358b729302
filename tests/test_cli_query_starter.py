"""``sketchanim query`` with no user database answers from the bundled starter library, as the
window and ``sketchanim info`` do, and says so on stderr (never "no database here")."""

from __future__ import annotations

import json

from sketchanim.core.skeleton import CANONICAL_NAMES, canonical_skeleton

from sketchanim import cli


def _standing_pose() -> dict:
    """A pose2d document of the canonical rest pose seen from the front (image y down)."""
    from sketchanim.core.skeleton import CANONICAL_PARENTS

    sk = canonical_skeleton()
    pos = {}
    for k, n in enumerate(CANONICAL_NAMES):
        p = CANONICAL_PARENTS[k]
        off = sk.offsets[k]
        pos[n] = off if p < 0 else pos[CANONICAL_NAMES[p]] + off
    return {"format": "sketchanim.pose2d/1",
            "joints": {n: [float(500 + 200 * v[0]), float(600 - 200 * v[1])] for n, v in pos.items()}}


def test_query_without_a_user_database_answers_from_the_starter_library(tmp_path, monkeypatch, capsys):
    data = tmp_path / "data"
    data.mkdir()
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(data))
    monkeypatch.setenv("SKETCHANIM_DB", str(data / "library.sqlite"))
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps(_standing_pose()))
    assert cli.main(["query", "--pose", str(pose), "--top", "3", "--json"]) == 0
    cap = capsys.readouterr()
    assert ("sketchanim query: no library imported yet: answering from the bundled starter library (20 clips)"
            in cap.err.splitlines())
    assert "no database here" not in cap.err and "Traceback" not in cap.err
    (doc,) = [json.loads(line) for line in cap.out.splitlines()]
    assert doc["format"] == "sketchanim.matches/1" and len(doc["results"]) == 3
    # nothing was created where the user's own library goes: the starter sits beside it
    assert not (data / "library.sqlite").exists() and (data / "starter.sqlite").exists()


def test_query_with_an_explicit_missing_database_still_says_so(tmp_path, capsys):
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps(_standing_pose()))
    missing = tmp_path / "none.sqlite"
    assert cli.main(["query", "--db", str(missing), "--pose", str(pose)]) == 1
    err = capsys.readouterr().err
    assert f"{missing}: no database here" in err and "starter" not in err and "Traceback" not in err
