"""Where numba's ``cache=True`` kernels are cached: only in folders the user owns.

numba's cache index is a pickle: whoever can put a file in the folder a kernel's cache is read
from runs code as the user who imports the kernel. The locators here therefore use a folder only
when it passes these checks (POSIX; :func:`prepare`): it and every cache sub-folder is a real
directory (``lstat``: not a symbolic link), owned by the current uid and not writable by group
or others (:func:`folder_problem`); every entry in the folder holding the index is the user's
and not a link; and every folder above the cache root (resolved, so numba never walks through a
link) is the user's or root's and not writable by others unless sticky (``/tmp``), or
group-writable only for the user's private group, so that nobody else can swap the folder
between the check and numba's ``open``. Missing folders are made with ``mkdir(path, 0o700)``
and checked again afterwards (the umask only removes bits, and is undone with ``chmod 0700``
when it took the owner's own; a racing ``mkdir`` by someone else fails the ownership check).
The cache folders and their files are checked when a kernel is decorated and again before every
cache load, save and flush (:func:`install_guard` wraps numba's ``Cache._load_overload``,
``Cache._save_overload`` and ``Cache.flush``, for these locators only); the folders above, which
nobody else can change once they pass, when the kernel is decorated. A folder that fails is
never read from or written to; when no folder passes, the kernel is compiled in memory in every
process (nothing loaded from or saved to disk) and :func:`cache_status` says so in one line.
There is no fallback to a shared temporary folder. On Windows only the "real directory, no link
or junction" part is checked (ACLs are not): the cache folders there are in the user's profile.

:class:`BundleCacheLocator` is the frozen (PyInstaller) application's locator, named in
``NUMBA_CACHE_LOCATOR_CLASSES`` by the runtime hook ``packaging/rthook_numba_cache.py``: a
frozen app's kernels have no source file on disk, so numba's own locators would ignore
``NUMBA_CACHE_DIR`` and use a folder that depends on the current directory. Its cache is
``<root>/<module>`` for the first usable root of :func:`cache_roots` (``NUMBA_CACHE_DIR`` if
set, then ``platformdirs.user_cache_dir("sketchanim")/numba``), stamped with the executable's
hash (the one-folder executable carries the application's bytecode), so a rebuilt application
never loads kernels compiled for another one. Nothing is ever written inside the bundle.

:class:`SourceCacheLocator` serves a source (pip or editable) install: importing ``sketchanim``
calls :func:`install`, which puts it first in numba's default locator list as soon as
``numba.core.caching`` is imported (an import hook, so that ``import sketchanim`` does not
import numba), before any kernel of ``sketchanim.core`` is decorated. It takes only functions of
``sketchanim`` modules (others get numba's own locators) and keeps numba's layout and source
stamps: ``NUMBA_CACHE_DIR/<numba sub-folder>`` when set, else the user cache folder
``platformdirs.user_cache_dir("sketchanim")/numba/<numba sub-folder>`` (the sub-folder: the
source folder's name and the SHA-1 of its path, as numba names it), for a pip, a system-wide and
an editable install alike: nothing is written into the source tree (numba's default, the
``__pycache__`` beside the kernel's source, is never used).
"""

from __future__ import annotations

import errno
import functools
import hashlib
import importlib.abc
import os
import stat
import sys
import tempfile
import threading

try:  # POSIX only: on Windows no folder is judged by its group
    import grp
    import pwd
except ImportError:
    grp = pwd = None

#: cache path reported to numba for a kernel compiled in memory: nothing can exist below a
#: device file, so even an unguarded numba could not load anything from it
DISABLED_PATH = os.path.join(os.devnull, "sketchanim-numba-cache-disabled")

_IN_MEMORY = "compiling in memory; the first query of every run waits for the compile"
_POSIX = os.name == "posix"
_REPARSE = getattr(stat, "FILE_ATTRIBUTE_REPARSE_POINT", 0x400)

_lock = threading.Lock()
_refused: dict[str, None] = {}  # "<folder> <reason>" of reported refusals, in order
_used: dict[str, None] = {}  # cache roots in use
_disabled = False  # some kernel compiles in memory
_writable: set[str] = set()  # leaf folders whose write probe passed in this process


# ----------------------------------------------------------------------------- folder checks


def folder_problem(path: str) -> str | None:
    """Why the existing or missing folder ``path`` may not hold cache files, or None.

    Parameters
    ----------
    path : str
        Absolute path of a cache folder (a root or one of its sub-folders).

    Returns
    -------
    str or None
        A reason phrase to follow the path ("is owned by uid 1001", "is a symbolic link",
        "is group-writable (mode 0775)", ...), None when the folder passes.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return "does not exist"
    except OSError as e:
        return f"cannot be examined ({e.strerror})"
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a folder"
    if not _POSIX:
        if getattr(st, "st_file_attributes", 0) & _REPARSE:
            return "is a link (reparse point)"
        return None
    if st.st_uid != os.getuid():
        return f"is owned by uid {st.st_uid}"
    mode = stat.S_IMODE(st.st_mode)
    if mode & stat.S_IWOTH:
        return f"is writable by other users (mode {mode:04o})"
    if mode & stat.S_IWGRP:
        return f"is group-writable (mode {mode:04o})"
    return None


@functools.lru_cache(maxsize=None)
def _private_group(gid: int) -> bool:
    """Whether ``gid`` is the user's own group (user private groups: same name, no other
    member), so that a group-writable folder of it is writable by the user alone."""
    if grp is None or pwd is None:
        return False
    try:
        name = pwd.getpwuid(os.getuid()).pw_name
        g = grp.getgrgid(gid)
    except KeyError:
        return False
    return gid == os.getgid() and g.gr_name == name and set(g.gr_mem) <= {name}


def _ancestor_problem(path: str) -> str | None:
    """Why the existing folder ``path`` above a cache root lets someone else replace what is
    below it, or None."""
    try:
        st = os.lstat(path)
    except OSError as e:
        return f"cannot be examined ({e.strerror})"
    if stat.S_ISLNK(st.st_mode):  # not reached: the path above a root is resolved first
        return "is a symbolic link"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a folder"
    if not _POSIX:
        return None
    if st.st_uid not in (0, os.getuid()):
        return f"is owned by uid {st.st_uid}"
    mode = stat.S_IMODE(st.st_mode)
    if mode & stat.S_ISVTX:  # sticky (/tmp): others cannot rename or delete what is ours
        return None
    if mode & stat.S_IWOTH:
        return f"is writable by other users (mode {mode:04o})"
    if mode & stat.S_IWGRP and not _private_group(st.st_gid):
        return f"is group-writable (mode {mode:04o})"
    return None


def _make_private(path: str) -> str | None:
    """``mkdir(path, 0o700)`` unless it exists, then :func:`folder_problem` of it."""
    try:
        os.mkdir(path, 0o700)
        created = True
    except FileExistsError:
        created = False  # ours from an earlier run, or someone else's: checked below
    except OSError as e:
        return f"cannot be created ({e.strerror})"
    why = folder_problem(path)
    if why is None and created and _POSIX and stat.S_IMODE(os.lstat(path).st_mode) != 0o700:
        try:  # a umask that took the owner's own bits away
            os.chmod(path, 0o700)
        except OSError as e:
            return f"cannot be made 0700 ({e.strerror})"
    return why


def _entries_problem(path: str) -> str | None:
    """Why a file in the cache folder ``path`` may not be read, or None: every entry must be
    the user's own and not a link."""
    try:
        with os.scandir(path) as it:
            for entry in it:
                st = entry.stat(follow_symlinks=False)
                if stat.S_ISLNK(st.st_mode):
                    return f"holds a symbolic link {entry.name!r}"
                if _POSIX and st.st_uid != os.getuid():
                    return f"holds {entry.name!r}, owned by uid {st.st_uid}"
    except OSError as e:
        return f"cannot be listed ({e.strerror})"
    return None


def _write_probe(path: str) -> str | None:
    if path in _writable:
        return None
    try:
        tempfile.TemporaryFile(dir=path).close()
    except OSError as e:
        return f"is not writable ({e.strerror})"
    _writable.add(path)
    return None


def _chain(root: str, subdirs: tuple[str, ...]) -> list[str]:
    out = [root]
    for s in subdirs:
        out.append(os.path.join(out[-1], s))
    return out


def _check_chain(root: str, subdirs: tuple[str, ...]) -> str | None:
    """Make (0700) and check ``root`` and its ``subdirs``, the files of the last one, and that it
    can be written; None when all pass, else ``"<folder> <reason>"``."""
    chain = _chain(root, subdirs)
    for p in chain:
        why = _make_private(p)
        if why:
            return f"{p} {why}"
    leaf = chain[-1]
    why = _entries_problem(leaf) or _write_probe(leaf)
    return f"{leaf} {why}" if why else None


def resolve_root(root: str) -> str:
    """``root`` made absolute with the folders above it resolved (its last part stays as it is:
    a link there is refused, not followed), so that numba never walks through a link."""
    root = os.path.abspath(root)
    return os.path.join(os.path.realpath(os.path.dirname(root)), os.path.basename(root))


def prepare(root: str, subdirs: tuple[str, ...] = ()) -> tuple[str | None, str | None]:
    """Make and check the cache folder ``root/subdirs...`` (see the module docstring).

    Parameters
    ----------
    root : str
        The cache root (``NUMBA_CACHE_DIR``, a ``__pycache__``, the user cache folder).
    subdirs : tuple of str
        Sub-folders below ``root``, outermost first.

    Returns
    -------
    (str, None) or (None, str)
        The checked leaf folder, or the refusal ``"<folder> <reason>"``.
    """
    root = resolve_root(root)
    above, missing = os.path.dirname(root), []
    while not os.path.lexists(above):
        missing.append(above)
        parent = os.path.dirname(above)
        if parent == above:
            break
        above = parent
    p = above
    while True:
        why = _ancestor_problem(p)
        if why:
            return None, f"{root} is inside {p}, which {why}"
        parent = os.path.dirname(p)
        if parent == p:
            break
        p = parent
    for p in reversed(missing):
        why = _make_private(p)
        if why:
            return None, f"{p} {why}"
    why = _check_chain(root, subdirs)
    if why:
        return None, why
    return _chain(root, subdirs)[-1], None


# ----------------------------------------------------------------------------- status


def _note(refused: str | None = None, used: str | None = None, disabled: bool = False) -> None:
    global _disabled
    with _lock:
        if refused:
            _refused.setdefault(refused, None)
        if used:
            _used.setdefault(used, None)
        _disabled = _disabled or disabled


def cache_status() -> str | None:
    """One line for the CLI and the window when the kernel cache is not where it should be.

    Valid once the kernels are decorated (``sketchanim.core.match`` imported); it also reflects
    folders refused later, before a cache load or save.

    Returns
    -------
    str or None
        None when no cache folder was refused (a ``__pycache__`` beside a source install's
        kernels that is not the user's is passed over without a word, as numba does); else, e.g.,
        ``"numba kernel cache disabled: /tmp/x is owned by uid 1001 (compiling in memory; the
        first query of every run waits for the compile)"``, or, when another folder of the
        user's is used instead, ``"numba kernel cache in /home/u/.cache/sketchanim/numba:
        /tmp/x is owned by uid 1001"``.
    """
    with _lock:
        refused = list(_refused)
        if not refused and not _disabled:
            return None
        why = "; ".join(refused) if refused else "no cache folder is usable"
        if _disabled:
            return f"numba kernel cache disabled: {why} ({_IN_MEMORY})"
        return f"numba kernel cache in {', '.join(_used)}: {why}"


# ----------------------------------------------------------------------------- locators


@functools.lru_cache(maxsize=None)
def _file_digest(path: str, mtime_ns: int, size: int) -> bytes:
    # mtime and size are part of the key so that a replaced file is hashed again.
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.digest()


def _digest(path: str) -> bytes:
    st = os.stat(path)
    return _file_digest(path, st.st_mtime_ns, st.st_size)


def executable_stamp() -> str:
    """SHA-256 (hex) of ``sys.executable``: what a frozen app's cached kernel was compiled for."""
    return _digest(sys.executable).hex()


def user_cache_root() -> str:
    """``platformdirs.user_cache_dir("sketchanim")/numba``: the user's own kernel cache folder."""
    # platformdirs: 2.4 ms of every start-up (import sketchanim: 53 ms); only kernels need it
    import platformdirs

    return os.path.join(platformdirs.user_cache_dir("sketchanim"), "numba")


def _numba_cache_dir() -> str:
    mod = sys.modules.get("numba.core.config")
    value = mod.CACHE_DIR if mod is not None else os.environ.get("NUMBA_CACHE_DIR", "")
    return os.path.abspath(value) if value else ""


def cache_roots() -> list[str]:
    """The frozen app's candidate cache roots, in order of preference (absolute paths):
    ``NUMBA_CACHE_DIR`` if set, then :func:`user_cache_root`."""
    roots = [_numba_cache_dir()] if _numba_cache_dir() else []
    roots.append(os.path.abspath(user_cache_root()))
    return list(dict.fromkeys(roots))


class SafeCacheLocator:
    """A numba cache locator (numba calls these methods; see ``numba.core.caching``) whose
    folder passed :func:`prepare`, or that compiles in memory (``get_cache_path()`` is then
    :data:`DISABLED_PATH` and :meth:`usable` is False).

    Subclasses give :meth:`candidates` and :meth:`get_source_stamp`.
    """

    def __init__(self, py_func, py_file: str, root: str | None, subdirs: tuple[str, ...], leaf: str | None):
        self._py_file = py_file  # numba reads it for its "cannot cache" warning
        self._lineno = py_func.__code__.co_firstlineno
        self._root, self._subdirs = root, subdirs
        self._cache_path = leaf if leaf is not None else DISABLED_PATH
        self._disabled = leaf is None

    # numba's locator interface
    def get_cache_path(self) -> str:
        return self._cache_path

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    def get_source_stamp(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def ensure_cache_path(self) -> None:
        """Called by numba before a save: the folder is checked (made again if removed)."""
        if not self.usable():
            raise OSError(errno.EACCES, "numba kernel cache folder refused", self._cache_path)

    def usable(self) -> bool:
        """Whether the cache folder may be used now (checked again on every call; once it
        fails, the kernel compiles in memory for the rest of the process)."""
        if self._disabled:
            return False
        why = _check_chain(self._root, self._subdirs)
        if why:
            self._disabled = True
            _note(refused=why, disabled=True)
            return False
        return True

    @classmethod
    def takes(cls, py_func, py_file: str) -> bool:
        """Whether this locator caches ``py_func`` (else numba tries its next locator)."""
        return True

    @classmethod
    def candidates(cls, py_func, py_file: str):
        """Yield ``(root, subdirs, reported)`` to try in order (``reported``: a refusal of it
        goes into :func:`cache_status`)."""
        raise NotImplementedError

    @classmethod
    def from_function(cls, py_func, py_file: str):
        if not cls.takes(py_func, py_file):
            return None
        guarded = install_guard()
        for root, subdirs, reported in cls.candidates(py_func, py_file):
            root = resolve_root(root)
            leaf, why = prepare(root, subdirs)
            if leaf is not None:
                _note(used=root)
                return cls(py_func, py_file, root, subdirs, leaf)
            if reported:
                _note(refused=why)
        if not guarded:
            return None  # numba's internals changed: no way to compile in memory safely
        _note(disabled=True)
        return cls(py_func, py_file, None, (), None)


class BundleCacheLocator(SafeCacheLocator):
    """The frozen app's locator (see the module docstring): ``<root>/<module>`` of the first
    usable root of :func:`cache_roots`, stamped with :func:`executable_stamp`."""

    @classmethod
    def candidates(cls, py_func, py_file):
        module = getattr(py_func, "__module__", None) or os.path.splitext(os.path.basename(py_file))[0]
        for root in cache_roots():
            yield root, (module,), True

    def get_source_stamp(self) -> str:
        return executable_stamp()


def _numba_subpath(py_file: str) -> str:
    # numba's _CacheLocator.get_suitable_cache_subpath: the source folder's name and SHA-1
    subpath = os.path.dirname(os.path.abspath(py_file))
    return "_".join([os.path.split(subpath)[-1], hashlib.sha1(subpath.encode()).hexdigest()])


class SourceCacheLocator(SafeCacheLocator):
    """A source install's locator for ``sketchanim`` functions (see the module docstring), with
    numba's own layout and source stamp (SHA-256 digest of the kernel's source file)."""

    @classmethod
    def takes(cls, py_func, py_file):
        module = getattr(py_func, "__module__", None) or ""
        ours = module == "sketchanim" or module.startswith("sketchanim.")
        return ours and not getattr(sys, "frozen", False) and os.path.isfile(py_file)

    @classmethod
    def candidates(cls, py_func, py_file):
        sub = (_numba_subpath(py_file),)
        if _numba_cache_dir():
            yield _numba_cache_dir(), sub, True
        # the user's cache folder for every install kind: never files in a checkout or a
        # site-packages tree (the sub-folder keeps two checkouts' kernels apart)
        yield user_cache_root(), sub, True

    def get_source_stamp(self) -> bytes:
        return _digest(self._py_file)


# ----------------------------------------------------------------------------- numba hooks


def install_guard() -> bool:
    """Wrap numba's ``Cache._load_overload``, ``_save_overload`` and ``flush`` so that a cache
    whose locator is a :class:`SafeCacheLocator` is used only while :meth:`~SafeCacheLocator.usable`
    (other caches are untouched). Idempotent; False when numba lacks these methods."""
    # numba: 0.3 s, and `import sketchanim` must not import it (this module is imported by it)
    from numba.core import caching

    cache = caching.Cache
    if getattr(cache, "_sketchanim_guard", False):
        return True
    load = getattr(cache, "_load_overload", None)
    save = getattr(cache, "_save_overload", None)
    flush = getattr(cache, "flush", None)
    if not (callable(load) and callable(save) and callable(flush)):
        return False

    def refused(self) -> bool:
        loc = getattr(getattr(self, "_impl", None), "locator", None)
        return isinstance(loc, SafeCacheLocator) and not loc.usable()

    @functools.wraps(load)
    def _load_overload(self, sig, target_context):
        return None if refused(self) else load(self, sig, target_context)

    @functools.wraps(save)
    def _save_overload(self, sig, data):
        if not refused(self):
            save(self, sig, data)

    @functools.wraps(flush)
    def _flush(self):
        if not refused(self):
            flush(self)

    cache._load_overload, cache._save_overload, cache.flush = _load_overload, _save_overload, _flush
    cache._sketchanim_guard = True
    return True


def _patch_numba() -> None:
    """The guard, and :class:`SourceCacheLocator` first among numba's default locators."""
    # numba: not imported by `import sketchanim`; the import hook runs this once it is loaded
    from numba.core import caching

    if not install_guard():
        return  # leave numba's defaults alone rather than half-install
    classes = list(caching.CacheImpl._locator_classes)
    if SourceCacheLocator not in classes:
        caching.CacheImpl._locator_classes = [SourceCacheLocator, *classes]


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """Runs :func:`_patch_numba` right after ``numba.core.caching`` is executed (numba imports
    it with the dispatcher, before any function is decorated)."""

    _name = "numba.core.caching"
    _busy = False

    def find_spec(self, fullname, path=None, target=None):
        if fullname != self._name or self._busy:
            return None
        self._busy = True  # a finder below that asks importlib again is not answered twice
        try:
            for finder in sys.meta_path:
                if finder is self or not hasattr(finder, "find_spec"):
                    continue
                spec = finder.find_spec(fullname, path, target)
                if spec is not None:
                    break
            else:
                return None
        finally:
            self._busy = False
        if spec.loader is not None and hasattr(spec.loader, "exec_module"):
            spec.loader = _PatchingLoader(spec.loader)
        return spec


class _PatchingLoader(importlib.abc.Loader):
    def __init__(self, inner):
        self._inner = inner

    def create_module(self, spec):
        return self._inner.create_module(spec)

    def exec_module(self, module):
        self._inner.exec_module(module)
        _remove_hook()
        _patch_numba()

    def __getattr__(self, name):  # get_code, get_source, get_resource_reader, ...
        return getattr(self._inner, name)


def _remove_hook() -> None:
    sys.meta_path[:] = [f for f in sys.meta_path if not isinstance(f, _PatchOnImport)]


def install() -> None:
    """Make :class:`SourceCacheLocator` and the guard apply to every kernel decorated from now
    on (called by ``import sketchanim``): at once when numba is already imported, else right
    after numba imports ``numba.core.caching``. A ``NUMBA_CACHE_LOCATOR_CLASSES`` setting
    (the frozen app's, or the user's) replaces numba's default list, and with it this one."""
    if "numba.core.caching" in sys.modules:
        _patch_numba()
    elif not any(isinstance(f, _PatchOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _PatchOnImport())
