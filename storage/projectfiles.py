"""Project files: atomic save, reading with limits, autosave and crash recovery.

:func:`save_project` writes atomically (temporary file in the same folder, fsync,
``os.replace``, fsync of the folder) and then removes the autosave. :class:`Autosaver` (no Qt:
the window calls :meth:`Autosaver.maybe_save` from a timer) writes
``<name>.sketchanim.autosave`` beside the project, or ``untitled-<id>.sketchanim.autosave`` in
:func:`recovery_dir` for a project never saved. :func:`recovery_available` says whether an
autosave newer than the project exists and :func:`recover` loads it.
"""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path
from typing import Callable

from .atomic import atomic_write_text
from .jsonlimits import JsonInputError, find_nonfinite, load_json_file
from .jsonvalues import json_default
from .paths import data_dir
from .projectchecks import ProjectError
from .projectdoc import Project

PROJECT_SUFFIX = ".sketchanim"
AUTOSAVE_SUFFIX = ".autosave"
DEFAULT_AUTOSAVE_S = 60.0
# Largest project file read: sketches of 100,000-point strokes, long edit logs and their
# timelines fit; the decoded document takes about ten times its size in memory.
MAX_PROJECT_BYTES = 64 << 20


# ----------------------------------------------------------------------------- files


def _dumps(project: Project, base_dir, file: str) -> str:
    try:
        return json.dumps(project.to_dict(base_dir), indent=1, ensure_ascii=False, allow_nan=False,
                          default=json_default) + "\n"
    except (TypeError, ValueError) as exc:
        raise ProjectError(file, None, f"cannot be written as JSON: {exc}") from None


def _read(path: Path, base_dir: Path) -> Project:
    try:
        # NaN is let through the decoder so that the fields' own checks name it first (a sketch's
        # "stroke 0 (spine): point 4 has a non-finite time"); any left after them is refused below.
        doc = load_json_file(path, max_bytes=MAX_PROJECT_BYTES, what="a project file", allow_nonfinite=True)
    except FileNotFoundError:
        raise ProjectError(str(path), None, "no such file") from None
    except OSError as exc:
        raise ProjectError(str(path), None, f"cannot read ({exc.strerror or exc})") from None
    except JsonInputError as exc:  # too large, not UTF-8, too deep, huge numbers, not JSON
        raise ProjectError(exc.file, exc.place if exc.place and exc.place.startswith("$") else None,
                           exc.reason if exc.place and exc.place.startswith("$") else exc.detail) from None
    project = Project.from_dict(doc, str(path), base_dir)
    bad = find_nonfinite(doc)
    if bad is not None:  # in a free-form field (settings, a block's info): not JSON, not writable
        raise ProjectError(str(path), *bad)
    return project


def load_project(path) -> Project:
    """Read and validate a ``.sketchanim`` file (relative paths resolved against its folder).

    Raises :class:`ProjectError` (or :class:`ProjectVersionError`) naming the file and the JSON
    path of the bad field.
    """
    p = Path(path)
    return _read(p, p.resolve().parent)


def save_project(path, project: Project) -> Path:
    """Write ``project`` to ``path`` atomically, then remove its now stale autosave.

    Raises :class:`ProjectError` when a value cannot be written as JSON (nothing is written),
    ``OSError`` when the file cannot be written (the previous file is left intact).
    """
    p = Path(path)
    text = _dumps(project, p.resolve().parent, str(p))
    atomic_write_text(p, text)
    discard_autosave(p)
    return p


def autosave_path(path) -> Path:
    """``<name>.sketchanim.autosave`` beside the project file ``path``."""
    p = Path(path)
    return p.with_name(p.name + AUTOSAVE_SUFFIX)


def recovery_dir() -> Path:
    """Where autosaves of never-saved projects go: ``<data dir>/recovery``.

    The data dir is :func:`sketchanim.storage.paths.data_dir`.
    """
    return data_dir() / "recovery"


def recovery_available(path) -> bool:
    """True when an autosave of the project ``path`` exists and is newer than the project
    (or the project file is gone): the last session ended with unsaved changes."""
    a = autosave_path(path)
    try:
        at = a.stat().st_mtime_ns
    except OSError:
        return False
    try:
        return at > Path(path).stat().st_mtime_ns
    except OSError:
        return True


def recover(path) -> Project:
    """The project ``path`` as its autosave holds it (relative paths resolved against the
    project's folder). Raises :class:`ProjectError` naming the autosave when there is none or it
    is unreadable. The autosave stays until the project is saved or :func:`discard_autosave`."""
    p = Path(path)
    a = autosave_path(p)
    if not a.exists():
        raise ProjectError(str(a), None, f"no autosave to recover {p.name} from")
    return _read(a, p.resolve().parent)


def discard_autosave(path) -> bool:
    """Remove the autosave of project ``path``; True when there was one."""
    try:
        autosave_path(path).unlink()
        return True
    except FileNotFoundError:
        return False


def untitled_recoveries(folder=None) -> list[Path]:
    """Autosaves of never-saved projects in ``folder`` (default :func:`recovery_dir`), newest
    first; open one with :func:`load_project` (its paths are absolute)."""
    d = Path(folder) if folder is not None else recovery_dir()
    if not d.is_dir():
        return []
    found = [p for p in d.glob(f"*{PROJECT_SUFFIX}{AUTOSAVE_SUFFIX}") if p.is_file()]
    return sorted(found, key=lambda p: (p.stat().st_mtime_ns, p.name), reverse=True)


class Autosaver:
    """Periodic autosave of a project while it has unsaved changes (no Qt, no threads).

    The window calls :meth:`mark_dirty` on every change, :meth:`maybe_save` from a timer (every
    few seconds) and :meth:`mark_saved` after an explicit save. An autosave is written once the
    oldest unsaved change is ``interval_s`` old, so at most that much work is lost in a crash.

    Parameters
    ----------
    snapshot : callable () -> Project
        Builds the project's current content (called only when an autosave is written).
    project_path : path, optional
        The project file; None for a project never saved (autosaves then go to
        ``recovery_dir / "untitled-<id>.sketchanim.autosave"``).
    interval_s : float
        Seconds between an unsaved change and its autosave.
    recovery_dir : path, optional
        Folder for untitled autosaves (default :func:`recovery_dir`).
    clock : callable () -> float
        Seconds (``time.monotonic``); ``now`` arguments use the same clock.

    Attributes
    ----------
    last_error : OSError or None
        Why the last autosave failed (disk full, folder gone); the changes stay dirty and the
        next :meth:`maybe_save` tries again. A failed autosave never raises into the window's
        timer.
    """

    def __init__(self, snapshot: Callable[[], Project], project_path=None, *,
                 interval_s: float = DEFAULT_AUTOSAVE_S, recovery_dir=None,
                 clock: Callable[[], float] = time.monotonic):
        if not interval_s > 0:
            raise ValueError(f"interval_s must be positive, got {interval_s}")
        self._snapshot = snapshot
        self._path = None if project_path is None else Path(project_path)
        self.interval_s = float(interval_s)
        self._recovery_dir = None if recovery_dir is None else Path(recovery_dir)
        self._clock = clock
        self._token = uuid.uuid4().hex[:12]
        self._dirty_since: float | None = None
        self.last_error: OSError | None = None
        self.last_saved: Path | None = None

    @property
    def project_path(self) -> Path | None:
        return self._path

    @property
    def dirty(self) -> bool:
        return self._dirty_since is not None

    @property
    def autosave_path(self) -> Path:
        """Where the next autosave goes."""
        if self._path is not None:
            return autosave_path(self._path)
        folder = self._recovery_dir if self._recovery_dir is not None else recovery_dir()
        return folder / f"untitled-{self._token}{PROJECT_SUFFIX}{AUTOSAVE_SUFFIX}"

    def mark_dirty(self, now: float | None = None) -> None:
        """Record an unsaved change (the first one since the last save starts the countdown)."""
        if self._dirty_since is None:
            self._dirty_since = self._clock() if now is None else float(now)

    def mark_saved(self, project_path=None) -> None:
        """The project was saved explicitly (to ``project_path`` when given: Save As).

        Clears the dirty state and removes the autosave this autosaver wrote for the old name
        (an untitled one in the recovery folder, or the previous name's).
        """
        old = self.autosave_path
        if project_path is not None:
            self._path = Path(project_path)
        if old != self.autosave_path:
            try:
                old.unlink()
            except OSError:
                pass
        self._dirty_since = None
        self.last_error = None

    def maybe_save(self, now: float | None = None) -> Path | None:
        """Write the autosave when due; returns its path, or None when nothing was written."""
        now = self._clock() if now is None else float(now)
        if self._dirty_since is None or now - self._dirty_since < self.interval_s:
            return None
        return self.save_now(now)

    def save_now(self, now: float | None = None) -> Path | None:
        """Write the autosave now (if there are changes); None when nothing was written or it failed."""
        if self._dirty_since is None:
            return None
        target = self.autosave_path
        base = None if self._path is None else self._path.resolve().parent
        text = _dumps(self._snapshot(), base, str(target))
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(target, text)
        except OSError as exc:
            self.last_error = exc
            return None
        self.last_error = None
        self.last_saved = target
        self._dirty_since = None
        return target

    def discard(self) -> None:
        """Remove the current autosave (the user chose not to keep the changes)."""
        try:
            self.autosave_path.unlink()
        except OSError:
            pass
        self._dirty_since = None
