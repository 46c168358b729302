"""The HIERARCHY of a BVH file: joints, offsets and channels, up to the ``Frames:`` and
``Frame Time:`` lines of its MOTION block."""

from __future__ import annotations

import re

import numpy as np

from .bvh_document import _CHANNEL_NAMES, BvhError, _Header, _Joint

_EOL = re.compile(r"\r\n|\r|\n")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_FRAMES = re.compile(r"\s*frames\s*:?\s*(.*)", re.IGNORECASE)
_FRAME_TIME = re.compile(r"\s*frame\s*time\s*:?\s*(.*)", re.IGNORECASE)
# Real skeletons have at most a few hundred joints (fingers, toes, face); a hostile file with
# 10^6 would take gigabytes and minutes, so it is refused (counted cheaply before tokenising).
MAX_JOINTS = 10_000
_JOINT_LINE = re.compile(r"^[ \t]*(?:ROOT|JOINT)\b", re.IGNORECASE | re.MULTILINE)


class _Tokens:
    """Header tokens with their line numbers; ROOT/JOINT names take the rest of their line."""

    def __init__(self, lines: list[tuple[int, list[str]]], source: str):
        self.flat: list[tuple[str, int, int]] = []  # (token, line number, index in its line)
        self.by_line: dict[int, list[str]] = {}
        for ln, toks in lines:
            self.by_line[ln] = toks
            self.flat.extend((t, ln, k) for k, t in enumerate(toks))
        self.i = 0
        self.source = source
        self.last_line = lines[-1][0] if lines else 1

    def peek(self):
        return self.flat[self.i] if self.i < len(self.flat) else None

    def next(self, what: str):
        if self.i >= len(self.flat):
            raise BvhError(f"file ends where {what} was expected", self.source, self.last_line)
        tok = self.flat[self.i]
        self.i += 1
        return tok

    def rest_of_line(self, ln: int, k: int) -> list[str]:
        """Tokens after index ``k`` on line ``ln``; consumes them."""
        rest = self.by_line[ln][k + 1 :]
        self.i += len(rest)
        return rest

    def numbers(self, n: int, what: str) -> tuple[float, ...]:
        out = []
        for _ in range(n):
            tok, ln, _k = self.next(what)
            try:
                v = float(tok)
            except ValueError:
                raise BvhError(f"{what}: {tok!r} is not a number", self.source, ln) from None
            if not np.isfinite(v):
                raise BvhError(f"{what}: {tok!r} is not a finite number", self.source, ln)
            out.append(v)
        return tuple(out)


def _header_lines(text: str, source: str):
    """Split off the hierarchy: its tokenised lines up to MOTION, then Frames and Frame Time.

    Returns (hierarchy lines [(line number, tokens)], declared frames, frame time, data start
    offset, line number at the data start).
    """
    lines: list[tuple[int, list[str]]] = []
    pos = 0
    ln = 0
    motion_line = None
    frames = frame_time = None
    frames_line = None
    for m in _EOL.finditer(text):
        ln += 1
        line = text[pos : m.start()]
        pos = m.end()
        if motion_line is None:
            toks = line.split()
            if toks and toks[0].upper() == "MOTION":
                motion_line = ln
                if len(toks) > 1:
                    raise BvhError(f"unexpected {toks[1]!r} after MOTION", source, ln)
            elif toks:
                lines.append((ln, toks))
            continue
        if not line.strip():
            continue
        if frames is None:
            fm = _FRAMES.match(line)
            if not fm:
                raise BvhError(f"expected 'Frames: N' after MOTION, found {line.strip()!r}", source, ln)
            value = fm.group(1).strip()
            try:
                frames = int(value)
            except ValueError:
                raise BvhError(f"frame count {value!r} is not a whole number", source, ln) from None
            if frames < 0:
                raise BvhError(f"negative frame count {frames}", source, ln)
            frames_line = ln
            continue
        fm = _FRAME_TIME.match(line)
        if not fm:
            raise BvhError(f"expected 'Frame Time: T' after 'Frames:', found {line.strip()!r}", source, ln)
        value = fm.group(1).strip()
        try:
            frame_time = float(value)
        except ValueError:
            raise BvhError(f"frame time {value!r} is not a number", source, ln) from None
        if not (np.isfinite(frame_time) and frame_time > 0 and np.isfinite(1.0 / frame_time)):
            raise BvhError(f"frame time must be a positive number, got {value!r}", source, ln)
        return lines, frames, frame_time, pos, ln + 1, motion_line
    # No line end after the Frame Time line (a file that ends there) or something missing.
    if pos < len(text):
        ln += 1
        line = text[pos:]
        if motion_line is None:
            toks = line.split()
            if toks and toks[0].upper() == "MOTION" and len(toks) == 1:
                motion_line = ln
            elif toks:
                lines.append((ln, toks))
        elif frames is not None and line.strip():
            fm = _FRAME_TIME.match(line)
            if fm:
                try:
                    frame_time = float(fm.group(1).strip())
                except ValueError:
                    raise BvhError(f"frame time {fm.group(1).strip()!r} is not a number", source, ln) from None
                if not (np.isfinite(frame_time) and frame_time > 0 and np.isfinite(1.0 / frame_time)):
                    raise BvhError("frame time must be a positive number", source, ln)
                return lines, frames, frame_time, len(text), ln + 1, motion_line
    if motion_line is None:
        return lines, None, None, len(text), ln, None
    if frames is None:
        raise BvhError("MOTION section has no 'Frames:' line", source, motion_line)
    raise BvhError("MOTION section has no 'Frame Time:' line", source, frames_line)


def _check_joint_count(text: str, source: str) -> None:
    for k, m in enumerate(_JOINT_LINE.finditer(text)):
        if k == MAX_JOINTS:
            line = text.count("\n", 0, m.start()) + 1
            raise BvhError(f"more than {MAX_JOINTS} joints: not a skeleton this program reads", source, line)


def _parse_header(text: str, source: str, warns: list[str]) -> _Header:
    # The regular expression tries every line start of the file (~14 ms on a 1.3 MB iClone
    # take); counting the words in ASCII text, a bound on its matches, skips it in real files.
    if not text.isascii():
        _check_joint_count(text, source)
    else:
        upper = text.upper()
        if upper.count("JOINT") + upper.count("ROOT") > MAX_JOINTS:
            _check_joint_count(text, source)
    lines, frames, frame_time, data_start, data_line, motion_line = _header_lines(text, source)
    tk = _Tokens(lines, source)
    first = tk.peek()
    if first is None:
        raise BvhError("empty file (no HIERARCHY)", source, 1)
    if first[0].upper() != "HIERARCHY":
        raise BvhError(f"not a BVH file: expected HIERARCHY, found {first[0]!r}", source, first[1])
    tk.next("HIERARCHY")
    joints: list[_Joint] = []
    stack: list[int] = []  # open joints
    names: set[str] = set()
    done = False
    while True:
        tok = tk.peek()
        if tok is None:
            break
        word, ln, k = tok
        up = word.upper()
        if done:
            if up == "ROOT":
                raise BvhError("a second ROOT is not supported", source, ln)
            if word == "}":
                raise BvhError("unmatched '}'", source, ln)
            raise BvhError(f"unexpected {word!r} after the hierarchy (expected MOTION)", source, ln)
        tk.next(word)
        if up in ("ROOT", "JOINT"):
            if up == "ROOT" and joints:
                raise BvhError("a second ROOT inside the hierarchy", source, ln)
            if up == "JOINT" and not stack:
                raise BvhError("JOINT outside of the ROOT's braces", source, ln)
            rest = tk.rest_of_line(ln, k)
            brace_on_line = bool(rest) and rest[-1] == "{"
            if brace_on_line:
                rest = rest[:-1]
            elif rest and rest[-1].endswith("{"):  # "ROOT Hips{"
                rest = rest[:-1] + [rest[-1][:-1]]
                brace_on_line = True
            name = " ".join(rest)
            if not name:
                raise BvhError(f"{word} without a name", source, ln)
            if name in names:
                base, n = name, 1
                while f"{base}.{n:03d}" in names:
                    n += 1
                name = f"{base}.{n:03d}"
                warns.append(f"{source}, line {ln}: duplicate joint name {base!r} renamed {name!r}")
            names.add(name)
            if len(joints) == MAX_JOINTS:  # lines ending in a lone CR escape the count above
                raise BvhError(f"more than {MAX_JOINTS} joints: not a skeleton this program reads", source, ln)
            joints.append(_Joint(name, stack[-1] if stack else -1, ln))
            if not brace_on_line:
                b, bln, _ = tk.next(f"'{{' opening joint {name!r}")
                if b != "{":
                    raise BvhError(f"missing '{{' after {word} {name!r} (found {b!r})", source, bln)
            stack.append(len(joints) - 1)
        elif up == "END":
            if not stack:
                raise BvhError("End Site outside of any joint", source, ln)
            rest = tk.rest_of_line(ln, k)  # "Site", possibly followed by "{"
            if not (rest and rest[-1] == "{"):
                b, bln, _ = tk.next("'{' opening End Site")
                if b != "{":
                    raise BvhError(f"missing '{{' after End Site (found {b!r})", source, bln)
            o, oln, _ = tk.next("OFFSET of End Site")
            if o.upper() != "OFFSET":
                raise BvhError(f"expected OFFSET in End Site, found {o!r}", source, oln)
            off = tk.numbers(3, "End Site OFFSET")
            c, cln, _ = tk.next("'}' closing End Site")
            if c != "}":
                raise BvhError(f"missing '}}' closing End Site (found {c!r})", source, cln)
            j = joints[stack[-1]]
            if j.end_site is not None:
                warns.append(f"{source}, line {ln}: joint {j.name!r} has a second End Site; only the first is kept")
            else:
                j.end_site = off
        elif up == "OFFSET":
            if not stack:
                raise BvhError("OFFSET outside of any joint", source, ln)
            j = joints[stack[-1]]
            off = tk.numbers(3, f"OFFSET of {j.name!r}")
            if j.offset is not None:
                raise BvhError(f"second OFFSET for joint {j.name!r}", source, ln)
            j.offset = off
        elif up == "CHANNELS":
            if not stack:
                raise BvhError("CHANNELS outside of any joint", source, ln)
            j = joints[stack[-1]]
            cnt, cln, _ = tk.next("channel count")
            try:
                n = int(cnt)
            except ValueError:
                raise BvhError(f"channel count {cnt!r} is not a whole number", source, cln) from None
            if n < 0:
                raise BvhError(f"negative channel count {n}", source, cln)
            chans = []
            for _ in range(n):
                t = tk.peek()
                if t is None or t[0].lower() not in _CHANNEL_NAMES:
                    if t is None or t[0].upper() in ("JOINT", "END", "OFFSET", "CHANNELS", "{", "}") or t[0].upper() == "MOTION":
                        raise BvhError(f"CHANNELS declares {n} channels but lists {len(chans)}", source, ln)
                    raise BvhError(f"unknown channel {t[0]!r} in joint {j.name!r}", source, t[1])
                tk.next("channel")
                c = _CHANNEL_NAMES[t[0].lower()]
                if c in chans:
                    raise BvhError(f"channel {c} listed twice in joint {j.name!r}", source, t[1])
                chans.append(c)
            t = tk.peek()
            if t is not None and t[1] == ln and t[0].lower() in _CHANNEL_NAMES:
                raise BvhError(f"CHANNELS declares {n} channels but lists more", source, ln)
            if j.channels:
                raise BvhError(f"second CHANNELS for joint {j.name!r}", source, ln)
            j.channels = tuple(chans)
        elif word == "}":
            if not stack:
                raise BvhError("unmatched '}'", source, ln)
            stack.pop()
            if not stack:
                done = True
        elif word == "{":
            raise BvhError("unexpected '{'", source, ln)
        else:
            raise BvhError(f"unexpected {word!r} in the hierarchy", source, ln)
    if not joints:
        raise BvhError("the hierarchy has no ROOT", source, motion_line or tk.last_line)
    if stack:
        j = joints[stack[-1]]
        where = "MOTION" if motion_line is not None else "the end of the file"
        raise BvhError(
            f"missing '}}' closing joint {j.name!r} (opened at line {j.line}) before {where}",
            source,
            motion_line if motion_line is not None else tk.last_line,
        )
    if motion_line is None:
        raise BvhError("no MOTION section after the hierarchy", source, tk.last_line)
    for j in joints:
        if j.offset is None:
            warns.append(f"{source}, line {j.line}: joint {j.name!r} has no OFFSET; using 0 0 0")
            j.offset = (0.0, 0.0, 0.0)
    return _Header(joints, frames, frame_time, data_start, data_line)
