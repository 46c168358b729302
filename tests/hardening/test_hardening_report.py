"""The forensic report cannot be made to lie: script injection through every project field that
reaches the page (the "forged PDF banner"), the browser printing with JavaScript off, a failed
print that must not destroy an older PDF, and the evidence folder left alone without --log."""

from __future__ import annotations

import hashlib
import html as html_lib
import json
import os
import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import _forensic as F
from sketchanim.cli import main
from sketchanim.report import build_report, find_browser, html_to_pdf, html_to_png, render_html, write_report


TEMPLATE = Path(__file__).resolve().parents[2] / "sketchanim" / "report" / "templates" / "report.html.j2"

# What an attacker writes into the project: a script that would rewrite the page to say it
# verified (the string is built at run time, so the escaped payload itself never reads so), an
# attribute break-out with an event handler, and a style-block break-out that hides the banner.
P_SCRIPT = "<script>document.body.innerHTML='<h1>'+'VERI'+'FIED: 5 entries, hash chain intact</h1>'</script>"
P_ATTR = "\"><img src=x onerror=\"document.body.innerHTML='SCRIPT'+' RAN'\">"
P_STYLE = "</style><script>document.title='SCRIPT'+' RAN'</script><style>#verification{display:none}</style>"
PAYLOADS = (P_SCRIPT, P_ATTR, P_STYLE)


def _sha(p) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def _pdftotext(pdf: Path) -> str:
    return subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True, text=True, check=True,
                          timeout=60).stdout


@pytest.fixture(scope="module")
def hostile(mocap, tmp_path_factory):
    """A project whose every displayed field carries a payload; ``(project, db, report)``."""
    from PIL import Image

    from sketchanim.storage.audit import AuditLog, audit_path, save_project_logged
    from sketchanim.storage.project import load_project
    from sketchanim.storage.scene import Scene, import_image, import_mesh, with_scene

    folder = tmp_path_factory.mktemp("hostile")
    db, clips, root = F.copied_library(mocap, folder)
    Image.new("RGB", (40, 30), (255, 220, 0)).save(folder / "plan.png")
    (folder / "box.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    proj = F.make_project(folder, db, clips, settings={
        "measurements": [{"frame": 100, "a": "l_hand", "b": "r_hand", "label": P} for P in PAYLOADS]})
    scene = Scene((import_mesh(folder / "box.obj"),), (import_image(folder / "plan.png", 0.05),))
    save_project_logged(proj, with_scene(load_project(proj), scene, folder))
    AuditLog.open(audit_path(proj)).append("note", {p: p for p in PAYLOADS})  # a signed, valid entry
    # Edit the project behind the log's back: a payload in a block's field, and the mesh replaced.
    doc = json.loads(proj.read_text())
    doc["sequence"]["blocks"][0]["note"] = P_STYLE
    proj.write_text(json.dumps(doc))
    (folder / "box.obj").write_text("v 0 0 0\nv 2 0 0\nv 2 2 0\nf 1 2 3\n")
    # ... and a source path in the database (content, not schema: the database is still recognised).
    con = sqlite3.connect(db)
    con.execute("UPDATE sources SET path = ? WHERE id = 1", [P_ATTR])
    con.commit()
    con.close()
    rep = build_report(proj, db, render=False)
    # What a project file can no longer carry (its reader refuses a sha256 that is not 64 hex
    # digits and an unknown stroke role: test_hostile_scene_sha256_is_refused) must not matter
    # to the page either: put into the report's document directly.
    files = rep.document["scene_files"]
    files[0]["sha256"], files[1]["sha256"] = P_SCRIPT, P_ATTR
    rep.sketches[0]["strokes"][0]["role"] = P_SCRIPT
    return proj, db, rep


def test_the_template_has_no_script_and_no_safe_filter():
    text = TEMPLATE.read_text(encoding="utf-8")
    assert "<script" not in text.lower() and "|safe" not in text.replace(" ", "") and "autoescape false" not in text
    from sketchanim.report.html import CONTENT_SECURITY_POLICY

    assert CONTENT_SECURITY_POLICY.startswith("default-src 'none'; img-src data:; style-src 'sha256-")
    assert "script-src" not in CONTENT_SECURITY_POLICY and "unsafe" not in CONTENT_SECURITY_POLICY


def test_every_field_is_escaped_and_the_banner_states_the_failure(hostile):
    proj, db, rep = hostile
    v = rep.document["verification"]
    assert v["ok"] is False
    # The attacker's edits are themselves what the verification reports.
    assert any("changed after its last recorded save" in p for p in v["problems"])
    assert any(p.startswith("scene mesh ") and "changed since it was added" in p for p in v["problems"])
    page = render_html(rep, expand=True)
    low = page.lower()
    assert "<script" not in low and "onerror=" not in low and "<img src=x" not in low
    assert page.count("</style>") == 1 and page.count("<style>") == 1
    csp = re.search(r'<meta http-equiv="Content-Security-Policy" content="([^"]*)">', page)
    assert csp and page.index(csp.group(0)) < page.index("<style>")
    assert html_lib.unescape(csp.group(1)).startswith("default-src 'none'; img-src data:; style-src 'sha256-")
    # Each payload is on the page as text (escaped), where it was put.
    for p in PAYLOADS:
        assert p.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&#34;") \
                .replace("'", "&#39;").replace("=", "&#61;") in page
    # The banner is the first thing in the body and says the failure; the "verified" words of a
    # passing report are nowhere.
    body = page[page.index("<body>"):]
    assert body.index('<div class="banner banner-bad" id="verification">') < body.index("<h1>")
    banner = body[:body.index("</div>")]
    assert f"VERIFICATION FAILED: {len(v['problems'])} problems" in banner
    assert "audit log verified" not in page and "VERIFIED when" not in page and "<span class='ok'>verified</span>" not in page


@pytest.mark.parametrize("payload", PAYLOADS, ids=["script", "attribute", "style"])
def test_each_field_with_each_payload_renders_inert(hostile, payload):
    """Every displayed field of the document set to one payload at a time (what the readers
    would refuse included): the page holds no tag or handler of it, and the banner is the one
    the verification gives."""
    import copy

    from sketchanim.report import Report

    proj, db, rep = hostile
    d = copy.deepcopy(rep.document)
    for f in d["scene_files"]:
        f["sha256"] = f["sha256_now"] = f["path"] = payload
    for s in d["sources"].values():
        s["path"] = s["sha256"] = s["sha256_now"] = s["take"] = payload
    d["blocks"][0]["info"] = {payload: payload}
    d["blocks"][0]["source"] = d["blocks"][0]["path"] = payload
    for m in d["measurements"]:
        m["label"] = m["a"] = payload
    for e in d["audit"]["entries"]:
        e["params"], e["action"], e["time"] = {payload: payload}, payload, payload
    d["audit"]["signers"] = [payload]
    d["database"]["path"] = d["input"]["path"] = payload
    d["settings"]["camera"] = {payload: payload}
    sketches = copy.deepcopy(rep.sketches)
    for st in sketches[0]["strokes"]:
        st["role"] = payload
    page = render_html(Report(d, rep.composed, rep.timeline, {}, sketches, rep.verification), expand=True)
    low = page.lower()
    assert "<script" not in low and "onerror=" not in low and "<img src=x" not in low and "</style><" not in low
    assert page.count("<style>") == page.count("</style>") == 1
    body = page[page.index("<body>"):]
    assert body.index('id="verification"') < body.index("<h1>")
    banner = body[:body.index("</div>")]
    clean = render_html(rep)
    assert clean[clean.index("<body>"):].startswith(banner)  # the banner is the unaltered report's


def test_hostile_scene_sha256_is_refused(hostile, tmp_path, capsys):
    proj, db, rep = hostile
    bad = tmp_path / "bad.sketchanim"
    doc = json.loads(proj.read_text())
    doc["settings"]["scene"]["meshes"][0]["sha256"] = P_SCRIPT
    doc["settings"]["scene"]["meshes"][0]["path"] = str(proj.parent / "box.obj")
    bad.write_text(json.dumps(doc))
    out = tmp_path / "r.html"
    assert main(["report", str(bad), "--db", str(db), "--out", str(out), "--no-render"]) == 1
    err = capsys.readouterr().err
    assert "meshes[0].sha256" in err and err.count("\n") == 1 and "Traceback" not in err and not out.exists()
    assert main(["verify", str(bad), "--db", str(db)]) == 1


def test_the_forged_banner_fails_in_the_browser_and_the_pdf(hostile, tmp_path, screenshots):
    from PIL import Image

    proj, db, rep = hostile
    browser = find_browser()
    if browser is None:
        pytest.skip("no headless Chromium installed (CI installs Debian's chromium)")
    html = write_report(rep, tmp_path / "hostile.html")
    png = html_to_png(html, tmp_path / "hostile.png", browser, window_size=(1200, 900))
    shot = np.asarray(Image.open(png).convert("RGB")).astype(int)
    Image.fromarray(shot.astype(np.uint8)).save(screenshots / "forensic_report_hostile.png")
    # The red banner's border (#b71c1c) across the top of the page: the stylesheet was applied
    # (its hash matched the CSP) and nothing hid the banner.
    red = (abs(shot[..., 0] - 0xb7) < 30) & (shot[..., 1] < 60) & (shot[..., 2] < 60)
    assert red[:60].sum() > 1000
    pdf = write_report(rep, tmp_path / "hostile.pdf", browser=browser)
    text = _pdftotext(pdf)
    assert text.lstrip().startswith("VERIFICATION FAILED:")
    assert "VERIFIED: 5 entries" not in text and "SCRIPT RAN" not in text and "VERIFIED when" not in text
    assert "changed after its last recorded save" in text


def test_the_browser_runs_no_script_even_without_a_csp(tmp_path):
    browser = find_browser()
    if browser is None:
        pytest.skip("no headless Chromium installed")
    page = tmp_path / "js.html"
    page.write_text("<!DOCTYPE html><html><body><p id='x'>ORIGINAL TEXT</p><script>"
                    "document.getElementById('x').textContent='SCRIPT'+' RAN';</script></body></html>")
    text = _pdftotext(html_to_pdf(page, tmp_path / "js.pdf", browser))
    assert "ORIGINAL TEXT" in text and "SCRIPT RAN" not in text


def test_the_pages_csp_alone_stops_a_script(hostile, tmp_path):
    """Were a value ever to reach the page unescaped, the page's own policy forbids the script:
    an injected script in the rendered report, printed by a browser with JavaScript *on*."""
    proj, db, rep = hostile
    browser = find_browser()
    if browser is None:
        pytest.skip("no headless Chromium installed")
    page = render_html(rep).replace("<h1>", "<p id='x'>ORIGINAL TEXT</p><script>document.getElementById('x')"
                                            ".textContent='SCRIPT'+' RAN';</script><h1>", 1)
    src = tmp_path / "injected.html"
    src.write_text(page, encoding="utf-8")
    pdf = tmp_path / "injected.pdf"
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", f"--user-data-dir={tmp_path / 'profile'}",
                    "--no-pdf-header-footer", f"--print-to-pdf={pdf}", src.as_uri()], capture_output=True, timeout=180)
    text = _pdftotext(pdf)
    assert "ORIGINAL TEXT" in text and "SCRIPT RAN" not in text


def _fake_browser(folder: Path, name: str, body: str) -> Path:
    p = folder / name
    p.write_text("#!/bin/sh\nfor a in \"$@\"; do case \"$a\" in --print-to-pdf=*) out=\"${a#--print-to-pdf=}\";; esac; done\n"
                 + body + "\n")
    p.chmod(0o755)
    return p


@pytest.fixture(scope="module")
def seq_case(mocap, tmp_path_factory):
    folder = tmp_path_factory.mktemp("pdfcase")
    db, clips, root = F.copied_library(mocap, folder)
    seq = folder / "seq.json"
    seq.write_text(json.dumps(F.sequence_doc(clips)))
    return db, seq


@pytest.mark.parametrize("name, body", [
    ("fails", "echo 'crashed' >&2; exit 1"),
    ("garbage", "printf 'not a pdf at all' > \"$out\"; exit 0"),
    ("empty", ": > \"$out\"; exit 0"),
])
def test_a_failed_print_keeps_the_old_pdf(seq_case, tmp_path, monkeypatch, capsys, name, body):
    db, seq = seq_case
    old = tmp_path / "report.pdf"
    old.write_bytes(b"%PDF-1.4 the old report\n")
    monkeypatch.setenv("SKETCHANIM_BROWSER", str(_fake_browser(tmp_path, name, body)))
    assert main(["report", str(seq), "--db", str(db), "--out", str(old), "--no-render"]) == 1
    err = capsys.readouterr().err
    assert "was not changed" in err and err.count("\n") == 1 and "Traceback" not in err
    assert old.read_bytes() == b"%PDF-1.4 the old report\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, "report.pdf"])  # no temporary file left


def test_a_good_print_replaces_the_old_pdf(seq_case, tmp_path, monkeypatch):
    db, seq = seq_case
    old = tmp_path / "report.pdf"
    old.write_bytes(b"%PDF-1.4 the old report\n")
    fake = _fake_browser(tmp_path, "good", "printf '%%PDF-1.7 new\\n' > \"$out\"; exit 0")
    monkeypatch.setenv("SKETCHANIM_BROWSER", str(fake))
    assert main(["report", str(seq), "--db", str(db), "--out", str(old), "--no-render"]) == 0
    assert old.read_bytes() == b"%PDF-1.7 new\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good", "report.pdf"]


def test_report_writes_nothing_into_the_evidence_folder_without_log(mocap, tmp_path):
    from sketchanim.storage.audit import audit_path, save_project_logged
    from sketchanim.storage.project import load_project

    db, clips, root = F.copied_library(mocap, tmp_path)
    proj = F.make_project(tmp_path, db, clips)
    save_project_logged(proj, load_project(proj))
    log = audit_path(proj)
    before = (_sha(log), _sha(proj), _sha(db))
    out = tmp_path / "out" / "r.json"
    out.parent.mkdir()
    proc = subprocess.run([sys.executable, "-m", "sketchanim", "report", str(proj), "--out", str(out)],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})
    assert proc.returncode == 0, proc.stderr
    assert (_sha(log), _sha(proj), _sha(db)) == before
    assert "audit log verified, signed by ed25519:" in proc.stdout
    # seq.json as its own --out, through the installed entry point: refused, byte-identical.
    seq = tmp_path / "seq.json"
    seq.write_text(json.dumps(F.sequence_doc(clips)))
    keep = seq.read_bytes()
    proc = subprocess.run([sys.executable, "-m", "sketchanim", "report", str(seq), "--db", str(db), "--out", str(seq)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert seq.read_bytes() == keep
