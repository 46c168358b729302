"""Files and folders -> the snapshot database: parallel, resumable, one transaction per file.

Loading, mapping, snapshot selection and packing run in worker processes
(:func:`prepare_file`); the parent process is the only writer and commits each file in its own
transaction as it arrives. Re-running skips files whose content (sha256) is already stored, so
an import killed at any point is finished by running it again.

BVH files and AMC files are clips; an AMC is read with its subject's ASF (paired by the
loader), and a lone ``.asf`` is a skeleton, not a clip.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import os
import re
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from tqdm import tqdm

from .asfamc import find_asf_for
from .db import AlreadyPresentError, Database, PreparedClip, prepare_clip
from .filehash import file_sha256  # noqa: F401  (also importer.file_sha256 for its callers)
from .loader import load_clip
from .mapping import MappingError, SharedMapping, mapping_applies

CLIP_SUFFIXES = (".bvh", ".amc")
SKELETON_SUFFIXES = (".asf",)

CMU_ACKNOWLEDGEMENT = (
    "The data used in this project was obtained from mocap.cs.cmu.edu. "
    "The database was created with funding from NSF EIA-0196217."
)
CMU_LICENCE = (
    "CMU mocap: free for research and commercial products, do not redistribute the data; "
    "acknowledge mocap.cs.cmu.edu / NSF EIA-0196217"
)

# Bone names only CMU's Vicon skeleton (and its BVH conversions) use.
_CMU_BONES = {"lhipjoint", "rhipjoint", "lowerback", "upperback", "thorax", "lclavicle", "rclavicle"}
_CMU_TAKE = re.compile(r"^\d{1,3}_\d{1,2}$")


class ImportUsageError(ValueError):
    """The command line named something that cannot be imported at all (a missing path)."""


@dataclass(frozen=True)
class ImportItem:
    """One file to import."""

    path: str
    kind: str  # "bvh" or "amc"
    size: int


@dataclass(frozen=True)
class FileOutcome:
    """What happened to one file."""

    path: str
    status: str  # "imported", "present" or "failed"
    reason: str = ""
    clip_id: int | None = None
    n_frames: int = 0
    n_snapshots: int = 0
    size: int = 0
    warnings: tuple = ()
    licence: str | None = None
    # A file that could not be mapped: its joint tree and a mapping file to start from
    # (MappingError.detail), empty otherwise.
    detail: str = ""
    # The mapping store (mappings_store.store_path) whose mapping for this file's skeleton it
    # was imported with, empty when it was not.
    saved_mapping: str = ""

    @property
    def ratio(self) -> float | None:
        """Frames per snapshot."""
        return self.n_frames / self.n_snapshots if self.n_snapshots else None


@dataclass
class ImportReport:
    """Outcome of :func:`import_paths`, one :class:`FileOutcome` per file, in completion order."""

    outcomes: list[FileOutcome] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def _with(self, status: str) -> list[FileOutcome]:
        return [o for o in self.outcomes if o.status == status]

    @property
    def imported(self) -> list[FileOutcome]:
        return self._with("imported")

    @property
    def present(self) -> list[FileOutcome]:
        return self._with("present")

    @property
    def failed(self) -> list[FileOutcome]:
        return self._with("failed")

    @property
    def frames(self) -> int:
        return sum(o.n_frames for o in self.imported)

    @property
    def snapshots(self) -> int:
        return sum(o.n_snapshots for o in self.imported)

    @property
    def bytes_read(self) -> int:
        return sum(o.size for o in self.imported)

    @property
    def ok(self) -> bool:
        return not self.failed


# --------------------------------------------------------------------------- finding files


def discover(paths: Iterable[str | os.PathLike]) -> tuple[list[ImportItem], list[str]]:
    """The clip files named by ``paths`` (files, or folders searched recursively).

    Returns ``(items, notes)``: items in a stable order (each path's files sorted), without
    duplicates; notes for things given explicitly but skipped (a lone ASF, an unknown suffix is
    an item that will fail with its reason instead).

    Raises
    ------
    ImportUsageError
        A path does not exist.
    """
    items: list[ImportItem] = []
    notes: list[str] = []
    seen: set[str] = set()

    def add(p: Path, shown: str) -> None:
        key = os.path.realpath(p)
        if key in seen:
            return
        seen.add(key)
        suffix = p.suffix.lower()
        kind = suffix[1:] if suffix in CLIP_SUFFIXES else suffix[1:] or "unknown"
        items.append(ImportItem(shown, kind, p.stat().st_size))

    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise ImportUsageError(f"{raw}: no such file or folder")
        if p.is_dir():
            # Hidden files and folders (".", e.g. macOS "._x.bvh" forks) are not motion.
            found = sorted(
                (
                    q
                    for q in p.rglob("*")
                    if q.suffix.lower() in CLIP_SUFFIXES
                    and not any(part.startswith(".") for part in q.relative_to(p).parts)
                    and q.is_file()
                ),
                key=lambda q: str(q),
            )
            for q in found:
                add(q, str(q))
        elif p.suffix.lower() in SKELETON_SUFFIXES:
            notes.append(f"{raw}: an ASF is a skeleton, not a clip; import its AMC files (they find it themselves)")
        else:
            add(p, str(raw))
    return items, notes


def licence_for(path: str, mapping: dict | None = None, asf_path: str | None = None) -> str | None:
    """The licence note of a source that looks like CMU motion capture, else None.

    CMU-like: a folder or file name containing ``cmu``, a CMU take name (``NN_TT``), or a
    skeleton with bones only CMU's Vicon skeleton has (``lhipjoint``, ``lowerback``, ...).
    """
    names = [path] + ([asf_path] if asf_path else [])
    if any("cmu" in part.lower() for n in names for part in Path(n).parts):
        return CMU_LICENCE
    if _CMU_TAKE.match(Path(path).stem):
        return CMU_LICENCE
    bones = {str(v).lower().split(":")[-1] for v in (mapping or {}).values()}
    if len(bones & _CMU_BONES) >= 2:
        return CMU_LICENCE
    return None


# --------------------------------------------------------------------------- the worker


def default_load(path: str, units=None, mapping=None):
    """``storage.loader.load_clip`` (``units``: its unit override or skeleton decision;
    ``mapping``: a :class:`~sketchanim.storage.mapping.SharedMapping` of ``import --mapping``)."""
    return load_clip(path, units=units, mapping_override=mapping)


# --------------------------------------------------------------------------- units per skeleton


@dataclass(frozen=True)
class DecidedLoad:
    """``default_load`` with the unit decided for each file's skeleton (picklable for workers).

    ``units`` maps a file's path to what :func:`~sketchanim.storage.loader.load_clip` takes
    as ``units``: a unit name (the user's override) or a skeleton decision (UnitChoice);
    ``default`` for a path it does not hold (the override for a file whose evidence failed).
    """

    units: dict
    default: str | None = None
    mapping: object = None  # a SharedMapping (import --mapping), applied where its joints exist

    def __call__(self, path: str):
        if isinstance(self.mapping, SavedMappings):
            self.mapping.took_saved = False  # set by the load when it takes a saved mapping
        return default_load(path, units=self.units.get(path, self.default), mapping=self.mapping)


class SavedMappings(SharedMapping):
    """``import --mapping`` (``mapping``, possibly empty) and the mappings saved per skeleton
    (``saved``: :func:`~sketchanim.storage.mappings_store.skeleton_key` -> mapping, from the
    store at ``store``): a file gets the explicit mapping where it applies, else the one saved
    for its skeleton, else none (the heuristics).

    ``took_saved`` tells whether the last :meth:`for_names` gave the saved one; a worker loads
    one file at a time, so it is that file's answer.
    """

    def __init__(self, mapping: dict | None, saved: dict, store: str) -> None:
        super().__init__(dict(mapping or {}))
        object.__setattr__(self, "saved", {k: dict(v) for k, v in saved.items()})
        object.__setattr__(self, "store", str(store))
        self.took_saved = False  # not a field of the frozen SharedMapping: settable

    def for_names(self, names) -> dict | None:
        """The mapping for a skeleton with joint ``names``, None when none applies."""
        from .mappings_store import skeleton_key

        self.took_saved = False
        if self.mapping and mapping_applies(self.mapping, names):
            return dict(self.mapping)
        found = self.saved.get(skeleton_key(names))
        if found is None:
            return None
        self.took_saved = True
        return dict(found)


def _saved_mappings(mapping: dict | None, notes: list[str]):
    """The mapping the default loader gets: :class:`SavedMappings` when the data folder's
    mapping store holds any, else ``mapping`` as a SharedMapping (or None). An unreadable store
    is one note (its file and JSON path) and is not used; it is left as it is."""
    from .mappings_store import MappingStoreError, read_store, store_path

    try:
        entries = read_store()
    except MappingStoreError as exc:
        notes.append(f"{exc} (the saved mappings are not used)")
        entries = {}
    if entries:
        return SavedMappings(mapping, {k: e["mapping"] for k, e in entries.items()}, str(store_path()))
    return None if mapping is None else SharedMapping(dict(mapping))


def _evidence_of(path: str, mapping=None):
    """:func:`~sketchanim.storage.loader.unit_evidence` of a file, None for one that does not
    map (its import fails later with the loader's reason)."""
    from .loader import unit_evidence

    try:
        return unit_evidence(path, mapping_override=mapping)
    except Exception:  # noqa: BLE001 - reported by the import of the file itself
        return None


def decide_units(db: Database, paths: list[str], *, jobs: int = 1, units: str | None = None,
                 mapping=None) -> dict[str, tuple]:
    """The unit of each file's skeleton: path -> ``(signature, decision, height)``.

    Files of one skeleton (:func:`~sketchanim.storage.mapping_figure.skeleton_signature`) get
    one unit: ``units`` when given (the user's override); else the unit recorded in ``db`` for
    that skeleton by earlier imports (rule ``"stored"``); else, for two or more files of it in
    this import, the unit :func:`~sketchanim.storage.mapping_figure.choose_units` gives their
    median stature (rule ``"import"``); else the file's own (decision None). ``height`` is the
    stature in file units the decision rests on. Files that do not map are left out.
    """
    import statistics
    from dataclasses import replace

    from .mapping_figure import choose_units

    if jobs > 1 and len(paths) > 1:
        with _pool(multiprocessing.get_context("spawn"), min(jobs, len(paths))) as pool:
            found = list(pool.map(functools.partial(_evidence_of, mapping=mapping), paths))
    else:
        found = [_evidence_of(p, mapping) for p in paths]
    groups: dict[str, list] = {}
    for ev in found:
        if ev is not None:
            groups.setdefault(ev.signature, []).append(ev)
    stored = db.skeleton_units()
    out: dict[str, tuple] = {}
    for sig, evs in groups.items():
        rec = stored.get(sig)
        if units is not None:
            decision, height = units, statistics.median(e.height for e in evs)
        elif rec is not None:
            base = evs[0].choice
            decision = replace(base, units=rec["units"], scale_to_m=rec["scale_to_m"], rule="stored",
                               group_files=rec["n_files"], group_height=rec["stature"])
            height = rec["stature"]
        elif len(evs) > 1:
            height = statistics.median(e.height for e in evs)
            c = choose_units(height, evs[0].choice.length_unit, length_declared=evs[0].choice.length_declared)
            decision = replace(c, rule="import", group_files=len(evs), group_height=height, signature=sig)
        else:
            decision, height = None, evs[0].height
        for ev in evs:
            out[ev.source] = (sig, decision, height)
    return out


def _asf_of(item: ImportItem) -> tuple[str | None, str | None]:
    if item.kind != "amc":
        return None, None
    try:
        asf = find_asf_for(item.path)
    except Exception:  # the loader will report why the AMC cannot be read
        return None, None
    return str(asf), file_sha256(asf)


def prepare_file(
    item: ImportItem, sha256: str, mean_deg: float, max_deg: float, load: Callable | None = None
) -> tuple[str, PreparedClip | str]:
    """Load and prepare one file (runs in a worker): ``("ok", PreparedClip)`` (``("saved", PreparedClip)``
    when it was mapped with the mapping saved for its skeleton, :class:`SavedMappings`), ``("failed", reason)`` or,
    for a file that cannot be mapped, ``("failed", (reason, detail))`` (:attr:`FileOutcome.detail`).

    Never raises for a bad file: the reason (which names the file) comes back as text, since
    typed loader errors need not survive pickling between processes.
    """
    if item.kind not in ("bvh", "amc"):
        return "failed", f"{item.path}: not a BVH or AMC file"
    load = default_load if load is None else load
    try:
        clip = load(item.path)
        asf_path, asf_sha = _asf_of(item)
        prepared = prepare_clip(
            clip,
            sha256=sha256,
            path=item.path,
            size_bytes=item.size,
            asf_path=asf_path,
            asf_sha256=asf_sha,
            licence=licence_for(item.path, clip.mapping, asf_path),
            mean_deg=mean_deg,
            max_deg=max_deg,
        )
    except (ValueError, OSError, KeyError, IndexError) as exc:
        msg = str(exc) or type(exc).__name__
        msg = msg if item.path in msg or Path(item.path).name in msg else f"{item.path}: {msg}"
        if isinstance(exc, MappingError) and exc.detail:
            return "failed", (msg, exc.detail)  # (reason, detail): the joints and a mapping to start from
        return "failed", msg
    except Exception as exc:  # an importer bug must not stop the other files
        return "failed", f"{item.path}: unexpected {type(exc).__name__}: {exc}"
    took_saved = getattr(getattr(load, "mapping", None), "took_saved", False)
    return ("saved" if took_saved else "ok"), prepared


# --------------------------------------------------------------------------- the parent


def _progress_bar(total: int, enabled: bool | None):
    # enabled=None: tqdm's own rule (shown when stderr is a terminal).
    return tqdm(total=total, unit="file", desc="importing", disable=None if enabled is None else not enabled, dynamic_ncols=True)


def import_paths(
    db: Database,
    paths: Iterable[str | os.PathLike],
    *,
    jobs: int = 1,
    load: Callable | None = None,
    progress: bool | None = False,
    on_outcome: Callable[[FileOutcome], None] | None = None,
    units: str | None = None,
    mapping: dict | None = None,
) -> ImportReport:
    """Import every clip file under ``paths`` into ``db``.

    Parameters
    ----------
    db : Database
        Written by this process only; each file is one transaction.
    paths : files or folders
    jobs : int
        Worker processes for loading; 1 loads in this process.
    load : callable, optional
        ``load(path) -> CanonicalClip`` raising ValueError/OSError for bad files (default:
        :func:`default_load`); must be picklable (a module-level function) when ``jobs > 1``.
    progress : bool or None
        Show a tqdm bar (None: when stderr is a terminal).
    on_outcome : callable, optional
        Called with each :class:`FileOutcome` as it is decided. An exception it raises stops
        the import (to cancel): it propagates after the file just committed, queued work is
        dropped, and everything committed so far stays.
    units : str, optional
        The source unit of every file (``"cm"``, ``"inch"``, ``"cmu"``, ``"m"``), instead of
        the unit decided per skeleton (:func:`decide_units`); recorded for their skeletons.
        With the default loader only: a ``load`` given decides its own units.
    mapping : dict, optional
        A mapping file's content (:func:`~sketchanim.storage.mapping.read_mapping_file`),
        applied to every file whose skeleton has every joint it names; with the default loader
        only. A file it does not apply to gets the mapping saved for its skeleton in the data
        folder's store (:mod:`~sketchanim.storage.mappings_store`), if any
        (:attr:`FileOutcome.saved_mapping`); an unreadable store is a note and is not used.

    Raises
    ------
    ImportUsageError
        A path does not exist (nothing is imported then).
    DatabaseContentError
        ``db`` holds rows this program would not have written (nothing is imported then).
    """
    t0 = time.perf_counter()
    items, notes = discover(paths)
    report = ImportReport(notes=list(notes))
    # Rows this program would not have written (not JSON, orphans, a text frame rate) stop the
    # import before anything is written (DatabaseContentError naming the table and row).
    db.check_content()

    def decide(o: FileOutcome) -> None:
        report.outcomes.append(o)
        if on_outcome is not None:
            on_outcome(o)

    # Hash in the parent: it decides what is already present before any work is sent out.
    present = db.source_hashes()
    todo: list[tuple[ImportItem, str]] = []
    batch: dict[str, str] = {}
    for item in items:
        try:
            sha = file_sha256(item.path)
        except OSError as exc:
            decide(FileOutcome(item.path, "failed", f"{item.path}: cannot read ({exc.strerror or exc})", size=item.size))
            continue
        if sha in present:
            decide(FileOutcome(item.path, "present", "already imported (same content)", size=item.size))
        elif sha in batch:
            decide(FileOutcome(item.path, "present", f"same content as {batch[sha]}", size=item.size))
        else:
            batch[sha] = item.path
            todo.append((item, sha))

    mean_deg, max_deg = db.snapshot_thresholds()
    decided: dict[str, tuple] = {}
    if load is None and todo:
        # One unit per skeleton: every file's evidence first, then the loads with the decision.
        shared = _saved_mappings(mapping, report.notes)
        decided = decide_units(db, [item.path for item, _ in todo], jobs=jobs, units=units, mapping=shared)
        load = DecidedLoad({p: d for p, (_, d, _) in decided.items() if d is not None}, units, shared)
    bar = _progress_bar(len(todo), progress)
    frames_done = 0
    t_work = time.perf_counter()

    def commit(item: ImportItem, status: str, result) -> None:
        nonlocal frames_done
        if status not in ("ok", "saved"):
            reason, detail = result if isinstance(result, tuple) else (str(result), "")
            decide(FileOutcome(item.path, "failed", reason, size=item.size, detail=detail))
        else:
            try:
                clip_id = db.add_prepared(result)
            except AlreadyPresentError as exc:
                decide(FileOutcome(item.path, "present", str(exc), size=item.size))
            else:
                frames_done += result.n_frames
                if item.path in decided:
                    sig, decision, height = decided[item.path]
                    rule = "override" if isinstance(decision, str) else decision.rule if decision is not None else "file"
                    db.record_skeleton_units(sig, str(result.source.get("units")), height, rule)
                warnings = tuple(json.loads(result.source.get("warnings") or "[]"))
                decide(
                    FileOutcome(
                        item.path,
                        "imported",
                        "",
                        clip_id,
                        result.n_frames,
                        result.n_snapshots,
                        item.size,
                        warnings,
                        result.source.get("licence"),
                        saved_mapping=load.mapping.store if status == "saved" else "",
                    )
                )
        bar.update(1)
        rate = frames_done / max(time.perf_counter() - t_work, 1e-9)
        bar.set_postfix_str(f"{frames_done:,} frames, {rate:,.0f} frames/s", refresh=False)

    try:
        if jobs <= 1 or len(todo) <= 1:
            for item, sha in todo:
                status, result = prepare_file(item, sha, mean_deg, max_deg, load)
                commit(item, status, result)
        else:
            _run_pool(todo, jobs, mean_deg, max_deg, load, commit)
    finally:
        bar.close()
    report.seconds = time.perf_counter() - t0
    return report


def _watch_parent(parent_pid: int) -> None:
    """Worker initializer: exit when the parent is gone (killed), instead of lingering."""
    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="watch-parent", daemon=True).start()


def _pool(ctx, workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_watch_parent, initargs=(os.getpid(),))


def _run_pool(todo, jobs, mean_deg, max_deg, load, commit) -> None:
    # spawn: the same on every platform, and safe with the threads tqdm and numba may start.
    ctx = multiprocessing.get_context("spawn")
    # Largest files first (pop() takes from the end), so no big file is left alone at the end
    # while the other workers idle.
    pending = sorted(todo, key=lambda t: t[0].size)
    suspects: list = []
    while pending or suspects:
        if suspects:
            # A worker died with these in flight and which one did it is unknown: they run
            # one at a time in a single worker, so a death now names its file exactly; that
            # file fails and the others import.
            pool = None
            try:
                while suspects:
                    item, sha = suspects.pop(0)
                    pool = pool or _pool(ctx, 1)
                    try:
                        status, result = pool.submit(prepare_file, item, sha, mean_deg, max_deg, load).result()
                    except BrokenProcessPool:
                        status, result = "failed", f"{item.path}: the worker process loading it died (out of memory?)"
                        pool.shutdown(wait=True)
                        pool = None
                    except Exception as exc:  # e.g. a result that could not be pickled
                        status, result = "failed", f"{item.path}: worker error {type(exc).__name__}: {exc}"
                    commit(item, status, result)
            finally:
                if pool is not None:
                    pool.shutdown(wait=True, cancel_futures=True)
            continue
        with _pool(ctx, jobs) as pool:
            try:
                _drain(pool, 2 * jobs, pending, suspects, mean_deg, max_deg, load, commit)
            except BaseException:  # cancelled (or the writer failed): drop the queued work
                pool.shutdown(wait=True, cancel_futures=True)
                raise


def _drain(pool, window, pending, suspects, mean_deg, max_deg, load, commit) -> None:
    """Feed ``pool`` from ``pending`` and commit each result as it comes, until nothing runs.

    At most ``window`` files are in flight, which bounds memory (a prepared clip holds all its
    frames) while keeping every worker busy. When a worker dies the pool is broken: submitting
    stops and the files that were in flight go to ``suspects``.
    """
    running: dict = {}
    broken = False
    while True:
        while not broken and pending and len(running) < window:
            item, sha = pending.pop()
            try:
                running[pool.submit(prepare_file, item, sha, mean_deg, max_deg, load)] = (item, sha)
            except BrokenProcessPool:
                pending.append((item, sha))
                broken = True
        if not running:
            return
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        for fut in sorted(done, key=lambda f: running[f][0].path):
            item, sha = running.pop(fut)
            try:
                status, result = fut.result()
            except BrokenProcessPool:
                broken = True
                suspects.append((item, sha))
                continue
            except Exception as exc:  # e.g. a result that could not be pickled
                status, result = "failed", f"{item.path}: worker error {type(exc).__name__}: {exc}"
            commit(item, status, result)
