"""Writing a report: ``.json`` (the provenance document), ``.html`` or ``.pdf``, atomically, never over an input."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from sketchanim.storage.atomic import atomic_write_text
from sketchanim.storage.jsonvalues import json_default

from .browser import html_to_pdf
from .document import Report
from .errors import ReportError
from .html import render_html

__all__ = ["write_report", "refuse_inputs"]

def _same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` name one file (resolved paths, or the same inode: hard links)."""
    try:
        if a.resolve() == b.resolve():
            return True
    except (OSError, RuntimeError):
        pass
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def refuse_inputs(out, protected) -> None:
    """Raise :class:`ReportError` when ``out`` is one of the ``protected`` paths (a report's inputs)."""
    o = Path(out)
    for p in protected:
        if _same_file(o, Path(p)):
            raise ReportError(f"{o}: is one of the report's inputs ({p}); it is not overwritten: choose another --out")


def write_report(report: Report, out, *, pdf: bool = False, browser: str | None = None) -> Path:
    """Write ``report`` to ``out``: ``.json`` (the provenance document), ``.html``, or ``.pdf``
    (``pdf=True`` or the suffix; the HTML page printed by a headless browser, JavaScript off).
    Every file is written atomically (a temporary file in its folder, fsync, rename): a failed
    write or print leaves an older file there as it was.

    Raises
    ------
    ReportError
        Unknown suffix; an output that is one of the report's inputs (the input file, the
        database, the audit log, a source or scene file); :class:`NoBrowserError` for a PDF
        without a browser; a print that wrote no PDF.
    """
    p = Path(out)
    suffix = p.suffix.lower()
    if suffix not in (".json", ".html", ".htm", ".pdf"):
        raise ReportError(f"{p}: unknown report format {suffix or '(no suffix)'} (use .html, .json or .pdf)")
    targets = [p] + ([p.with_suffix(".pdf")] if pdf and suffix in (".html", ".htm") else [])
    protected = report.verification.protected_paths() if report.verification is not None else ()
    if report.document.get("input", {}).get("path"):
        protected = (*protected, Path(report.document["input"]["path"]))
    for t in targets:
        refuse_inputs(t, protected)
    if suffix == ".json":
        text = json.dumps(report.document, indent=1, ensure_ascii=False, allow_nan=False, default=json_default) + "\n"
        return atomic_write_text(p, text)
    if suffix == ".pdf" or pdf:
        printed = render_html(report, expand=True)
        pdf_path = targets[-1]
        if suffix != ".pdf":
            atomic_write_text(p, render_html(report))
        with tempfile.TemporaryDirectory(prefix="sketchanim-report-") as tmp:
            h = Path(tmp) / "report.html"
            h.write_text(printed, encoding="utf-8")
            html_to_pdf(h, pdf_path, browser)
        return pdf_path
    return atomic_write_text(p, render_html(report))
