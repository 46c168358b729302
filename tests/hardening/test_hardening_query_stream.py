"""``sketchanim query --poses F.jsonl``: one answer line per input line, bad lines included.

Every non-blank line gets exactly one compact ``sketchanim.matches/1`` line, in order, with its
``query_index`` and 1-based ``line``; a line that cannot be answered (not JSON, not UTF-8, a pose
that fails validation, a pose with no bone, a line too long to be a pose) is answered with an
``error`` naming the file and the line and empty ``results``, the same message goes to stderr,
and the stream carries on. Exit 1 when any line failed, 0 when none did (the convention of
``sketchanim import``). The memory bound of a long clean stream is tests/hardening/
test_hardening_load.py's; here a long stream that is half bad lines.
"""

from __future__ import annotations

import collections
import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import load  # noqa: E402  (bench/load.py: the starter database and real poses)
from _mutate import POSE2D_DOC, json_mutate  # noqa: E402  (tests/hardening on sys.path)


@pytest.fixture(scope="module")
def starter_db(tmp_path_factory) -> Path:
    return load.build_query_db(tmp_path_factory.mktemp("qstream") / "starter.sqlite", None, [])


@pytest.fixture(scope="module")
def good(starter_db) -> list[str]:
    return [json.dumps(d) for d in load.make_queries(starter_db, 12, seed=11)]


def _cli(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "sketchanim", *map(str, args)], capture_output=True,
                          timeout=timeout, env=dict(os.environ, SKETCHANIM_DB="/nonexistent/never-used.sqlite"))


def _answers(proc) -> list[dict]:
    return [json.loads(line) for line in proc.stdout.decode().splitlines()]


BAD = [  # (line bytes, what its error must say)
    (b'{"format": "sketchanim.pose2d/1", "joints": {"pelvis": [1, 2]', "not valid JSON"),
    (b'{"format": "sketchanim.pose2d/9", "joints": {}}', "format must be"),
    (b'{"format": "sketchanim.pose2d/1", "joints": {"elbow": [1, 2]}}', "unknown joint 'elbow'"),
    (b'{"format": "sketchanim.pose2d/1", "joints": {"head": [1, "x"]}}', "joint 'head'"),
    (b'{"format": "sketchanim.pose2d/1", "joints": {"head": [NaN, 2], "neck": [1, 1]}}', "finite"),
    (b'{"format": "sketchanim.pose2d/1", "joints": {"l_hand": [400.0, 300.0]}}', "no bone"),
    (b'{"format": "sketchanim.pose2d/1", "joints": {}}', "no joints"),
    (b"[1, 2, 3]", "expected a JSON object"),
    (b"\xff\xfe{\x00}\x00", "not UTF-8"),
    (b"[" * 100_000 + b"]" * 100_000, "JSON"),
    (b'{"format": "sketchanim.pose2d/1", "joints": {"head": [1, 2]}, "pad": "' + b"x" * (2 << 20) + b'"}',
     "longer than"),
]


def test_bad_lines_are_answered_and_the_stream_goes_on(starter_db, good, tmp_path):
    # good lines, each bad kind between two of them, and blank lines (not queries: no answer)
    lines: list[bytes] = []
    expect = []  # per answer: None (a good line, its index in `good`) or the needle
    gi = 0
    for bad, needle in BAD:
        lines.append(good[gi % len(good)].encode())
        expect.append(("good", gi % len(good)))
        gi += 1
        lines.append(bad)
        expect.append(("bad", needle))
    lines.insert(3, b"")
    lines.insert(7, b"   \t")
    lines += [g.encode() for g in good[:2]]
    expect += [("good", 0), ("good", 1)]
    f = tmp_path / "mixed.jsonl"
    f.write_bytes(b"\n".join(lines) + b"\n")
    line_no = [n for n, ln in enumerate(lines, 1) if ln.strip()]

    proc = _cli("query", "--db", starter_db, "--poses", f, "--top", "3", "--json")
    clean = _cli("query", "--db", starter_db, "--poses", _write(tmp_path / "clean.jsonl", good), "--top", "3", "--json")
    assert clean.returncode == 0 and clean.stderr == b"", clean.stderr
    reference = _answers(clean)
    assert [a["line"] for a in reference] == list(range(1, len(good) + 1)) and all("error" not in a for a in reference)

    assert proc.returncode == 1, (proc.returncode, proc.stderr[-2000:])
    stderr = proc.stderr.decode()
    assert "Traceback" not in stderr
    out = _answers(proc)
    assert len(out) == len(expect)  # one answer per non-blank line, none lost after a bad one
    for i, (doc, (kind, what), n) in enumerate(zip(out, expect, line_no)):
        assert doc["format"] == "sketchanim.matches/1" and doc["query_index"] == i and doc["line"] == n
        if kind == "good":
            assert "error" not in doc
            ref = reference[what]
            assert [(r["clip_id"], r["frame"], r["swap"]) for r in doc["results"]] == \
                   [(r["clip_id"], r["frame"], r["swap"]) for r in ref["results"]]
            assert [r["score"] for r in doc["results"]] == pytest.approx([r["score"] for r in ref["results"]])
        else:
            assert doc["results"] == [] and doc["error"].startswith(f"{f}: line {n}: "), doc["error"][:300]
            assert what in doc["error"], (what, doc["error"][:300])
            assert len(doc["error"]) < 400  # the message names the place, it does not echo the line
            assert f"sketchanim query: {doc['error']}" in stderr
    # one stderr line per bad line, and the summary
    err_lines = stderr.strip().splitlines()
    assert len(err_lines) == len(BAD) + 1, err_lines
    assert err_lines[-1] == f"sketchanim query: {f}: {len(BAD)} of {len(expect)} lines failed (each answered with an 'error')"


def _write(path: Path, lines: list[str]) -> Path:
    path.write_text("".join(ln + "\n" for ln in lines), encoding="utf-8")
    return path


def test_clean_stream_exits_0_and_bom_and_crlf_are_accepted(starter_db, good, tmp_path):
    f = tmp_path / "crlf.jsonl"
    f.write_bytes(b"\xef\xbb\xbf" + b"\r\n".join(g.encode() for g in good[:4]))  # no final newline
    proc = _cli("query", "--db", starter_db, "--poses", f, "--top", "2", "--json")
    assert proc.returncode == 0 and proc.stderr == b"", proc.stderr
    out = _answers(proc)
    assert [(a["query_index"], a["line"]) for a in out] == [(i, i + 1) for i in range(4)]
    for a in out:
        assert "error" not in a and 1 <= len(a["results"]) <= 2


@pytest.mark.parametrize("content", [b"", b"\n\n  \n"])
def test_a_file_without_poses_fails_with_one_message(starter_db, tmp_path, content):
    f = tmp_path / "empty.jsonl"
    f.write_bytes(content)
    proc = _cli("query", "--db", starter_db, "--poses", f)
    assert proc.returncode == 1 and proc.stdout == b""
    assert proc.stderr.decode().strip() == f"sketchanim query: {f}: no poses"


def test_missing_file_and_missing_database(starter_db, tmp_path):
    proc = _cli("query", "--db", starter_db, "--poses", tmp_path / "nope.jsonl")
    assert proc.returncode == 1 and proc.stdout == b"" and b"nope.jsonl: cannot read" in proc.stderr
    f = _write(tmp_path / "one.jsonl", [json.dumps(POSE2D_DOC)])
    proc = _cli("query", "--db", tmp_path / "no.sqlite", "--poses", f)
    assert proc.returncode == 1 and proc.stdout == b"" and b"no.sqlite: no database here" in proc.stderr


def test_fuzzed_pose_lines_each_get_one_answer(starter_db, tmp_path):
    """400 mutated pose documents (values replaced by hostile ones, text mutated: truncation, bit
    flips, junk bytes, encodings) in one stream: every non-blank line is answered once, in order,
    either with results or with an error naming its line; nothing crashes."""
    rng = random.Random(9)
    blob = b"\n".join(json_mutate(POSE2D_DOC, [(rng.randrange(16), rng.randrange(1 << 20), rng.randrange(1 << 20))
                                               for _ in range(rng.randint(1, 3))]).replace(b"\n", b" ")
                      for _ in range(400)) + b"\n"
    f = tmp_path / "fuzz.jsonl"
    f.write_bytes(blob)
    expected = [n for n, ln in enumerate(blob.split(b"\n")[:-1], 1) if ln.strip()]
    proc = _cli("query", "--db", starter_db, "--poses", f, "--top", "1", "--json", timeout=300)
    stderr = proc.stderr.decode(errors="replace")
    assert "Traceback" not in stderr, stderr[-3000:]
    out = _answers(proc)
    assert [a["line"] for a in out] == expected and [a["query_index"] for a in out] == list(range(len(expected)))
    errors = [a for a in out if "error" in a]
    for a in errors:
        assert a["results"] == [] and a["error"].startswith(f"{f}: line {a['line']}: ")
    for a in out:
        if "error" not in a:
            assert len(a["results"]) == 1 and 0.0 <= a["results"][0]["score"] <= 1.0
    assert proc.returncode == (1 if errors else 0)
    kinds = collections.Counter(a["error"].split(": ", 2)[-1][:60] for a in errors)
    assert 50 < len(errors) < len(out), kinds.most_common(8)  # the mutations reach both outcomes
    print(f"\n--poses fuzz: {len(out)} lines, {len(errors)} refused, {len(out) - len(errors)} answered")


def test_memory_flat_over_a_stream_with_bad_lines(starter_db, good, tmp_path):
    """3,000 lines, two in three bad (each kind in turn), read while the child runs: RSS after the
    warm-up grows by less than 8 MiB (a kept line or message per query would show)."""
    kinds = [b for b, _ in BAD[:9]]  # not the 2 MiB line: the point is many small answers
    lines = []
    for i in range(3000):
        lines.append(good[i % len(good)].encode() if i % 3 == 0 else kinds[i % len(kinds)])
    f = tmp_path / "long.jsonl"
    f.write_bytes(b"\n".join(lines) + b"\n")
    cmd = [sys.executable, "-m", "sketchanim", "query", "--db", str(starter_db), "--poses", str(f), "--top", "2",
           "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, SKETCHANIM_DB="/nonexistent/never-used.sqlite"))
    rss, k = [], 0
    try:
        for line in proc.stdout:
            doc = json.loads(line)
            assert doc["query_index"] == k and ("error" in doc) == (k % 3 != 0)
            k += 1
            if k % 250 == 0:
                rss.append((k, load.rss_kb(proc.pid)))
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert k == 3000 and proc.returncode == 1
    base, end, growth = load.rss_growth_kb(rss, 750)
    assert growth < 8 * 1024, rss


def test_a_slow_first_answer_says_the_kernels_are_compiling(starter_db, good, tmp_path, monkeypatch, capsys):
    # on a fresh installation the first query compiles numba's kernels for 45 s: the
    # command says so on stderr (to a person at a terminal) instead of looking hung; a warm run
    # stays silent, and so does a run whose stderr is read by a script (the other tests here)
    from sketchanim import cli
    from sketchanim.commands import query

    f = _write(tmp_path / "two.jsonl", good[:2])
    monkeypatch.setattr(query, "FIRST_USE_NOTICE_S", 0.0)
    assert cli.main(["query", "--db", str(starter_db), "--poses", str(f), "--top", "2", "--json"]) == 0
    assert capsys.readouterr().err == ""  # not a terminal: nothing, however slow

    monkeypatch.setattr(query, "_stderr_is_terminal", lambda: True)
    monkeypatch.setattr(query, "FIRST_USE_NOTICE_S", 3.0)
    assert cli.main(["query", "--db", str(starter_db), "--poses", str(f), "--top", "2", "--json"]) == 0
    quiet = capsys.readouterr()
    assert "compiling" not in quiet.err and len(quiet.out.splitlines()) == 2

    monkeypatch.setattr(query, "FIRST_USE_NOTICE_S", 0.0)  # as if the first answer were slow
    assert cli.main(["query", "--db", str(starter_db), "--poses", str(f), "--top", "2", "--json"]) == 0
    told = capsys.readouterr()
    assert told.err.count("compiling the matcher's kernels (once per installation") == 1
    untimed = lambda out: [{k: v for k, v in json.loads(x).items() if k != "elapsed_ms"}  # noqa: E731
                           for x in out.splitlines()]
    assert untimed(told.out) == untimed(quiet.out)  # the answers themselves are untouched

    notice = query._FirstUseNotice(0.2)  # answered in time: nothing is said, even later
    notice.done()
    time.sleep(0.4)
    assert capsys.readouterr().err == ""
