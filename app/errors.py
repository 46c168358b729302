"""How a failure is told: one line for the person (:func:`readable`), the traceback to the log
file (:func:`setup_logging`)."""

from __future__ import annotations

import logging
import logging.handlers
from pathlib import Path

from sketchanim.storage.library import log_dir

LOG_FILENAME = "sketchanim.log"

__all__ = ["LOG_FILENAME", "readable", "setup_logging"]


def setup_logging(folder: str | Path | None = None) -> Path:
    """Log to ``<folder>/sketchanim.log`` (default :func:`sketchanim.storage.library.log_dir`),
    rotating at 1 MB with 3 old files; returns the log file's path. Idempotent per path."""
    folder = Path(log_dir() if folder is None else folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOG_FILENAME
    logger = logging.getLogger("sketchanim")
    for h in logger.handlers:
        if isinstance(h, logging.handlers.RotatingFileHandler) and Path(h.baseFilename) == path.resolve():
            return path
    handler = logging.handlers.RotatingFileHandler(path, maxBytes=1_000_000, backupCount=3, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    return path


def readable(exc: BaseException) -> str:
    """A one-line message for the user (typed project errors already name the file or item)."""
    text = str(exc) or type(exc).__name__
    if isinstance(exc, (ValueError, OSError, KeyError, LookupError)) or type(exc).__module__.startswith("sketchanim"):
        return text.strip("'\"") if isinstance(exc, KeyError) else text
    return f"{type(exc).__name__}: {text}"
