"""A command's error is one line even when the file it names holds a newline or a terminal
escape in its name: control characters are written as \\xNN."""

from __future__ import annotations

from sketchanim.cli import main, one_line


def test_one_line_escapes_control_characters():
    assert one_line("a\nb\x1b[31mc\x7f") == "a\\x0ab\\x1b[31mc\\x7f"
    assert one_line("plain: é ✓") == "plain: é ✓"


def test_a_file_name_with_a_newline_and_an_escape_gives_one_line(tmp_path, capsys):
    seq = tmp_path / "seq.json"
    seq.write_text('{"format": "sketchanim.sequence/1", "blocks": []}')
    bad = tmp_path / "evil\n\x1b[2Jname.sqlite"
    rc = main(["export", str(seq), "--db", str(bad), "--out", str(tmp_path / "o.bvh")])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and "\x1b" not in err and "evil\\x0a\\x1b[2Jname.sqlite" in err
