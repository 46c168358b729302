"""The motion library behind the window: which database, its matcher index, queries, clip data.

A Qt-free service the application (and benchmarks, and the command line) use:

- :func:`choose_database` picks the user's database (:func:`sketchanim.storage.db.default_path`,
  which honours ``$SKETCHANIM_DB``) when it holds clips, else the bundled starter library, built
  into ``<data dir>/starter.sqlite`` on first use (and rebuilt when the bundled keyframes change,
  tracked by :func:`sketchanim.storage.starter.starter_sha256`);
- :class:`Library` loads the snapshots (:meth:`Database.load_snapshots`), builds the matcher's
  :class:`~sketchanim.core.match.SnapshotIndex`, answers every
  :class:`~sketchanim.core.sketchquery.SketchQuery` (:meth:`Library.query`: one pose, curves,
  several key poses, a clip filter; results in :mod:`sketchanim.storage.results`) and serves
  full-rate world positions of clips for previews.

Threads: the SQLite connection of :class:`~sketchanim.storage.db.Database` is used from one
thread only, so the library opens one connection per thread that asks for clip data
(``threading.local``); the index is an immutable object swapped under a lock by
:meth:`Library.reload`, so a query running in a worker keeps the index it started with.

The data directory (logs, the starter database) is ``$SKETCHANIM_DATA_DIR`` when set, else
``platformdirs.user_data_dir("sketchanim")``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover
    numba = None

from sketchanim.core import match as _match
from sketchanim.core import snapshots as _snap
from sketchanim.core.pose2d import Pose2D, from_points
from sketchanim.core.skeleton import CANONICAL
from sketchanim.core.sketchquery import SketchQuery

from . import starter
from .db import ClipInfo, Database, DatabaseError, default_path
from .paths import (
    data_dir,  # re-exported: the window and its tests use library.data_dir
)
from .query_engine import as_query, choose_engine, clip_subset, run_engine

# re-exported: the window, the project and the report import the results from here
from .results import (  # noqa: F401
    MATCHES_FORMAT,
    MatchResult,
    PoseHit,
    QueryOutcome,
    results_from_records,
)

STARTER_DB_FILENAME = "starter.sqlite"
STARTER_TITLE = "Starter library"
DEFAULT_TOP_K = 12


class LibraryError(Exception):
    """The library cannot be opened or queried; the message is meant for the user."""



def log_dir() -> Path:
    """Where the application's log file goes: ``<data dir>/logs``."""
    return data_dir() / "logs"


# --------------------------------------------------------------------------- choosing a database


def _clip_count(path: Path) -> int:
    try:
        with Database.open(path, read_only=True) as db:
            return db.count("clips")
    except DatabaseError:
        return -1


def build_starter_database(path: str | os.PathLike | None = None, *, force: bool = False) -> Path:
    """Write the bundled starter clips into a database (``<data dir>/starter.sqlite`` by default).

    Nothing is done when the file already holds the current starter library (its
    ``starter_sha256`` setting matches); otherwise the file is rebuilt from scratch. Returns the
    path. Raises :class:`LibraryError` naming the file when it cannot be written.
    """
    path = Path(data_dir() / STARTER_DB_FILENAME if path is None else path)
    want = starter.starter_sha256()
    if path.exists() and not force:
        try:
            with Database.open(path, read_only=True) as db:
                if db.settings().get("starter_sha256") == want and db.count("clips") > 0:
                    return path
        except DatabaseError:
            pass
    tmp = path.with_name(path.name + ".building")
    for p in (tmp, Path(str(tmp) + "-wal"), Path(str(tmp) + "-shm")):
        p.unlink(missing_ok=True)
    try:
        with Database.open(tmp) as db:
            for clip in starter.starter_clips():
                name = clip.source.split(":", 1)[-1]
                sha = starter.starter_source_sha256(clip.source, want)
                db.add_clip(clip, sha256=sha, path=clip.source, name=name, library="starter",
                            licence="sketchanim starter library (authored keyframes)")
            db.set_setting("starter_sha256", want)
            db.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        for suffix in ("-wal", "-shm"):
            Path(str(path) + suffix).unlink(missing_ok=True)
        os.replace(tmp, path)
    except (OSError, DatabaseError) as exc:
        raise LibraryError(f"{path}: cannot build the starter library ({exc})") from exc
    return path


@dataclass(frozen=True)
class DatabaseChoice:
    """Which database the window opens, and why.

    Attributes
    ----------
    path : Path
    is_starter : bool
        The bundled starter library (the user has no database with clips yet).
    first_run : bool
        True when the user's database is missing or empty (offer to import).
    user_path : Path
        Where the user's own database lives (imports go there).
    """

    path: Path
    is_starter: bool
    first_run: bool
    user_path: Path


def choose_database(path: str | os.PathLike | None = None) -> DatabaseChoice:
    """The database to open: ``path`` if given, else the user's if it has clips, else the starter.

    Raises :class:`LibraryError` when an explicitly given ``path`` is missing or unusable.
    """
    if path is not None:
        p = Path(path)
        try:  # read-only: opening a library changes nothing in it (an import upgrades it)
            with Database.open(p, read_only=True) as db:
                n = db.count("clips")
        except DatabaseError as exc:
            raise LibraryError(str(exc)) from exc
        return DatabaseChoice(p, False, n == 0, p)
    user = default_path()
    if user.exists() and _clip_count(user) > 0:
        return DatabaseChoice(user, False, False, user)
    return DatabaseChoice(build_starter_database(), True, True, user)


# --------------------------------------------------------------------------- the library

PARALLEL_MIN_SNAPSHOTS = 50_000
DEFAULT_CACHE_MB = 256.0

# How the index's bone vectors and start-view codes are held (bench/README.md, "Memory at 2M
# snapshots"): "memory" in the process's own memory; "mmap" on a copy-on-write memory map of a
# cache file beside the database (:func:`index_cache_dir`), written on first open: clean file
# pages the system can drop and re-read under memory pressure and that every process opening
# the library shares, the same float32 values (identical results).
INDEX_STORES = ("memory", "mmap")
DEFAULT_INDEX_STORE = "memory"
_INDEX_FORMAT = b"sketchanim.index/1"


def index_cache_dir(db_path: str | os.PathLike) -> Path:
    """Where ``index_store="mmap"`` keeps a database's index: ``<database file name>.index`` beside it."""
    p = Path(db_path)
    return p.with_name(p.name + ".index")


def _index_key(arrays, fps, code_views: str) -> str:
    """sha256 (hex) of what the index is built from: the snapshots' clip ids, frames, positions
    and frame rates, and the code view set (a changed library gets another cache file)."""
    h = hashlib.sha256(_INDEX_FORMAT)
    for a in (arrays.clip_ids, arrays.frames, arrays.positions, np.asarray(fps, np.float64)):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape};".encode())
        h.update(memoryview(a).cast("B"))
    h.update(code_views.encode())
    return h.hexdigest()


def _mapped_index(folder: Path, key: str, arrays, fps) -> _match.SnapshotIndex | None:
    """The index of ``arrays`` with its vectors and codes on memory maps of ``folder``'s files
    for ``key`` (written first when absent); None when they cannot be written or read back as
    the arrays this index needs (the caller then builds it in memory)."""
    from sketchanim.core.match.codes import angle_codes, view_tables_cached
    from sketchanim.core.match.types import blocked_bone_vectors

    names = {part: folder / f"{part}-{key}.npy" for part in ("vectors", "codes")}
    n = len(arrays.positions)
    n_blocks = max(1, -(-n // _match.LANES))
    views = "cube"
    want = {"vectors": ((n_blocks, _match.N_BONES, 3, _match.LANES), np.float32),
            "codes": ((n_blocks, len(view_tables_cached(views)[0]), _match.N_BONES, _match.LANES), np.int8)}
    try:
        if not all(p.is_file() for p in names.values()):
            folder.mkdir(exist_ok=True)
            vec = blocked_bone_vectors(arrays.positions)
            parts = {"vectors": vec, "codes": angle_codes(vec, views)}
            for part, a in parts.items():  # each file whole under its name or not at all
                tmp = names[part].with_name(f"{names[part].name}.{os.getpid()}.{threading.get_ident()}.tmp")
                with open(tmp, "wb") as fh:
                    np.save(fh, a)
                os.replace(tmp, names[part])
            del vec, parts
            for old in folder.glob("*.npy"):  # an older state's files (a mapping still open keeps its pages)
                if old not in names.values():
                    try:
                        old.unlink(missing_ok=True)
                    except OSError:  # still mapped where that forbids removal (Windows): next time
                        pass
        got = {}
        for part, path in names.items():
            a = np.load(path, mmap_mode="c", allow_pickle=False)
            shape, dtype = want[part]
            if a.shape != shape or a.dtype != dtype:
                return None
            got[part] = np.asarray(a)  # a plain ndarray over the map (the kernels' array type)
    except (OSError, ValueError):
        return None
    fps = np.broadcast_to(np.asarray(fps, np.float64), (n,))
    frames = np.asarray(arrays.frames, np.int64)
    return _match.SnapshotIndex(got["vectors"], n, np.asarray(arrays.clip_ids, np.int64), frames, frames / fps,
                                got["codes"], views)


def _release_freed_memory() -> None:
    """Give the heap's free pages back to the system (glibc ``malloc_trim``; nothing elsewhere).

    Loading the snapshots joins and frees about a gigabyte of row blobs at 2M snapshots; glibc
    keeps most of it mapped (measured 410 MiB resident after the index was built)."""
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError, TypeError):  # not glibc
        return
    trim(0)


def _runnable_elsewhere() -> int | None:
    """Threads other than the caller that are running or ready to run on this machine right now
    (Linux ``/proc/loadavg``, 4th field, which counts the reading thread too); None elsewhere."""
    try:
        with open("/proc/loadavg", "rb") as f:
            return max(0, int(f.read().split()[3].split(b"/")[0]) - 1)
    except (OSError, ValueError, IndexError):
        return None


def _auto_threads(n_snapshots: int, n_cores: int) -> int:
    """numba threads for a query of ``n_snapshots`` on ``n_cores`` (see :meth:`Library.query`)."""
    if n_snapshots < PARALLEL_MIN_SNAPSHOTS or n_cores <= 1:
        return 1
    busy = _runnable_elsewhere()
    if busy:  # a second look 0.2 ms on: a thread that only passed through (an event loop's turn)
        time.sleep(0.0002)
        again = _runnable_elsewhere()
        busy = busy if again is None else min(busy, again)
    if busy is None:
        return n_cores
    # The kernels split their rows evenly between threads up front, so a thread that shares a
    # busy core holds the whole query back: leave out the cores other work wants right now, but
    # one other runnable thread is tolerated (the window's event loop, which mostly waits while a
    # query runs: on the quiet 2-core machine 2 threads answered in 89 ms, 1 thread in 127 ms).
    return max(1, min(n_cores, n_cores - (busy - 1)))


def _set_threads(n: int, explicit: bool) -> int:
    """Set the calling thread's numba thread count (``n`` threads when ``explicit``, else the rule
    of :func:`_auto_threads` for ``n`` snapshots); returns it (0 without numba)."""
    if numba is None:  # pragma: no cover
        return 0
    cores = numba.config.NUMBA_NUM_THREADS
    want = max(1, min(int(n), cores)) if explicit else _auto_threads(int(n), cores)
    numba.set_num_threads(want)
    return want


@dataclass(frozen=True)
class LibraryState:
    """What :meth:`Library.load_state` reads: the clips by id and the matcher index (None when
    the database has no snapshots). Immutable: built on any thread, swapped in whole by
    :meth:`Library.apply_state`."""

    clips: dict
    index: _match.SnapshotIndex | None
    seconds: float


class Library:
    """An opened snapshot database with its matcher index.

    Parameters
    ----------
    path : path
        The SQLite database.
    is_starter : bool
        Whether this is the bundled starter library (shown as such in the window).
    cache_mb : float
        Memory (MB) for the clips' full-rate world and body-frame positions, kept for previews
        and the frame refinement (least recently used clips go first). A clip read for previews
        or for the refinement's frames is held with its world positions only; the body frame is
        added for :meth:`body_positions` and :meth:`prefetch`. The default holds about
        600k frames: a 200k-snapshot library whole. :meth:`prefetch` fills it ahead of queries.
    cache_clips : int, optional
        Also keep at most this many clips.
    index_store : {"memory", "mmap"}
        How the index's bone vectors and start-view codes are held (:data:`INDEX_STORES`;
        default :data:`DEFAULT_INDEX_STORE`). "mmap" falls back to memory when the cache
        beside the database (:func:`index_cache_dir`) cannot be written or read.
    read_only : bool
        Always True: the library opens its database read-only (an import writes through
        :class:`~sketchanim.storage.db.Database`); False is refused.

    Raises
    ------
    LibraryError
        The file cannot be opened as a sketchanim database.
    """

    def __init__(self, path: str | os.PathLike, *, is_starter: bool = False, cache_mb: float = DEFAULT_CACHE_MB,
                 cache_clips: int | None = None, state: LibraryState | None = None, read_only: bool = True,
                 index_store: str = DEFAULT_INDEX_STORE) -> None:
        if not read_only:
            raise LibraryError(f"{path}: a Library only reads its database (imports open it with Database.open)")
        if index_store not in INDEX_STORES:
            raise ValueError(f"index_store must be one of {INDEX_STORES}, got {index_store!r}")
        self.index_store = index_store
        self.path = Path(path)
        self.is_starter = bool(is_starter)
        self.read_only = True
        self._local = threading.local()
        self._lock = threading.Lock()
        self._cache: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._cache_bytes = 0
        self._cache_budget = int(float(cache_mb) * 1e6)
        self._cache_size = None if cache_clips is None else int(cache_clips)
        self._clips: dict[int, ClipInfo] = {}
        self._index: _match.SnapshotIndex | None = None
        self._connections: list[Database] = []
        self._prefetch_order: list[int] = []
        self._check_order: list[int] = []  # clips whose motion check prefetch runs ahead of reads
        self._subsets: OrderedDict[tuple, _match.SnapshotIndex | None] = OrderedDict()  # clip filters' indexes
        self.n_clip_loads = 0  # clip arrays read from the database (cache misses and prefetches)
        self.last_threads = 0  # numba threads of the last query
        self.apply_state(self.load_state() if state is None else state)

    @classmethod
    def open_default(cls, path: str | os.PathLike | None = None) -> tuple[Library, DatabaseChoice]:
        """Open what :func:`choose_database` picks; returns the library and the choice."""
        choice = choose_database(path)
        return cls(choice.path, is_starter=choice.is_starter), choice

    # -- state ------------------------------------------------------------------------------------

    @property
    def title(self) -> str:
        """A short name for the window title: ``"Starter library"`` or the database file name."""
        return STARTER_TITLE if self.is_starter else self.path.name

    @property
    def index(self) -> _match.SnapshotIndex | None:
        """The matcher index (None when the database has no snapshots)."""
        return self._index

    @property
    def n_clips(self) -> int:
        return len(self._clips)

    @property
    def n_snapshots(self) -> int:
        return 0 if self._index is None else int(self._index.n)

    def clips(self) -> list[ClipInfo]:
        """Every clip, by id."""
        return [self._clips[k] for k in sorted(self._clips)]

    def clip(self, clip_id: int) -> ClipInfo:
        """One clip's row; KeyError naming it when absent."""
        try:
            return self._clips[int(clip_id)]
        except KeyError:
            raise KeyError(f"{self.path}: no clip with id {clip_id}") from None

    def db(self) -> Database:
        """This thread's connection to the database (opened on first use)."""
        db = getattr(self._local, "db", None)
        if db is None:
            try:
                db = Database.open(self.path, read_only=True)
            except DatabaseError as exc:
                raise LibraryError(str(exc)) from exc
            self._local.db = db
            with self._lock:
                self._connections.append(db)
        return db

    def load_state(self) -> LibraryState:
        """Read the clips and snapshots and build the matcher index, changing nothing.

        Safe on any thread, beside queries on the current state: it reads through a connection
        of its own, closed before it returns (the window reloads a library after an import
        this way, on a worker thread, then swaps the state in with :meth:`apply_state`).

        Raises
        ------
        LibraryError
            The file cannot be opened as a sketchanim database.
        """
        t0 = time.perf_counter()
        try:
            with Database.open(self.path, read_only=True) as db:
                clips = {c.id: c for c in db.clips()}
                arrays = db.load_snapshots()
        except DatabaseError as exc:
            raise LibraryError(str(exc)) from exc
        index = None
        if len(arrays):
            if clips:  # per clip, then spread over its snapshots (no per-snapshot Python)
                uniq, inv = np.unique(np.asarray(arrays.clip_ids), return_inverse=True)
                fps = np.array([clips[int(c)].fps for c in uniq], np.float64)[inv.reshape(-1)]
            else:
                fps = 120.0
            if self.index_store == "mmap":
                index = _mapped_index(index_cache_dir(self.path), _index_key(arrays, fps, "cube"), arrays, fps)
            if index is None:
                index = _match.SnapshotIndex.build(arrays.positions, arrays.clip_ids, arrays.frames, fps)
        del arrays
        _release_freed_memory()
        return LibraryState(clips, index, time.perf_counter() - t0)

    def apply_state(self, state: LibraryState) -> None:
        """Swap in a state from :meth:`load_state` (cheap: the clip caches are emptied). A query
        already running keeps the index it started with."""
        with self._lock:
            self._clips = dict(state.clips)
            self._index = state.index
            self._subsets.clear()
        self.clear_cache()

    def reload(self) -> None:
        """Re-read clips and snapshots (after an import) and rebuild the index, on this thread."""
        self.apply_state(self.load_state())

    def close(self) -> None:
        """Close every connection this library opened (from any thread)."""
        with self._lock:
            conns, self._connections = self._connections, []
        for db in conns:
            try:
                db.close()
            except Exception:  # a connection of another thread: sqlite refuses, the GC closes it
                pass
        self._local = threading.local()

    # -- clip data --------------------------------------------------------------------------------

    def _cached(self, clip_id: int) -> tuple[np.ndarray, np.ndarray | None] | None:
        with self._lock:
            hit = self._cache.get(clip_id)
            if hit is not None:
                self._cache.move_to_end(clip_id)
            return hit

    def _clip_arrays(self, clip_id: int, body: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """A clip's world positions and (``body``, or when cached) its body-frame positions."""
        clip_id = int(clip_id)
        hit = self._cached(clip_id)
        if hit is None:
            return self._load_clip(clip_id, recent=True, body=body)
        if body and hit[1] is None:  # cached for a preview or the refinement's frames: add the body frame
            return self._add_body(clip_id, hit[0])
        return hit

    @staticmethod
    def _entry_bytes(entry) -> int:
        return entry[0].nbytes + (0 if entry[1] is None else entry[1].nbytes)

    def _body_of(self, clip_id: int, world: np.ndarray) -> np.ndarray:
        body, _, _ = _snap.normalise(world, np.arange(len(world)), self.clip(clip_id).stature)
        body.setflags(write=False)
        return body

    def _add_body(self, clip_id: int, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        body = self._body_of(clip_id, world)
        with self._lock:
            old = self._cache.get(clip_id)
            if old is not None and old[0] is world and old[1] is None:
                self._cache[clip_id] = (world, body)
                self._cache_bytes += body.nbytes
                self._trim()
        return world, body

    def _load_clip(self, clip_id: int, recent: bool, body: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Read a clip (its motion checked once per database state: :meth:`Database.clip_positions`)
        into the cache: world positions, and the body frame when ``body``."""
        world = np.asarray(self.db().clip_positions(clip_id), dtype=np.float32)
        world.setflags(write=False)
        entry = (world, self._body_of(clip_id, world) if body else None)
        with self._lock:
            self.n_clip_loads += 1
            if clip_id in self._clips and clip_id not in self._cache:  # not dropped by a reload meanwhile
                self._cache[clip_id] = entry
                self._cache_bytes += self._entry_bytes(entry)
                if not recent:  # a prefetched clip goes first when room is needed
                    self._cache.move_to_end(clip_id, last=False)
                self._trim()
        return entry

    def _trim(self) -> None:
        # with self._lock held; the clip just added stays even when alone over the budget
        while len(self._cache) > 1 and (self._cache_bytes > self._cache_budget
                                        or (self._cache_size is not None and len(self._cache) > self._cache_size)):
            _, entry = self._cache.popitem(last=False)
            self._cache_bytes -= self._entry_bytes(entry)

    def clear_cache(self) -> None:
        """Drop every clip's positions from memory (:meth:`prefetch` starts again)."""
        with self._lock:
            self._cache.clear()
            self._cache_bytes = 0
            self._prefetch_order = sorted(self._clips, reverse=True)
            self._check_order = list(self._prefetch_order)

    @property
    def cache_bytes(self) -> int:
        """Bytes of clip positions held in memory."""
        return self._cache_bytes

    def prefetch(self, max_s: float = 0.005) -> bool:
        """Load clips into the cache ahead of queries, for about ``max_s`` seconds.

        Clips are read in id order, skipping those cached, until the cache would be full (the
        least recently used clip would have to go) or every clip is in. A query's frame
        refinement reads the full-rate frames of every clip its covered gaps lie in (a median of
        122, up to 332, on the held-out-like 200k library); a clip the cache misses costs its
        positions blob read (with its motion check when not checked ahead in this database
        state) and the body-frame normalisation of the frames gathered from it
        (:meth:`body_frames_many`; bench/README.md, "Memory at 2M snapshots"). The window's query thread calls this
        while it has nothing else to do. Once the cache is full, the clips not cached get their
        motion check ahead of their reads (:meth:`_check_ahead`): a read then costs the
        positions blob only, while the database state is the one checked.

        Returns
        -------
        bool
            Whether there is more to prefetch.
        """
        end = time.perf_counter() + max_s
        while True:
            with self._lock:
                # a clip cached without its body frame (read for a preview or the refinement's
                # frames) gets it added: a prefetched clip's frames are then slices
                while self._prefetch_order and (self._cache.get(self._prefetch_order[-1]) or (0, None))[1] is not None:
                    self._prefetch_order.pop()
                clip_id = self._prefetch_order[-1] if self._prefetch_order else None
                if clip_id is not None:
                    info = self._clips[clip_id]
                    held = self._cache.get(clip_id)
                    need = (1 if held is not None else 2) * info.n_frames * 18 * 3 * 4
                    if self._cache_bytes + need > self._cache_budget or (
                            held is None and self._cache_size is not None and len(self._cache) >= self._cache_size):
                        self._prefetch_order.clear()
                        clip_id = None
                    else:
                        self._prefetch_order.pop()
            if clip_id is None:  # the cache is full (or holds every clip)
                return self._check_ahead(end)
            try:
                if held is not None:
                    self._add_body(clip_id, held[0])
                else:
                    self._load_clip(clip_id, recent=False)
            except KeyError:  # dropped by a reload meanwhile (apply_state starts a new order)
                pass
            if time.perf_counter() >= end:
                with self._lock:
                    return bool(self._prefetch_order)

    def _check_ahead(self, end: float) -> bool:
        """Once the cache is full: the motion check of the clips not cached, until ``end``
        (:func:`time.perf_counter`), remembered by this thread's connection for the database
        state it ran in (:meth:`Database.motion_problem`), so that a query's reads of those clips
        need not hash them. A clip whose check fails is left for its read to report. Returns
        whether clips are left to check."""
        db = self.db()
        while True:
            with self._lock:
                while self._check_order and self._check_order[-1] in self._cache:
                    self._check_order.pop()
                if not self._check_order:
                    return False
                clip_id = self._check_order.pop()
            try:
                db.motion_problem(clip_id)
            except (KeyError, DatabaseError):  # gone meanwhile, or unreadable: its read says so
                pass
            if time.perf_counter() >= end:
                with self._lock:
                    return bool(self._check_order)

    def clip_positions(self, clip_id: int) -> np.ndarray:
        """World positions ``float32 [F, 18, 3]`` (metres, Y up) of every frame of a clip (read-only)."""
        return self._clip_arrays(clip_id, body=False)[0]

    def body_positions(self, clip_id: int) -> np.ndarray:
        """Body-frame positions ``float32 [F, 18, 3]`` (normalised like the snapshots) of a clip."""
        return self._clip_arrays(clip_id)[1]

    def body_frames(self, clip_id: int, frames) -> np.ndarray:
        """Body-frame positions ``float32 [K, 18, 3]`` of frames ``frames`` [K] of a clip: the
        same values as ``body_positions(clip_id)[frames]``, bit for bit
        (:func:`sketchanim.core.snapshots.normalise_frames`), normalising only those frames
        when the clip's body frame is not cached (a clip read for this is cached with its world
        positions only)."""
        return self.body_frames_many([(clip_id, frames)])[0]

    def body_frames_many(self, items) -> list[np.ndarray]:
        """:meth:`body_frames` of several ``(clip_id, frames)``, the frames of clips whose body
        frame is not cached normalised in one pass (:func:`~sketchanim.core.snapshots.normalise_frames_many`)."""
        out: list = [None] * len(items)
        todo, at = [], []
        for k, (clip_id, frames) in enumerate(items):
            clip_id = int(clip_id)
            frames = np.asarray(frames, np.int64)
            world, body = self._clip_arrays(clip_id, body=False)
            if body is not None:
                out[k] = body[frames]
            else:
                todo.append((world, frames, self.clip(clip_id).stature))
                at.append(k)
        for k, b in zip(at, _snap.normalise_frames_many(todo)):
            out[k] = b
        return out

    def frame_source(self) -> BodyFrames:
        """The body-frame source a query's frame refinement reads (:mod:`sketchanim.core.match.coverage`):
        whole clips through :meth:`body_positions`, chosen frames through :meth:`body_frames`."""
        return BodyFrames(self)

    # -- queries ----------------------------------------------------------------------------------

    def warm_up(self) -> float:
        """Prepare the matching kernels with one throw-away query of the rest pose seen from the front.

        The staged search's numba kernels take about 45 s to compile on a 2-core machine
        (measured 44.5 s on a fresh cache; 28.4 s before the coarse pass had its fitted
        start cameras; ``cache=True`` makes that once per installation and CPU; later processes
        load them in well under a second). The window calls this on a worker thread as it
        opens, so that the person's first strokes do not pay for it: until it is done they are
        answered by the numpy reference (:meth:`query`, ``engine=None``). Thread-safe beside
        queries on other threads (numba compiles under its own lock).

        Returns
        -------
        float
            Seconds taken; 0.0 when the library is empty (nothing to compile against).
        """
        if self._index is None:
            return 0.0
        rest = CANONICAL.rest_positions()
        t0 = time.perf_counter()
        self.query(from_points(np.c_[rest[:, 0], -rest[:, 1]] * 100.0), top_k=1, engine="fast")
        return time.perf_counter() - t0

    def query(self, query: SketchQuery | Pose2D | dict, top_k: int | None = None, *, threads: int | None = None,
              curves: tuple | None = None, engine: str | None = None, **search_kw) -> QueryOutcome:
        """Answer a query: the one path from the window, the command line, the self-test and the
        benchmarks to the engine.

        Parameters
        ----------
        query : SketchQuery, Pose2D or dict
            A :class:`~sketchanim.core.sketchquery.SketchQuery`; or a :class:`Pose2D`, or joints
            ``{name: (x, y)}`` in image pixels (y down; partial poses allowed, l/r unknown),
            wrapped with :meth:`SketchQuery.of_pose`. Several key poses are answered by
            :func:`sketchanim.core.multipose.search_multipose` (Eq. 6), one with curves by
            :func:`sketchanim.core.rerank.search_curves` (Eq. 5), else by
            :func:`sketchanim.core.match.search` with full-rate frame refinement. The query's
            ``clip_ids`` restrict the search to those clips (the restricted index is built
            once per clip set and kept until :meth:`apply_state`).
        top_k : int, optional
            Number of results; default the SketchQuery's own, :data:`DEFAULT_TOP_K` for a pose.
        threads : int, optional
            numba threads for this query in the calling thread. Default: one thread below
            :data:`PARALLEL_MIN_SNAPSHOTS` snapshots (launching a parallel kernel costs more than
            it saves on small work, up to 15 ms per launch on a loaded 2-core machine), else all
            cores less those that other threads beyond one want at the moment of the query
            (Linux: the running count of ``/proc/loadavg``; elsewhere all cores). The kernels split their
            work evenly between threads, so one thread on a busy core holds the whole query up:
            on the 2-core machine at load 4.7, 1 thread took 64 ms where 2 took 129 ms (bare
            ``match.search`` on 200k snapshots). The window stops its preview renders while a
            query runs, so its own cores are free then (:attr:`last_threads` says what was used).
        curves : (motion_curves, rotation_curves), optional
            With a pose only: a sketch's ``SketchPose.motion_curves`` / ``.rotation_curves``,
            made the key pose's curves.
        engine : {None, "fast", "reference"}
            Which implementation answers (:func:`~sketchanim.storage.query_engine.choose_engine`):
            None picks the numba kernels when they are compiled or cached, else, on a library
            of up to ``REFERENCE_MAX_SNAPSHOTS`` snapshots and a one-pose query without curves,
            the numpy reference (no compile; the same results). ``QueryOutcome.engine`` says
            which answered.
        **search_kw
            Passed to the engine function (``w``, ``n_candidates``, ``suppress_s``, ``plan``,
            ``strategy``...).

        Returns
        -------
        QueryOutcome
            The results (a result with a non-finite number, from damaged stored motion, is
            left out and listed in ``dropped``), with ``query`` the SketchQuery answered.

        Raises
        ------
        sketchanim.core.match.MatchError
            The pose has no bone to match, or the library is empty.
        sketchanim.core.multipose.MultiPoseError
            A multi-pose query that cannot be run.
        ValueError
            ``engine`` is not a known name, or ``"reference"`` for a query it cannot answer.
        """
        t0 = time.perf_counter()
        q = as_query(query, top_k, DEFAULT_TOP_K, curves)
        with self._lock:  # one state: apply_state swaps both together
            index, clips = self._index, self._clips
        if index is None:
            raise _match.MatchError(f"{self.title}: the library has no motion yet (import some first)")
        if q.clip_ids is not None:
            index = self._subset(index, q.clip_ids)
            if index is None:  # none of the clips is in the library (any more)
                return QueryOutcome((), (time.perf_counter() - t0) * 1e3, 0, q)
        used = choose_engine(q, index.n, engine)
        if used == "fast":  # the reference is numpy: numba's threads are not its to set
            self.last_threads = _set_threads(index.n if threads is None else threads, threads is not None)
        m = run_engine(index, q, world=self.clip_positions, frames=self.frame_source(),
                       fps=lambda c: clips[int(c)].fps, engine=used, **search_kw)
        results, dropped = results_from_records(m.records(), clips)
        return QueryOutcome(results, (time.perf_counter() - t0) * 1e3, index.n, q, dropped, used,
                            ranking=getattr(m, "ranking", "fit"))

    SUBSET_CACHE = 8  # clip filters whose restricted index is kept

    def _subset(self, index: _match.SnapshotIndex, clip_ids: tuple[int, ...]) -> _match.SnapshotIndex | None:
        key = (id(index), clip_ids)
        with self._lock:
            if key in self._subsets and self._index is index:
                self._subsets.move_to_end(key)
                return self._subsets[key]
        sub = clip_subset(index, clip_ids)
        with self._lock:
            if self._index is index:  # not swapped by a reload meanwhile
                self._subsets[key] = sub
                while len(self._subsets) > self.SUBSET_CACHE:
                    self._subsets.popitem(last=False)
        return sub


class BodyFrames:
    """A library's body-frame positions as a frame source of the refinement
    (:mod:`sketchanim.core.match.coverage`): ``source(clip_id)`` is :meth:`Library.body_positions`,
    ``source.frames_of(clip_id)`` the clip's frame count and its cached body frame (or None),
    ``source.take_many(items)`` :meth:`Library.body_frames_many`."""

    def __init__(self, library: Library):
        self.library = library

    def __call__(self, clip_id: int) -> np.ndarray:
        return self.library.body_positions(clip_id)

    def frames_of(self, clip_id: int) -> tuple[int, np.ndarray | None]:
        world, body = self.library._clip_arrays(clip_id, body=False)  # the clip as read (then cached)
        return len(world), body

    def take_many(self, items) -> list[np.ndarray]:
        return self.library.body_frames_many(items)
