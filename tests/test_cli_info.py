"""`sketchanim info` on a fresh install: the bundled starter library, labelled as such."""

import json

from sketchanim.cli import main


def test_info_without_user_database_shows_the_starter_library(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.delenv("SKETCHANIM_DB", raising=False)
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("Starter library (bundled): no motion imported yet")
    assert "starter library 20" in out
    # The starter library is this project's own work: no CMU acknowledgement for it.
    assert "mocap.cs.cmu.edu" not in out
    assert main(["info", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["starter_library"] is True and doc["sources_cmu"] == 0
    assert doc["clips"] == doc["clips_starter"] >= 12 and doc["snapshots"] > 0
    assert isinstance(doc["frames"], int)
