"""storage/download.py against a local HTTP server (127.0.0.1, ephemeral port): resume with
Range, servers that drop connections or ignore Range, 404, refused connections, a full disk;
zip verification, the manifest, and extraction that refuses zip slip, links and zip bombs."""

import errno
import hashlib
import io
import json
import re
import stat
import sys
import zipfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _range_server import CMU_SUBSET, refused_url  # noqa: E402

from sketchanim.storage import download as dl  # noqa: E402

NAME = "allasfamc.zip"



def no_sleep(record):
    return lambda s: record.append(s)


def ranges(srv):
    return [r["range"] for r in srv.requests]


def test_fresh_download_is_identical_with_one_request(server, cmu_zip, tmp_path):
    dest = tmp_path / NAME
    res = dl.download(server.url(NAME), dest)
    assert dest.read_bytes() == cmu_zip
    assert (res.size, res.transferred, res.resumed_from, res.requests) == (len(cmu_zip), len(cmu_zip), 0, 1)
    assert ranges(server) == [None]
    assert not dl.part_path(dest).exists()


def test_dropped_connection_resumes_with_range(server, cmu_zip, tmp_path, capsys):
    server.drop(after=30_000)
    sleeps = []
    dest = tmp_path / NAME
    res = dl.download(
        server.url(NAME), dest, retries=2, backoff=0.25, sleep=no_sleep(sleeps), chunk_size=4096, progress=True
    )
    # One bar in bytes with the rate, continued from the kept bytes after the drop.
    assert re.search(r"downloading: 100%.*(\d+)k/\1k \[.*B/s\]", capsys.readouterr().err)
    assert dest.read_bytes() == cmu_zip
    assert ranges(server) == [None, "bytes=30000-"]
    # The first response's strong ETag goes back as If-Range, so a changed file restarts.
    assert server.requests[1]["if_range"] == '"v1"'
    assert sleeps == [0.25]
    assert (res.transferred, res.requests) == (len(cmu_zip), 2)


def test_file_url_works_for_a_zip_fetched_by_other_means(cmu_zip, tmp_path):
    src = tmp_path / "elsewhere.zip"
    src.write_bytes(cmu_zip)
    res = dl.download(src.as_uri(), tmp_path / NAME)
    assert (tmp_path / NAME).read_bytes() == cmu_zip and res.transferred == len(cmu_zip)


def test_existing_part_is_continued(server, cmu_zip, tmp_path):
    dest = tmp_path / NAME
    dl.part_path(dest).write_bytes(cmu_zip[:12_345])
    res = dl.download(server.url(NAME), dest)
    assert dest.read_bytes() == cmu_zip
    assert ranges(server) == ["bytes=12345-"]
    assert (res.resumed_from, res.transferred) == (12_345, len(cmu_zip) - 12_345)


def test_server_ignoring_range_restarts_from_zero(server, cmu_zip, tmp_path):
    server.honour_range = False
    dest = tmp_path / NAME
    dl.part_path(dest).write_bytes(b"x" * 5000)  # whatever it is, a 200 replaces it
    res = dl.download(server.url(NAME), dest)
    assert dest.read_bytes() == cmu_zip
    assert ranges(server) == ["bytes=5000-"]
    assert (res.resumed_from, res.transferred) == (0, len(cmu_zip))


def test_complete_part_gets_416_and_is_kept(server, cmu_zip, tmp_path):
    dest = tmp_path / NAME
    dl.part_path(dest).write_bytes(cmu_zip)
    res = dl.download(server.url(NAME), dest)
    assert ranges(server) == [f"bytes={len(cmu_zip)}-"]
    assert dest.read_bytes() == cmu_zip and res.transferred == 0


def test_part_longer_than_the_file_restarts(server, cmu_zip, tmp_path):
    dest = tmp_path / NAME
    dl.part_path(dest).write_bytes(cmu_zip + b"junk")
    dl.download(server.url(NAME), dest)
    assert ranges(server) == [f"bytes={len(cmu_zip) + 4}-", None]
    assert dest.read_bytes() == cmu_zip


def test_404_is_a_clear_error_without_retries(server, tmp_path):
    sleeps = []
    with pytest.raises(dl.DownloadError, match=r"missing\.zip: HTTP 404 Not Found"):
        dl.download(server.url("missing.zip"), tmp_path / NAME, sleep=no_sleep(sleeps))
    assert sleeps == [] and len(server.requests) == 1
    assert not dl.part_path(tmp_path / NAME).exists()


def test_connection_refused_retries_with_backoff_then_fails(tmp_path):
    sleeps = []
    with pytest.raises(dl.DownloadError, match=r"refused.*gave up after 4 tries") as info:
        dl.download(refused_url(), tmp_path / NAME, retries=3, backoff=0.5, sleep=no_sleep(sleeps))
    assert sleeps == [0.5, 1.0, 2.0]
    assert "kept" not in str(info.value)  # nothing to resume


def test_drops_exhausting_retries_keep_the_part(server, cmu_zip, tmp_path):
    server.drop(after=10_000, times=-1)
    dest = tmp_path / NAME
    with pytest.raises(dl.DownloadError, match=r"connection closed after .* kept in .*\.part, run again to resume"):
        dl.download(server.url(NAME), dest, retries=0)
    assert dl.part_path(dest).read_bytes() == cmu_zip[:10_000]
    # Each response brought bytes, so the retry budget restarts each time: two drops and a
    # clean response with retries=0 would fail, but with progress in between the whole file
    # arrives through one call with retries=1.
    server.drop(after=10_000, times=2)
    server.requests.clear()
    dl.download(server.url(NAME), dest, retries=1, sleep=lambda s: None)
    assert ranges(server) == ["bytes=10000-", "bytes=20000-", "bytes=30000-"]
    assert dest.read_bytes() == cmu_zip


def test_a_server_that_ignores_range_and_keeps_dropping_is_given_up_on(server, cmu_zip, tmp_path):
    server.honour_range = False
    server.drop(after=10_000, times=-1)
    sleeps = []
    with pytest.raises(dl.DownloadError, match="gave up after 3 tries"):
        dl.download(server.url(NAME), tmp_path / NAME, retries=2, sleep=no_sleep(sleeps))
    assert ranges(server) == [None, "bytes=10000-", "bytes=10000-"] and len(sleeps) == 2


def test_disk_full_keeps_the_part(server, cmu_zip, tmp_path, monkeypatch):
    class Full(io.FileIO):
        def write(self, b):
            if self.tell() + len(b) > 20_000:
                raise OSError(errno.ENOSPC, "No space left on device")
            return super().write(b)

    monkeypatch.setattr(dl, "_open_part", lambda path, mode: Full(path, mode))
    dest = tmp_path / NAME
    with pytest.raises(dl.DownloadError, match=r"disk full while downloading to .*\.part; run again to resume"):
        dl.download(server.url(NAME), dest, chunk_size=4096, sleep=lambda s: None)
    assert len(server.requests) == 1  # not retried: a full disk is not transient
    assert dl.part_path(dest).read_bytes() == cmu_zip[:16_384]
    monkeypatch.undo()
    dl.download(server.url(NAME), dest)
    assert dest.read_bytes() == cmu_zip


def test_too_little_free_space_is_refused_up_front(server, cmu_zip, tmp_path, monkeypatch):
    usage = dl.shutil.disk_usage(tmp_path)
    monkeypatch.setattr(dl.shutil, "disk_usage", lambda p: usage._replace(free=50_000))
    dest = tmp_path / NAME
    dl.part_path(dest).write_bytes(cmu_zip[:1000])
    with pytest.raises(dl.DownloadError, match=r"not enough free space in .* to download allasfamc.zip: 0.1 MiB needed, 0.0 MiB free; run again"):
        dl.download(server.url(NAME), dest)
    assert dl.part_path(dest).stat().st_size == 1000  # kept for when there is room
    monkeypatch.undo()
    dl.download(server.url(NAME), dest)
    monkeypatch.setattr(dl.shutil, "disk_usage", lambda p: usage._replace(free=50_000))
    with pytest.raises(dl.DownloadError, match=r"not enough free space in .* to unpack allasfamc.zip: 0.4 MiB needed"):
        dl.extract_archive(dest, tmp_path / "out")
    assert not list((tmp_path / "out").rglob("*.am*"))


def test_keyboard_interrupt_leaves_the_part(server, cmu_zip, tmp_path, monkeypatch, capsys):
    class Interrupt(io.FileIO):
        def write(self, b):
            if self.tell() >= 8192:
                raise KeyboardInterrupt
            return super().write(b)

    monkeypatch.setattr(dl, "_open_part", lambda path, mode: Interrupt(path, mode))
    dest = tmp_path / NAME
    with pytest.raises(KeyboardInterrupt):
        dl.download(server.url(NAME), dest, chunk_size=4096)
    assert dl.part_path(dest).read_bytes() == cmu_zip[:8192]
    assert "interrupted" in capsys.readouterr().err


# --------------------------------------------------------------------------- verification


def test_verify_counts_and_sha256(cmu_zip, tmp_path):
    p = tmp_path / NAME
    p.write_bytes(cmu_zip)
    check = dl.verify_archive(p)
    assert (check.asf, check.amc, check.members, check.size) == (2, 2, 4, len(cmu_zip))
    assert check.sha256 == hashlib.sha256(cmu_zip).hexdigest()
    assert dl.verify_archive(p, sha256=check.sha256.upper()).sha256 == check.sha256
    with pytest.raises(dl.ArchiveError, match="sha256 is .*, expected 0000"):
        dl.verify_archive(p, sha256="0" * 64)


def corrupt(cmu_zip: bytes) -> bytes:
    """The zip with bytes in the middle of a member's compressed data flipped."""
    zf = zipfile.ZipFile(io.BytesIO(cmu_zip))
    info = zf.getinfo(CMU_SUBSET[1][1])
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    mid = start + info.compress_size // 2
    data = bytearray(cmu_zip)
    data[mid : mid + 16] = bytes(b ^ 0xFF for b in data[mid : mid + 16])
    return bytes(data)


def test_corrupt_member_and_non_zip_are_reported(cmu_zip, tmp_path):
    p = tmp_path / NAME
    p.write_bytes(corrupt(cmu_zip))
    with pytest.raises(dl.ArchiveError, match=r"corrupt zip archive"):
        dl.verify_archive(p)
    p.write_bytes(cmu_zip[: len(cmu_zip) // 2])  # truncated: no central directory
    with pytest.raises(dl.ArchiveError, match="not a valid zip archive"):
        dl.verify_archive(p)
    p.write_bytes(b"<html>404</html>")
    with pytest.raises(dl.ArchiveError, match="not a valid zip archive"):
        dl.verify_archive(p)


def test_zip_without_motion_files_is_refused(tmp_path):
    p = tmp_path / NAME
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("readme.txt", "hello")
        zf.writestr("a/01.asf", "x")
    with pytest.raises(dl.ArchiveError, match="holds 1 ASF and 0 AMC files among 2"):
        dl.verify_archive(p)


def test_ensure_archive_writes_a_manifest_and_trusts_it(server, cmu_zip, tmp_path):
    archive = tmp_path / "dl" / NAME
    check, res = dl.ensure_archive(server.url(NAME), archive, retries=0)
    assert res is not None and res.transferred == len(cmu_zip)
    doc = json.loads(dl.manifest_path(archive).read_text())
    assert doc["sha256"] == hashlib.sha256(cmu_zip).hexdigest() == check.sha256
    assert (doc["size"], doc["asf"], doc["amc"], doc["url"]) == (len(cmu_zip), 2, 2, server.url(NAME))
    server.requests.clear()
    again, res2 = dl.ensure_archive(server.url(NAME), archive, sha256=check.sha256)
    assert res2 is None and server.requests == [] and again == check
    with pytest.raises(dl.ArchiveError, match="expected 1111"):
        dl.ensure_archive(server.url(NAME), archive, sha256="1" * 64)


def test_ensure_archive_moves_a_corrupt_download_aside(server, cmu_zip, tmp_path):
    server.files[NAME] = corrupt(cmu_zip)
    archive = tmp_path / NAME
    with pytest.raises(dl.ArchiveError, match=r"corrupt zip archive.*moved to .*\.corrupt; the next run downloads it again"):
        dl.ensure_archive(server.url(NAME), archive)
    assert not archive.exists() and archive.with_name(NAME + ".corrupt").exists()
    server.files[NAME] = cmu_zip
    check, res = dl.ensure_archive(server.url(NAME), archive)
    assert res.transferred == len(cmu_zip) and check.amc == 2


def test_ensure_archive_uses_a_zip_placed_by_hand(server, cmu_zip, tmp_path):
    archive = tmp_path / NAME
    archive.write_bytes(b"not a zip")
    with pytest.raises(dl.ArchiveError, match=r"not a valid zip archive .*; delete .*allasfamc.zip to download it again"):
        dl.ensure_archive(server.url(NAME), archive)
    assert archive.exists()  # not ours to move
    archive.write_bytes(cmu_zip)
    lines = []
    check, res = dl.ensure_archive(server.url(NAME), archive, log=lines.append)
    assert res is None and check.amc == 2 and lines == ["verifying allasfamc.zip (every member's CRC, sha256)"]
    assert dl.read_manifest(archive)["sha256"] == check.sha256
    assert server.requests == []


# --------------------------------------------------------------------------- extraction


def test_extract_keeps_subject_folders_and_pairs_takes(cmu_zip, tmp_path):
    p = tmp_path / NAME
    p.write_bytes(build_cmu_zip_with_readme(cmu_zip))
    out = tmp_path / "cmu-asfamc"
    res = dl.extract_archive(p, out)
    assert (res.extracted, res.skipped, res.ignored) == (4, 0, 1)
    for _, name in CMU_SUBSET:
        assert (out / name).is_file()
    assert not (out / "all_asfamc" / "readme.txt").exists()
    with zipfile.ZipFile(p) as zf:
        assert (out / CMU_SUBSET[1][1]).read_bytes() == zf.read(CMU_SUBSET[1][1])
    assert res.bytes_written == sum((out / name).stat().st_size for _, name in CMU_SUBSET)
    # Each take pairs with its own subject's skeleton, found in its subject folder.
    pairs = {amc.name: asf.name for amc, asf in dl.asfamc_pairs(out)}
    assert pairs == {"02_01.amc": "02.asf", "09_06.amc": "09.asf"}
    again = dl.extract_archive(p, out)
    assert (again.extracted, again.skipped, again.bytes_written) == (0, 4, 0)
    # A file cut short (a different size) is written again; no temporary files are left.
    target = out / CMU_SUBSET[3][1]
    target.write_bytes(target.read_bytes()[:100])
    third = dl.extract_archive(p, out)
    assert (third.extracted, third.skipped) == (1, 3)
    assert not list(out.rglob("*.tmp"))


def build_cmu_zip_with_readme(cmu_zip: bytes) -> bytes:
    buf = io.BytesIO(cmu_zip)
    with zipfile.ZipFile(buf, "a") as zf:
        zf.writestr("all_asfamc/readme.txt", "CMU")
    return buf.getvalue()


@pytest.mark.parametrize(
    "name",
    ["../evil.amc", "all_asfamc/../../evil.amc", "/tmp/evil.amc", "..\\evil.amc", "C:/evil.amc", "a/b/../../../evil.amc"],
)
def test_zip_slip_is_refused_before_writing_anything(cmu_zip, tmp_path, name):
    p = tmp_path / "slip.zip"
    buf = io.BytesIO(cmu_zip)
    with zipfile.ZipFile(buf, "a") as zf:
        info = zipfile.ZipInfo("placeholder")
        info.filename = name  # ZipInfo would normalise some of these; write the raw name
        zf.writestr(info, b"evil")
    p.write_bytes(buf.getvalue())
    out = tmp_path / "deep" / "out"
    with pytest.raises(dl.UnsafeArchiveError, match="refusing member .*leaves the target folder"):
        dl.extract_archive(p, out)
    with pytest.raises(dl.UnsafeArchiveError):
        dl.verify_archive(p)
    assert not list((tmp_path / "deep").rglob("*.amc")) and not (tmp_path / "evil.amc").exists()
    assert not Path("/tmp/evil.amc").exists()


def test_symlink_member_is_refused(cmu_zip, tmp_path):
    buf = io.BytesIO(cmu_zip)
    with zipfile.ZipFile(buf, "a") as zf:
        info = zipfile.ZipInfo("all_asfamc/subjects/02/link.amc")
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        zf.writestr(info, "/etc/passwd")
    p = tmp_path / "link.zip"
    p.write_bytes(buf.getvalue())
    with pytest.raises(dl.UnsafeArchiveError, match="symbolic link"):
        dl.extract_archive(p, tmp_path / "out")
    assert not (tmp_path / "out" / "all_asfamc").exists()


def test_zip_bombs_are_refused(cmu_zip, tmp_path):
    bomb = tmp_path / "bomb.zip"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("all_asfamc/subjects/01/01.asf", "x")
        zf.writestr("all_asfamc/subjects/01/01_01.amc", b"\0" * (8 << 20))  # ~1000x
    with pytest.raises(dl.UnsafeArchiveError, match=r"unpacks 1,0\d\d times its compressed size"):
        dl.extract_archive(bomb, tmp_path / "out")
    with pytest.raises(dl.UnsafeArchiveError, match="ratio|times"):
        dl.verify_archive(bomb)
    # The total: the real subset is refused under a 100 kB limit.
    p = tmp_path / NAME
    p.write_bytes(cmu_zip)
    with pytest.raises(dl.UnsafeArchiveError, match=r"unpacks to 0.4 MiB, more than the 0.1 MiB allowed"):
        dl.extract_archive(p, tmp_path / "out2", limits=dl.ExtractLimits(max_total_bytes=100_000))
    assert not (tmp_path / "out2" / "all_asfamc").exists()


def test_member_larger_than_its_header_says_is_reported(tmp_path):
    p = tmp_path / "liar.zip"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("s/01.asf", "x")
        zf.writestr("s/01_01.amc", b"y" * 5000)
    # Shrink the declared size in both headers: the data stays 5000 bytes.
    data = bytearray(p.read_bytes())
    for sig, off in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):
        i = data.find(sig, data.find(b"s/01_01.amc") - 60 if sig == b"PK\x03\x04" else 0)
        while i >= 0:
            if int.from_bytes(data[i + off : i + off + 4], "little") == 5000:
                data[i + off : i + off + 4] = (100).to_bytes(4, "little")
            i = data.find(sig, i + 4)
    p.write_bytes(bytes(data))
    # zipfile stops at the declared size, whose CRC then fails: reported, nothing kept.
    with pytest.raises(dl.ArchiveError, match=r"corrupt member 's/01_01.amc' \(Bad CRC-32"):
        dl.extract_archive(p, tmp_path / "out")
    assert not (tmp_path / "out" / "s" / "01_01.amc").exists()
    assert not list((tmp_path / "out").rglob("*.tmp"))
