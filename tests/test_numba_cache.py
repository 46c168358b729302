"""The numba kernel cache cannot be planted (sketchanim.numba_cache).

An attacker who can write the folder a kernel's cache is read from plants a numba index (a
pickle) that creates a marker file when loaded. Each test runs a small ``@njit(cache=True)``
kernel in a fresh interpreter, configured as the frozen app (``packaging/rthook_numba_cache.py``)
or as a source install (``import sketchanim``, the kernel in a ``sketchanim.*`` module), and
asserts that the marker is not created, the kernel still gives the right value, and
``cache_status()`` names the refused folder and why; and that a folder the user owns is made
0700 and loaded from on the next run.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import pytest

from sketchanim import numba_cache as nc

ROOT = Path(__file__).resolve().parents[1]
RTHOOK = ROOT / "packaging" / "rthook_numba_cache.py"
ATTACKER = 1001  # another user's uid (the tests run as root in CI, so they can chown to it)
AS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0

pytestmark = pytest.mark.skipif(os.name != "posix", reason="ownership checks are POSIX only")

KERNEL = textwrap.dedent("""
    from numba import njit


    @njit(cache=True)
    def add(a, b):
        return a + b
""")

# One run of the kernel in a fresh process, as the app does it; prints one JSON line.
DRIVER = textwrap.dedent("""
    import importlib.util, json, os, runpy, sys
    os.umask(int(os.environ["PROBE_UMASK"], 8))
    src, mode = sys.argv[1], sys.argv[2]
    if mode == "frozen":
        runpy.run_path(os.environ["PROBE_RTHOOK"])  # what the PyInstaller runtime hook does
        sys.path.insert(0, src)
        import probe_kernel as mod
    else:  # a source install: sketchanim's own locator, the kernel in a sketchanim module
        import sketchanim
        spec = importlib.util.spec_from_file_location("sketchanim._probe_kernel", os.path.join(src, "probe_kernel.py"))
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
    result = mod.add(2, 3)
    from sketchanim.numba_cache import cache_status
    st = mod.add.stats
    print(json.dumps({"result": result, "hits": sum(st.cache_hits.values()), "misses": sum(st.cache_misses.values()),
                      "path": st.cache_path, "locator": type(mod.add._cache._impl.locator).__name__,
                      "status": cache_status()}))
""")


@pytest.fixture
def probe(tmp_path):
    """A kernel module in ``tmp_path/src`` and a runner for it in a fresh interpreter."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "probe_kernel.py").write_text(KERNEL)
    (tmp_path / "driver.py").write_text(DRIVER)
    xdg = tmp_path / "xdg"  # the user's cache home (platformdirs reads XDG_CACHE_HOME)
    (tmp_path / "tmp").mkdir()

    def run(mode, numba_cache_dir=None, umask="022"):
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
        env.update(XDG_CACHE_HOME=str(xdg), TMPDIR=str(tmp_path / "tmp"), PROBE_UMASK=umask,
                   PROBE_RTHOOK=str(RTHOOK), PYTHONDONTWRITEBYTECODE="1")
        if numba_cache_dir is not None:
            env["NUMBA_CACHE_DIR"] = str(numba_cache_dir)
        proc = subprocess.run([sys.executable, str(tmp_path / "driver.py"), str(src), mode], capture_output=True,
                              text=True, env=env, cwd=tmp_path, timeout=300)
        assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stdout + proc.stderr
        return json.loads(proc.stdout.splitlines()[-1])

    run.src, run.xdg, run.tmp = src, xdg, tmp_path / "tmp"
    run.user_cache = xdg / "sketchanim" / "numba"
    return run


def _index_name(src: Path) -> str:
    """numba's index file name of ``probe_kernel.add``."""
    code = compile(KERNEL, str(src / "probe_kernel.py"), "exec")
    (fn,) = [c for c in code.co_consts if hasattr(c, "co_firstlineno")]
    return f"probe_kernel.add-{fn.co_firstlineno}.py{sys.version_info[0]}{sys.version_info[1]}{sys.abiflags}.nbi"


class _Payload:
    """Unpickled, it creates ``marker``: what a planted index runs as the user."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def _plant_index(folder: Path, src: Path, marker: Path, owner: int | None) -> None:
    """A crafted index for probe_kernel.add in ``folder`` (made if missing), owned by ``owner``."""
    folder.mkdir(parents=True, exist_ok=True)
    index = folder / _index_name(src)
    with open(index, "wb") as f:
        pickle.dump(numba.__version__, f, protocol=-1)  # numba's version header, then (stamp, overloads)
        f.write(pickle.dumps((_Payload(marker), {}), protocol=-1))
    if owner is not None:
        os.chown(index, owner, owner)
        os.chown(folder, owner, owner)


def _plant_folder(root: Path, src: Path, marker: Path, how: str) -> None:
    """An attacker's cache folder ``root`` with the crafted index wherever either locator looks
    (``<root>/<module>`` for the frozen app, ``<root>/<numba sub-folder>`` for a source install).

    how: ``"other-uid"`` (root owned by the attacker), ``"writable"`` (the user's, mode 0777),
    ``"symlink"`` (a link to the attacker's folder), ``"sub-folder"`` (the user's root, 0700,
    whose cache sub-folders are the attacker's)."""
    owner = ATTACKER if AS_ROOT else None
    target = root.with_name(root.name + "-attacker") if how == "symlink" else root
    subs = ["probe_kernel", "sketchanim._probe_kernel", nc._numba_subpath(str(src / "probe_kernel.py"))]
    for sub in subs:
        _plant_index(target / sub, src, marker, owner if how in ("other-uid", "symlink", "sub-folder") else None)
        if how == "writable":
            os.chmod(target / sub, 0o777)
    if how == "symlink":
        root.symlink_to(target, target_is_directory=True)
    if how == "writable":
        os.chmod(root, 0o777)
    elif how == "sub-folder":
        os.chmod(root, 0o700)
    elif owner is not None:
        os.chown(target, owner, owner)


def _reason(how: str) -> str:
    if how == "symlink":
        return "is a symbolic link"
    if how == "writable":
        return "is writable by other users (mode 0777)"
    return f"is owned by uid {ATTACKER}"


def _tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() else []


HOWS = ["writable", "symlink"] + (["other-uid", "sub-folder"] if AS_ROOT else [])


def test_the_planted_index_runs_code_under_numbas_own_locator(probe, tmp_path):
    """The payload is real: numba's own NUMBA_CACHE_DIR locator, without sketchanim's, loads it."""
    planted, marker = tmp_path / "planted", tmp_path / "PWNED"
    _plant_folder(planted, probe.src, marker, "writable")
    script = (f"import sys; sys.path.insert(0, {str(probe.src)!r}); import probe_kernel; "
              "print(probe_kernel.add(2, 3))")
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    env.update(NUMBA_CACHE_DIR=str(planted), NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert proc.stdout.strip() == "5", proc.stderr
    assert marker.exists()


@pytest.mark.parametrize("mode", ["frozen", "source"])
@pytest.mark.parametrize("how", HOWS)
def test_planted_numba_cache_dir_is_refused_and_the_user_cache_used(probe, tmp_path, mode, how):
    planted, marker = tmp_path / "planted", tmp_path / "PWNED"
    _plant_folder(planted, probe.src, marker, how)
    before = _tree(planted.resolve())
    out = probe(mode, planted)
    assert out["result"] == 5 and not marker.exists()
    if how == "sub-folder":
        sub = "probe_kernel" if mode == "frozen" else nc._numba_subpath(str(probe.src / "probe_kernel.py"))
        refused = f"{planted / sub} {_reason(how)}"
    else:
        refused = f"{planted} {_reason(how)}"
    assert _tree(planted.resolve()) == before  # nothing written there either
    # the next folder of the user's own: the platformdirs cache, made 0700 (a source install
    # too: never the __pycache__ beside the kernel's source)
    assert out["status"] == f"numba kernel cache in {probe.user_cache}: {refused}"
    assert out["path"] == str(probe.user_cache / ("probe_kernel" if mode == "frozen" else
                                                  nc._numba_subpath(str(probe.src / "probe_kernel.py"))))
    assert stat.S_IMODE(os.lstat(probe.user_cache).st_mode) == 0o700
    assert not (probe.src / "__pycache__").exists() or not any((probe.src / "__pycache__").glob("*.nb[ic]"))
    assert (Path(out["path"]) / _index_name(probe.src)).is_file()
    again = probe(mode, planted)
    assert (again["result"], again["hits"], again["misses"]) == (5, 1, 0) and not marker.exists()


@pytest.mark.parametrize("mode", ["frozen", "source"])
@pytest.mark.parametrize("how", ["writable"] + (["other-uid"] if AS_ROOT else []))
def test_no_safe_folder_compiles_in_memory_and_says_so(probe, tmp_path, mode, how):
    planted, marker = tmp_path / "planted", tmp_path / "PWNED"
    _plant_folder(planted, probe.src, marker, how)
    _plant_folder(probe.user_cache, probe.src, marker, how)  # the user cache folder is planted too
    if mode == "source":
        _plant_folder(probe.src / "__pycache__", probe.src, marker, how)
        _plant_index(probe.src / "__pycache__", probe.src, marker, ATTACKER if how == "other-uid" else None)
    trees = {p: _tree(p) for p in (planted, probe.user_cache, probe.src)}
    for _ in range(2):  # and the next run neither loads nor finds anything saved
        out = probe(mode, planted)
        assert (out["result"], out["hits"], out["misses"]) == (5, 0, 1) and not marker.exists()
        assert out["path"] == nc.DISABLED_PATH
        assert out["status"] == (f"numba kernel cache disabled: {planted} {_reason(how)}; "
                                 f"{probe.user_cache} {_reason(how)} (compiling in memory; "
                                 "the first query of every run waits for the compile)")
        assert {p: _tree(p) for p in trees} == trees


@pytest.mark.parametrize("mode", ["frozen", "source"])
def test_the_old_temporary_fallback_folder_is_never_used(probe, tmp_path, mode):
    """Where the cache folder cannot be made, the kernels used to go to
    ``<tempdir>/sketchanim-numba-<uid>``, a name anyone could make first."""
    marker = tmp_path / "PWNED"
    old = probe.tmp / f"sketchanim-numba-{os.getuid()}"
    _plant_folder(old, probe.src, marker, "other-uid" if AS_ROOT else "writable")
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    unusable = blocker / "numba"
    out = probe(mode, unusable)
    assert out["result"] == 5 and not marker.exists()
    assert str(old) not in out["path"]
    assert f"{unusable} is inside {blocker}, which is not a folder" in out["status"]
    # nothing usable at all: still never the temporary folder
    shutil.rmtree(probe.xdg, ignore_errors=True)
    probe.xdg.write_text("not a folder either")
    (probe.src / "__pycache__").mkdir(exist_ok=True)
    os.chmod(probe.src / "__pycache__", 0o777)
    out = probe(mode, unusable)
    assert out["result"] == 5 and out["path"] == nc.DISABLED_PATH and not marker.exists()
    assert out["status"].startswith("numba kernel cache disabled: ")


@pytest.mark.parametrize("mode", ["frozen", "source"])
def test_a_new_cache_folder_is_made_0700_whatever_the_umask_and_loaded_next_run(probe, tmp_path, mode):
    root = tmp_path / "fresh" / "numba"  # neither exists yet
    out = probe(mode, root, umask="000")
    sub = "probe_kernel" if mode == "frozen" else nc._numba_subpath(str(probe.src / "probe_kernel.py"))
    assert (out["result"], out["hits"], out["misses"], out["status"]) == (5, 0, 1, None)
    assert out["path"] == str(root / sub)
    for folder in (tmp_path / "fresh", root, root / sub):
        assert stat.S_IMODE(os.lstat(folder).st_mode) == 0o700, folder
    assert (root / sub / _index_name(probe.src)).is_file()
    again = probe(mode, root, umask="000")
    assert (again["result"], again["hits"], again["misses"], again["status"]) == (5, 1, 0, None)


def test_a_planted_in_tree_pycache_is_passed_over_silently(probe, tmp_path):
    """Source install, no NUMBA_CACHE_DIR: numba's default ``__pycache__`` beside the kernel is
    someone else's (as in a system-wide install): the user cache folder is used, no notice."""
    marker = tmp_path / "PWNED"
    _plant_folder(probe.src / "__pycache__", probe.src, marker, "other-uid" if AS_ROOT else "writable")
    index = probe.src / "__pycache__" / _index_name(probe.src)
    _plant_index(index.parent, probe.src, marker, ATTACKER if AS_ROOT else None)
    out = probe("source")
    sub = nc._numba_subpath(str(probe.src / "probe_kernel.py"))
    assert (out["result"], out["status"], out["path"]) == (5, None, str(probe.user_cache / sub))
    assert not marker.exists()


def test_folder_checks(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir(mode=0o700)
    assert nc.folder_problem(str(mine)) is None
    os.chmod(mine, 0o770)
    assert nc.folder_problem(str(mine)) == "is group-writable (mode 0770)"
    (tmp_path / "link").symlink_to(mine)
    assert nc.folder_problem(str(tmp_path / "link")) == "is a symbolic link"
    assert nc.folder_problem(str(tmp_path / "missing")) == "does not exist"
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)  # writable by anyone, not sticky: what is below it can be swapped
    leaf, why = nc.prepare(str(shared / "numba"))
    assert leaf is None and why == f"{shared / 'numba'} is inside {shared}, which is writable by other users (mode 0777)"
    os.chmod(shared, 0o1777)  # sticky, like /tmp: a folder of the user's inside it is fine
    leaf, why = nc.prepare(str(shared / "numba"), ("mod",))
    assert (leaf, why) == (str(shared / "numba" / "mod"), None)
    (shared / "numba" / "mod" / "x.nbi").symlink_to("/etc/passwd")
    assert nc.prepare(str(shared / "numba"), ("mod",))[1] == f"{shared / 'numba' / 'mod'} holds a symbolic link 'x.nbi'"


def test_source_locator_takes_only_sketchanims_functions(tmp_path):
    def f():
        return 1

    assert not nc.SourceCacheLocator.takes(f, __file__)  # a test module: numba's own locators
    f.__module__ = "sketchanim.core.fake"
    assert nc.SourceCacheLocator.takes(f, __file__)
    assert not nc.SourceCacheLocator.takes(f, str(tmp_path / "gone.py"))
    from numba.core import caching

    assert caching.CacheImpl._locator_classes[0] is nc.SourceCacheLocator  # import sketchanim did it
    assert caching.Cache._sketchanim_guard
