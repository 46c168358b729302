"""A usage error in a subcommand shows that subcommand's usage, not the top-level one (exit 2)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from sketchanim.cli import COMMANDS, main


@pytest.mark.parametrize("argv, usage", [
    (["export", "x.json", "--out", "x.bvh", "--bogus"], "usage: sketchanim export "),
    (["export", "x.json", "--bogus"], "usage: sketchanim export "),  # --out missing too: argparse says so first
    (["report", "x.json", "--out", "r.html", "--frobnicate=3"], "usage: sketchanim report "),
    (["verify", "x.json", "--bogus", "--json"], "usage: sketchanim verify "),
    (["query", "--pose", "p.json", "--nope"], "usage: sketchanim query "),
    (["info", "extra-positional"], "usage: sketchanim info "),
])
def test_a_wrong_flag_prints_the_subcommands_usage(argv, usage, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(usage), err
    assert "usage: sketchanim [-h]" not in err  # not the top-level usage
    assert f"sketchanim {argv[0]}: error:" in err
    assert not list(tmp_path.iterdir())  # nothing written, nothing opened


def test_the_unknown_flags_are_named(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["export", "x.json", "--out", "x.bvh", "--bogus", "--worse=1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1] == "sketchanim export: error: unrecognized arguments: --bogus --worse=1"


def test_a_wrong_top_level_flag_keeps_the_top_level_usage(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--bogus"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: sketchanim [-h]")
    assert err.splitlines()[-1] == "sketchanim: error: unrecognized arguments: --bogus"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_names_itself(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main([name, "--definitely-not-a-flag"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"usage: sketchanim {name} "), err
    assert err.splitlines()[-1].startswith(f"sketchanim {name}: error: ")


def test_subprocess_exit_code_and_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sketchanim", "export", "walk.bvh", "--out", "x.bvh", "--bogus"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120,
                       env={**os.environ, "SKETCHANIM_DATA_DIR": str(tmp_path / "data")})
    assert r.returncode == 2
    assert r.stdout == ""
    assert r.stderr.startswith("usage: sketchanim export ")
    assert r.stderr.splitlines()[-1] == "sketchanim export: error: unrecognized arguments: --bogus"
    assert "Traceback" not in r.stderr
