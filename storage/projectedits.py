"""A project's timeline and edit log: blocks as JSON and back, and the recorded history.

Blocks are written by :func:`block_to_dict` (the ``sketchanim.sequence/1`` fields plus the
editor's ``fps`` and ``n_source_frames``, with the block's ``info`` entries as further fields:
``query`` and ``result`` of a block found by a query among them), so a
:class:`~sketchanim.core.timeline.Timeline` is rebuilt without a database.
:class:`RecordingHistory` is the timeline's :class:`~sketchanim.core.timeline.History` that logs
every operation (:func:`edit_record`); :meth:`RecordingHistory.replay` rebuilds the same current
timeline with the same undo and redo states from a saved log.
"""

from __future__ import annotations

from typing import Any

from sketchanim.core.timeline import Block, History, Timeline, TimelineError

from .projectchecks import ProjectError, _Check, validate_block, validate_link


# Fields of a project block; any other field is an entry of the block's info (the convention of
# sketchanim.storage.sequence, so both read each other's blocks the same way).
BLOCK_FIELDS = ("clip_id", "source", "from_frame", "to_frame", "start", "duration", "yaw_deg", "fps",
                "n_source_frames")
_BLOCK_TAG = "sketchanim.block"
_TIMELINE_TAG = "sketchanim.timeline"
_EDIT_OPS = ("add", "append", "remove", "replace_block", "trim_start", "trim_end", "trim", "resample",
             "rotate", "move", "set_info", "with_retrieved_only")
HISTORY_OPS = _EDIT_OPS + ("undo", "redo", "push", "clear")


def sequence_fields(block: Block) -> dict:
    """The ``sketchanim.sequence/1`` fields of a timeline block (optional ones only when set)."""
    d: dict[str, Any] = {}
    if block.clip_id is not None:
        d["clip_id"] = block.clip_id
    if block.source is not None:
        d["source"] = block.source
    d.update(from_frame=block.from_frame, to_frame=block.to_frame, start=block.start)
    if block.duration is not None:
        d["duration"] = block.duration
    if block.yaw_deg:
        d["yaw_deg"] = block.yaw_deg
    return d


def block_to_dict(block: Block) -> dict:
    """A timeline block as a project block: the ``sketchanim.sequence/1`` fields, plus ``fps`` and
    ``n_source_frames`` so that it is rebuilt without a database, and the entries of ``info``
    (JSON values) beside them (entries named like a block field are left out)."""
    d = sequence_fields(block)
    d["fps"] = block.fps
    if block.n_source_frames is not None:
        d["n_source_frames"] = block.n_source_frames
    d.update({str(k): v for k, v in block.info.items() if k not in BLOCK_FIELDS})
    return d


def block_from_dict(d, at: str = "$", file: str = "<project>") -> Block:
    """Inverse of :func:`block_to_dict` (validated; ``fps`` required)."""
    b = validate_link(validate_block(d, at, file), at, file)
    if b.get("fps") is None:
        raise ProjectError(file, f"{at}.fps", "missing: a block needs its source's frame rate to be rebuilt "
                           "without the database")
    try:
        return Block(from_frame=b["from_frame"], to_frame=b["to_frame"], start=b["start"], fps=b["fps"],
                     clip_id=b.get("clip_id"), source=b.get("source"), duration=b.get("duration"),
                     yaw_deg=b.get("yaw_deg") or 0.0, n_source_frames=b.get("n_source_frames"),
                     info={k: v for k, v in b.items() if k not in BLOCK_FIELDS})
    except TimelineError as exc:
        raise ProjectError(file, at, str(exc)) from None


def blocks_from_timeline(timeline: Timeline) -> tuple[dict, ...]:
    """Every block of ``timeline`` (in index order) as :func:`block_to_dict`."""
    return tuple(block_to_dict(b) for b in timeline.blocks)


def timeline_from_blocks(blocks, retrieved_only: bool = False, file: str = "<project>",
                         at: str = "$.sequence.blocks") -> Timeline:
    """A Timeline from project blocks (each with ``fps``); errors name ``file`` and ``at[i]``."""
    return Timeline(tuple(block_from_dict(b, f"{at}[{i}]", file) for i, b in enumerate(blocks)),
                    retrieved_only=bool(retrieved_only))


def _encode(v):
    if isinstance(v, Block):
        return {_BLOCK_TAG: block_to_dict(v)}
    if isinstance(v, Timeline):
        return {_TIMELINE_TAG: {"blocks": list(blocks_from_timeline(v)), "retrieved_only": v.retrieved_only}}
    if isinstance(v, (list, tuple)):
        return [_encode(x) for x in v]
    if hasattr(v, "items"):
        return {str(k): _encode(x) for k, x in v.items()}
    return v


def _decode(v, at: str, file: str):
    if isinstance(v, dict):
        if set(v) == {_BLOCK_TAG}:
            return block_from_dict(v[_BLOCK_TAG], f"{at}.{_BLOCK_TAG}", file)
        if set(v) == {_TIMELINE_TAG}:
            t = _Check(file).obj(v[_TIMELINE_TAG], f"{at}.{_TIMELINE_TAG}")
            return timeline_from_blocks(_Check(file).arr(t.get("blocks", []), f"{at}.{_TIMELINE_TAG}.blocks"),
                                        t.get("retrieved_only", False), file, f"{at}.{_TIMELINE_TAG}.blocks")
        return {k: _decode(x, f"{at}.{k}", file) for k, x in v.items()}
    if isinstance(v, list):
        return [_decode(x, f"{at}[{i}]", file) for i, x in enumerate(v)]
    return v


def logged_blocks(edits, at: str = "$.edits"):
    """Every block an edit log holds, as written (``{"sketchanim.block": {...}}`` arguments and
    the blocks of ``{"sketchanim.timeline": {...}}`` ones): ``(block dict, JSON path)`` pairs.

    Parts of the log that are not JSON objects or lists where a block would be are skipped:
    :meth:`RecordingHistory.replay` names them.
    """
    stack = [(e, f"{at}[{i}]") for i, e in reversed(list(enumerate(edits))) if isinstance(edits, (list, tuple))]
    while stack:
        v, where = stack.pop()
        if isinstance(v, dict):
            if set(v) == {_BLOCK_TAG} and isinstance(v[_BLOCK_TAG], dict):
                yield v[_BLOCK_TAG], f"{where}.{_BLOCK_TAG}"
            elif set(v) == {_TIMELINE_TAG} and isinstance(v[_TIMELINE_TAG], dict):
                blocks = v[_TIMELINE_TAG].get("blocks")
                for i, b in enumerate(blocks if isinstance(blocks, list) else []):
                    if isinstance(b, dict):
                        yield b, f"{where}.{_TIMELINE_TAG}.blocks[{i}]"
            else:
                stack.extend((x, f"{where}.{k}") for k, x in reversed(list(v.items())))
        elif isinstance(v, list):
            stack.extend((x, f"{where}[{i}]") for i, x in reversed(list(enumerate(v))))


def edit_record(op: str, *args, label: str | None = None, **kwargs) -> dict:
    """The edit-log entry of one operation: ``{"op": op, "params": {"args": [...], "kwargs": {...}}}``.

    ``op`` is a :class:`~sketchanim.core.timeline.Timeline` edit method (``add``, ``trim_start``,
    ``rotate``, ...) called with ``args``/``kwargs``, or ``undo``, ``redo``, ``push`` (a timeline
    made elsewhere, the argument), ``clear``. Blocks and timelines among the arguments are
    written as ``{"sketchanim.block": {...}}`` / ``{"sketchanim.timeline": {...}}``.
    """
    if op not in HISTORY_OPS:
        raise ValueError(f"unknown timeline operation {op!r} (one of {', '.join(HISTORY_OPS)})")
    e: dict[str, Any] = {"op": op, "params": {"args": _encode(list(args)), "kwargs": _encode(dict(kwargs))}}
    if label is not None:
        e["label"] = str(label)
    return e


class RecordingHistory(History):
    """:class:`~sketchanim.core.timeline.History` that also keeps the edit log of a project.

    Every :meth:`do`, :meth:`undo`, :meth:`redo`, :meth:`push` and :meth:`clear` appends its
    :func:`edit_record` to :attr:`edits`; :meth:`replay` rebuilds the same history (current
    timeline, undo and redo states) from a saved log.
    """

    def __init__(self, timeline: Timeline | None = None, *, limit: int = 500, on_change=None):
        self._log: list[dict] = []
        self._quiet = False
        super().__init__(timeline, limit=limit, on_change=on_change)
        if timeline is not None:
            # The starting state is not an undoable step: replayed as clear(timeline).
            self._log.append(edit_record("clear", timeline))

    @property
    def edits(self) -> tuple[dict, ...]:
        return tuple(self._log)

    def do(self, operation: str, *args, label: str | None = None, **kwargs) -> Timeline:
        if operation not in _EDIT_OPS:
            raise TimelineError(f"timeline operation {operation!r} cannot be recorded (one of {', '.join(_EDIT_OPS)})")
        entry = edit_record(operation, *args, label=label, **kwargs)
        self._quiet = True
        try:
            out = super().do(operation, *args, label=label, **kwargs)
        finally:
            self._quiet = False
        self._log.append(entry)
        return out

    def push(self, timeline: Timeline, label: str = "edit") -> Timeline:
        out = super().push(timeline, label)
        if not self._quiet:
            self._log.append(edit_record("push", timeline, label=label))
        return out

    def undo(self) -> Timeline:
        out = super().undo()
        self._log.append({"op": "undo", "params": {}})
        return out

    def redo(self) -> Timeline:
        out = super().redo()
        self._log.append({"op": "redo", "params": {}})
        return out

    def clear(self, timeline: Timeline | None = None) -> None:
        super().clear(timeline)
        self._log.append(edit_record("clear", *(() if timeline is None else (timeline,))))

    @classmethod
    def replay(cls, edits, *, limit: int = 500, file: str = "<project>", at: str = "$.edits") -> "RecordingHistory":
        """The history an edit log describes, replayed on an empty timeline.

        Raises
        ------
        ProjectError
            Naming ``file`` and ``$.edits[i]`` for an unknown operation, bad parameters or an
            edit that fails on the replayed timeline (a log that does not fit its project).
        """
        h = cls(limit=limit)
        for i, e in enumerate(edits):
            ea = f"{at}[{i}]"
            e = _Check(file).obj(e, ea)
            op = e.get("op")
            if op not in HISTORY_OPS:
                raise ProjectError(file, f"{ea}.op", f"unknown timeline operation {op!r} "
                                   f"(one of {', '.join(HISTORY_OPS)})")
            params = _Check(file).obj(e.get("params", {}), f"{ea}.params")
            args = _decode(_Check(file).arr(params.get("args", []), f"{ea}.params.args"), f"{ea}.params.args", file)
            kwargs = _decode(_Check(file).obj(params.get("kwargs", {}), f"{ea}.params.kwargs"),
                             f"{ea}.params.kwargs", file)
            label = e.get("label")
            try:
                if op == "undo":
                    h.undo()
                elif op == "redo":
                    h.redo()
                elif op == "clear":
                    h.clear(*args)
                elif op == "push":
                    h.push(*args, **({} if label is None else {"label": label}))
                else:
                    h.do(op, *args, label=label, **kwargs)
            except (TimelineError, TypeError) as exc:
                raise ProjectError(file, ea, f"{op} cannot be replayed: {exc}") from None
        return h

