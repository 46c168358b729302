"""Printing the report page with a headless Chromium-family browser, JavaScript off, written atomically.

The browser prints the same static page the HTML report is (no script in it, a
Content-Security-Policy that forbids one), and runs no script: its fresh profile's content
setting blocks JavaScript (``Default/Preferences``: ``default_content_setting_values.javascript
= 2``), and ``--disable-javascript`` is passed for the browsers that read it. Measured with
Debian's Chromium 156 (``tests/hardening/test_hardening_report.py`` prints a page without a CSP
whose script rewrites its text): ``--disable-javascript`` alone is ignored (the script runs);
``--blink-settings=scriptEnabled=false`` makes the headless print write no file at all, so it is
not passed; the profile setting stops the script and the page prints.

The PDF (and the screenshot) is printed into a temporary file in the target's folder, checked
(non-empty, starting with ``%PDF`` / the PNG signature), fsynced and moved over the target with
``os.replace``: a failed print leaves an older file at the target as it was.

Public API::

    find_browser() -> str | None
    html_to_pdf(html_path, pdf_path, browser=None) -> Path
    html_to_png(html_path, png_path, browser=None, window_size=(1200, 2000)) -> Path
    BROWSER_FLAGS -> tuple[str, ...], PROFILE_PREFERENCES -> str
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from sketchanim.storage.atomic import fsync_dir, target_mode

from .errors import NoBrowserError, ReportError

__all__ = ["BROWSER_FLAGS", "PROFILE_PREFERENCES", "find_browser", "html_to_pdf", "html_to_png", "ReportError", "NoBrowserError"]

BROWSER_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--disable-javascript",
                 "--disable-extensions", "--no-first-run")
# The fresh profile's preferences: JavaScript blocked for every page (2 = block).
PROFILE_PREFERENCES = '{"profile": {"default_content_setting_values": {"javascript": 2}}}'

_SIGNATURES = {"PDF": b"%PDF", "screenshot": b"\x89PNG\r\n\x1a\n"}


def find_browser() -> str | None:
    """A headless-capable Chromium-family browser: ``$SKETCHANIM_BROWSER``, else the first of
    chromium, chromium-browser, google-chrome(-stable), microsoft-edge, msedge on the PATH."""
    env = os.environ.get("SKETCHANIM_BROWSER")
    if env:
        return env if (shutil.which(env) or Path(env).is_file()) else None
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "microsoft-edge", "msedge"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _run_browser(browser: str | None, flag: str, extra: list[str], html_path, target: Path, what: str) -> Path:
    """Run the browser with ``flag=<temporary file>`` and move the checked result over ``target``."""
    b = browser or find_browser()
    if b is None:
        raise NoBrowserError(f"{target}: no headless browser found to make the {what} (install Chromium, e.g. "
                             "'apt-get install chromium', or set SKETCHANIM_BROWSER); the HTML report is the "
                             "complete report")
    folder = target.parent
    # The browser picks the image format by the suffix: the temporary file keeps the target's.
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{target.suffix}", dir=folder)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        tmp.unlink()  # the browser creates it: an empty file left behind would read as its output
        with tempfile.TemporaryDirectory(prefix="sketchanim-browser-") as profile:
            (Path(profile) / "Default").mkdir()
            (Path(profile) / "Default" / "Preferences").write_text(PROFILE_PREFERENCES, encoding="utf-8")
            cmd = [b, *BROWSER_FLAGS, f"--user-data-dir={profile}", *extra, f"{flag}={tmp}",
                   Path(html_path).resolve().as_uri()]
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
            except (OSError, subprocess.TimeoutExpired) as exc:
                raise ReportError(f"{target}: {b} failed ({exc}); {target} was not changed") from None
        head = b""
        if tmp.is_file():
            with open(tmp, "rb") as fh:
                head = fh.read(8)
        if not head.startswith(_SIGNATURES[what]):
            tail = (proc.stderr or proc.stdout or "").strip().splitlines()[-3:]
            got = "nothing" if not tmp.is_file() else f"{tmp.stat().st_size} bytes that are not a {what}"
            raise ReportError(f"{target}: {b} wrote {got} (exit {proc.returncode}: {' / '.join(tail)}); "
                              f"{target} was not changed")
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, target_mode(target))
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    fsync_dir(folder)
    return target


def html_to_pdf(html_path, pdf_path, browser: str | None = None) -> Path:
    """Print an HTML file to PDF with a headless browser (:func:`find_browser`), JavaScript off;
    the PDF replaces ``pdf_path`` only once it is complete (see the module docstring)."""
    return _run_browser(browser, "--print-to-pdf", ["--no-pdf-header-footer"], html_path, Path(pdf_path).resolve(),
                        "PDF")


def html_to_png(html_path, png_path, browser: str | None = None, window_size=(1200, 2000)) -> Path:
    """A screenshot of an HTML file by a headless browser, JavaScript off (what a reader sees first)."""
    return _run_browser(browser, "--screenshot", [f"--window-size={window_size[0]},{window_size[1]}"], html_path,
                        Path(png_path).resolve(), "screenshot")
