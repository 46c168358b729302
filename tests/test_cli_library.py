"""``sketchanim library download-cmu`` against a local HTTP server serving a CMU-shaped zip of
four real files (subjects 02 and 09): download, import, re-run, interruption and resume,
errors that leave the database as it was, the acknowledgement."""

import contextlib
import csv
import io
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _range_server import CMU_SUBSET, RangeServer, refused_url
from sketchanim.cli import main
from sketchanim.storage.db import Database
from sketchanim.storage.download import CMU_ACKNOWLEDGEMENT, CMU_TERMS, manifest_path, part_path
from sketchanim.storage.importer import CMU_LICENCE

NAME = "allasfamc.zip"


def cli(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["library", "download-cmu", *argv, "--jobs", "1", "--no-progress"])
    return rc, out.getvalue(), err.getvalue()


def expected_frames(mocap: Path) -> dict[str, int]:
    with open(mocap / "MANIFEST.tsv", newline="") as f:
        frames = {r["staged"]: r["frames"] for r in csv.DictReader(f, delimiter="\t")}
    return {Path(src).stem: int(frames[src]) for src, _ in CMU_SUBSET if src.endswith(".amc")}


def clip_frames(db: Path) -> dict[str, int]:
    with Database.open(db, create=False) as d:
        return {Path(c.source).stem: c.n_frames for c in d.clips()}



@pytest.fixture(scope="module")
def imported(mocap, cmu_zip, tmp_path_factory):
    """One complete first run: (dest, db, rc, stdout, stderr, requests)."""
    srv = RangeServer({NAME: cmu_zip})
    try:
        tmp = tmp_path_factory.mktemp("cmu")
        dest, db = tmp / "downloads", tmp / "lib.sqlite"
        rc, out, err = cli("--url", srv.url(NAME), "--dest", str(dest), "--db", str(db))
        return dest, db, rc, out, err, list(srv.requests)
    finally:
        srv.close()


def test_first_run_downloads_verifies_unpacks_and_imports(imported, cmu_zip, mocap):
    dest, db, rc, out, err, requests = imported
    assert rc == 0, out + err
    assert [r["range"] for r in requests] == [None]
    assert (dest / NAME).read_bytes() == cmu_zip
    assert manifest_path(dest / NAME).is_file() and not part_path(dest / NAME).exists()
    assert "verifying allasfamc.zip" in out and "verified: " in out and "2 ASF and 2 AMC files" in out
    assert "4 files written, 0 already there" in out
    for _, name in CMU_SUBSET:
        assert (dest / "cmu-asfamc" / name).is_file()
    assert "2 files: 2 imported, 0 skipped as already present, 0 failed" in out
    assert clip_frames(db) == expected_frames(mocap)  # {"02_01": ..., "09_06": ...}
    with Database.open(db, create=False) as d:
        assert {s["licence"] for s in d.sources()} == {CMU_LICENCE}
    # The acknowledgement and terms: before importing, and again in the summary.
    # (The import summary may name it too.)
    assert out.count(CMU_TERMS) == 2 and out.count(CMU_ACKNOWLEDGEMENT) >= 2
    assert out.index(CMU_ACKNOWLEDGEMENT) < out.index("imported sources")
    assert out.index("database: ") < out.rindex(CMU_ACKNOWLEDGEMENT) < out.rindex(CMU_TERMS)
    assert "not be redistributed" in CMU_TERMS and "commercial" in CMU_TERMS


def test_rerun_downloads_nothing_and_imports_nothing(imported, server, mocap):
    dest, db, *_ = imported
    rc, out, err = cli("--url", server.url(NAME), "--dest", str(dest), "--db", str(db))
    assert rc == 0, out + err
    assert server.requests == []
    assert "nothing to download" in out and "0 files written, 4 already there" in out
    assert "verifying" not in out  # the manifest vouches for the unchanged archive
    assert "2 files: 0 imported, 2 skipped as already present, 0 failed" in out
    assert clip_frames(db) == expected_frames(mocap)


def test_interrupted_download_resumes_on_the_next_run(server, cmu_zip, mocap, tmp_path):
    dest, db = tmp_path / "dl", tmp_path / "lib.sqlite"
    server.drop(after=20_000, times=-1)
    rc, out, err = cli("--url", server.url(NAME), "--dest", str(dest), "--db", str(db), "--retries", "0")
    assert rc == 1
    assert f"kept in {part_path(dest / NAME)}, run again to resume" in err
    assert part_path(dest / NAME).stat().st_size == 20_000
    assert not db.exists()  # the database is not touched before the archive is complete

    server.drop_after = None
    server.requests.clear()
    rc, out, err = cli("--url", server.url(NAME), "--dest", str(dest), "--db", str(db))
    assert rc == 0, out + err
    assert [r["range"] for r in server.requests] == ["bytes=20000-"]
    assert "resuming: " in out and "resumed after" in out
    assert (dest / NAME).read_bytes() == cmu_zip
    assert clip_frames(db) == expected_frames(mocap)


def test_ctrl_c_keeps_the_part_and_the_next_run_resumes(server, cmu_zip, mocap, tmp_path):
    dest, db = tmp_path / "dl", tmp_path / "lib.sqlite"
    part = part_path(dest / NAME)
    server.throttle = 0.1  # about 3 s for the whole zip; interrupted well before
    cmd = [sys.executable, "-m", "sketchanim", "library", "download-cmu", "--url", server.url(NAME),
           "--dest", str(dest), "--db", str(db), "--no-progress"]
    # SIGINT back to its default in the child: a suite started as a background job (nohup ...
    # &) ignores SIGINT, the child would inherit that, and Python installs no Ctrl-C handler
    # over an ignored signal (the download then completes and exits 0)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 30
        while not (part.exists() and part.stat().st_size > 0) and time.monotonic() < deadline:
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130, out + err
    assert "interrupted" in err and "run again to resume" in err
    kept = part.stat().st_size
    assert 0 < kept < len(cmu_zip) and not (dest / NAME).exists() and not db.exists()

    server.throttle = 0.0
    server.requests.clear()
    rc, out, err = cli("--url", server.url(NAME), "--dest", str(dest), "--db", str(db))
    assert rc == 0, out + err
    assert [r["range"] for r in server.requests] == [f"bytes={kept}-"]
    assert (dest / NAME).read_bytes() == cmu_zip
    assert clip_frames(db) == expected_frames(mocap)


def test_errors_are_clear_and_keep_the_database(imported, server, cmu_zip, tmp_path):
    _, good_db, *_ = imported
    db = tmp_path / "lib.sqlite"
    shutil.copy(good_db, db)
    before = clip_frames(db)

    rc, out, err = cli("--url", server.url("nope.zip"), "--dest", str(tmp_path / "a"), "--db", str(db))
    assert rc == 1 and "sketchanim library: " in err and "nope.zip: HTTP 404 Not Found" in err

    rc, out, err = cli("--url", refused_url(), "--dest", str(tmp_path / "b"), "--db", str(db), "--retries", "0")
    assert rc == 1 and "Connection refused (gave up)" in err

    server.files["bad.zip"] = bytearray(cmu_zip)
    server.files["bad.zip"][len(cmu_zip) // 3 : len(cmu_zip) // 3 + 64] = bytes(64)
    server.files["bad.zip"] = bytes(server.files["bad.zip"])
    rc, out, err = cli("--url", server.url("bad.zip"), "--dest", str(tmp_path / "c"), "--db", str(db))
    assert rc == 1 and "corrupt zip archive" in err and "the next run downloads it again" in err
    assert CMU_ACKNOWLEDGEMENT not in out  # nothing was imported

    server.files["notzip.zip"] = b"<html>moved</html>"
    rc, out, err = cli("--url", server.url("notzip.zip"), "--dest", str(tmp_path / "d"), "--db", str(db))
    assert rc == 1 and "not a valid zip archive" in err

    rc, out, err = cli("--url", server.url(NAME), "--dest", str(tmp_path / "e"), "--db", str(db), "--sha256", "ab" * 32)
    assert rc == 1 and f"expected {'ab' * 32}" in err

    assert clip_frames(db) == before


def test_library_without_a_subcommand_is_a_usage_error(capsys):
    assert main(["library"]) == 2
    assert "download-cmu" in capsys.readouterr().err
