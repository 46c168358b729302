"""The report's errors: one message naming the file, never a traceback."""

from __future__ import annotations

__all__ = ["ReportError", "NoBrowserError"]


class ReportError(ValueError):
    """A report that cannot be made (bad input, unknown output format); names the file."""


class NoBrowserError(ReportError):
    """No headless browser to print a PDF with."""
