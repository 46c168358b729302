"""What a file given as a project or sequence looks like when it is neither.

``export``, ``report`` and ``verify`` take a ``PROJECT.sketchanim`` or a
``sketchanim.sequence/1`` JSON file. Given a motion file, an image or a database instead, they
say what was expected and what the file looks like (:func:`check_project_or_sequence`), rather
than the JSON reader's "not valid JSON". Only the first :data:`SNIFF_BYTES` bytes are read; no
third-party module is imported.
"""

from __future__ import annotations

from pathlib import Path

#: Files larger than this (the sequence reader's limit, the smallest of the JSON readers' limits)
#: are left to the readers unless their first bytes name a format.
GENERIC_LIMIT_BYTES = 16 << 20

__all__ = ["EXPECTED", "SNIFF_BYTES", "InputKindError", "check_project_or_sequence", "sniff_kind"]

#: bytes read from the start of the file to tell what it is
SNIFF_BYTES = 4096

#: what export, report and verify take
EXPECTED = "expected a project (.sketchanim) or a sequence file (sketchanim.sequence/1 JSON)"

# leading bytes -> what the file is
_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"SQLite format 3\x00", "an SQLite database"),
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"GIF87a", "a GIF image"),
    (b"GIF89a", "a GIF image"),
    (b"%PDF", "a PDF document"),
    (b"glTF", "a glTF binary (.glb) file"),
    (b"PK\x03\x04", "a ZIP archive"),
    (b"\x1f\x8b", "a gzip-compressed file"),
)


class InputKindError(ValueError):
    """A file given as a project or sequence is something else.

    Parameters
    ----------
    file : str
    looks_like : str
        What the file looks like ("a BVH motion file", "an empty file", "text that is not JSON").

    Attributes
    ----------
    reason : str
        The message without the file name.
    """

    def __init__(self, file: str, looks_like: str):
        self.file, self.looks_like = str(file), looks_like
        self.reason = f"{EXPECTED}, not {looks_like}"
        super().__init__(f"{file}: {self.reason}")


def _text_kind(head: bytes) -> str | None:
    """What a text file whose first bytes are ``head`` is, None when it may be JSON."""
    text = head.decode("utf-8", "replace").lstrip("\ufeff \t\r\n")
    if not text:
        return "an empty file"
    if text[0] in "{[":
        return None  # JSON (or broken JSON): the JSON reader names the place
    first = text.split(None, 1)[0].upper()
    if first == "HIERARCHY":
        return "a BVH motion file"
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    keys = {ln.split(None, 1)[0].lower() for ln in lines[:20]}
    if keys & {":version", ":units", ":root", ":bonedata", ":hierarchy", ":documentation"}:
        return "an ASF skeleton file"
    if keys & {":fully-specified", ":degrees", ":radians"} or (lines and lines[0].isdigit() and len(lines) > 1):
        return "an AMC motion file"
    if text[0] == "<":
        return "an HTML or XML file"
    return "text that is not JSON"


def sniff_kind(path) -> str | None:
    """What the file ``path`` looks like when it cannot be a project or sequence, else None.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    str or None
        A phrase ("a BVH motion file", "an ASF skeleton file", "an AMC motion file", "an SQLite
        database", "a PNG image", "a JPEG image", "an empty file", "text that is not JSON",
        ...), or None when it starts like JSON, is not a file, or cannot be read
        (the caller's own reading reports those).
    """
    p = Path(path)
    try:
        if not p.is_file():
            return None
        with open(p, "rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError:
        return None
    for magic, what in _MAGIC:
        if head.startswith(magic):
            return what
    if p.stat().st_size > GENERIC_LIMIT_BYTES:
        # past every JSON reader's size limit: the reader's own message ("N bytes, more than
        # the limit") says more than a guess from the first bytes would
        return None
    if b"\x00" in head:
        return "a binary file"
    return _text_kind(head)


def check_project_or_sequence(path) -> None:
    """Refuse a file that cannot be a project or sequence file, naming what it looks like.

    Raises
    ------
    InputKindError
        ``"<file>: expected a project (.sketchanim) or a sequence file (sketchanim.sequence/1
        JSON), not a BVH motion file"`` (see :func:`sniff_kind`).
    """
    kind = sniff_kind(path)
    if kind is not None:
        raise InputKindError(str(path), kind)
