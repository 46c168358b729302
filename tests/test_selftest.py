"""``sketchanim --selftest`` (source install) and the frozen app's numba cache locator."""

from __future__ import annotations

import hashlib
import importlib
import io
import os
import stat
import subprocess
import sys
import textwrap

from sketchanim import selftest
from sketchanim.numba_cache import BundleCacheLocator, cache_roots, executable_stamp

CHECK_NAMES = [name for name, _ in selftest.CHECKS]


def test_selftest_command_reports_every_check_ok(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "VTK_DEFAULT_OPENGL_WINDOW")}
    env["QT_QPA_PLATFORM"] = "xcb"  # the selftest must pick offscreen itself, whatever is set
    env["TMPDIR"] = str(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "sketchanim", "--selftest"], capture_output=True, text=True,
                          env=env, timeout=600)
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert lines[0].startswith("sketchanim selftest (source install")
    assert lines[1].startswith("versions: sketchanim ")
    for name in ("Python", "numpy", "numba", "VTK", "Qt"):
        assert f", {name} " in lines[1] and "missing" not in lines[1]
    checks = lines[2:-1]
    assert [c.split()[1] for c in checks] == CHECK_NAMES == ["imports", "qt", "library", "numba", "render"]
    assert all(c.split()[0] == "ok" and c.split()[3] == "s" for c in checks), checks
    detail = dict(zip(CHECK_NAMES, checks))
    assert "platform offscreen" in detail["qt"] and "offscreen" in detail["qt"].split("platform plugins")[1]
    assert "'kick' frame" in detail["library"] and "ranked first" in detail["library"]
    assert "vtkEGLRenderWindow" in detail["render"]  # no DISPLAY: EGL, as the selftest chose
    assert lines[-1].startswith(f"selftest ok: {len(CHECK_NAMES)} checks passed")
    assert not list(tmp_path.glob("sketchanim-selftest-*"))  # its temporary database is removed


def test_a_failed_check_is_reported_and_exits_1(monkeypatch):
    def broken():
        raise selftest.CheckFailed("the rendered image is blank")

    def crashing():
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(selftest, "CHECKS", (("render", broken), ("imports", crashing), ("qt", lambda: "fine")))
    out = io.StringIO()
    assert selftest.run(out) == 1
    lines = out.getvalue().splitlines()
    assert lines[2].split()[:2] == ["FAILED", "render"] and lines[2].endswith("the rendered image is blank")
    assert lines[3].split()[:2] == ["FAILED", "imports"] and "ZeroDivisionError: boom" in lines[3]
    assert any(line.split()[:2] == ["ok", "qt"] for line in lines)
    assert lines[-1].startswith("selftest FAILED: render, imports (2 of 3 checks")


def test_cli_flag_runs_the_selftest(monkeypatch):
    from sketchanim import cli

    monkeypatch.setattr(selftest, "main", lambda: 7)
    assert cli.main(["--selftest"]) == 7


# ----------------------------------------------------------------------------- numba cache locator


def _func():
    return 1


def test_locator_uses_numba_cache_dir_per_module_whatever_the_cwd(tmp_path, monkeypatch):
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "cache"))
    loc = BundleCacheLocator.from_function(_func, "tests/test_selftest.py")
    assert loc.get_cache_path() == str(tmp_path / "cache" / __name__)
    assert os.path.isdir(loc.get_cache_path())
    monkeypatch.chdir(tmp_path)
    assert BundleCacheLocator.from_function(_func, "tests/test_selftest.py").get_cache_path() == loc.get_cache_path()
    assert loc.get_disambiguator() == str(_func.__code__.co_firstlineno)
    with open(sys.executable, "rb") as f:
        assert loc.get_source_stamp() == executable_stamp() == hashlib.sha256(f.read()).hexdigest()


def test_locator_falls_back_to_the_user_cache_folder_never_the_temporary_one(tmp_path, monkeypatch):
    from numba.core import config

    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    monkeypatch.setattr(config, "CACHE_DIR", str(blocker / "numba"))  # cannot be created
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    roots = cache_roots()
    assert roots == [str(blocker / "numba"), str(tmp_path / "xdg" / "sketchanim" / "numba")]
    loc = BundleCacheLocator.from_function(_func, "x.py")
    assert loc.get_cache_path() == os.path.join(roots[1], __name__)
    assert stat.S_IMODE(os.lstat(roots[1]).st_mode) == 0o700
    assert not list((tmp_path / "tmp").iterdir())


def test_kernel_cached_through_the_locator_class_setting(tmp_path, monkeypatch):
    """What the frozen app does: NUMBA_CACHE_LOCATOR_CLASSES names the locator; the kernel's
    cache index lands in NUMBA_CACHE_DIR/<module>, and a new dispatcher loads it."""
    from numba.core import config

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(config, "CACHE_LOCATOR_CLASSES", "sketchanim.numba_cache.BundleCacheLocator")
    src = tmp_path / "src"
    src.mkdir()
    (src / "_selftest_kernel.py").write_text(textwrap.dedent("""
        from numba import njit

        @njit(cache=True)
        def add(a, b):
            return a + b
    """))
    monkeypatch.syspath_prepend(str(src))
    mod = importlib.import_module("_selftest_kernel")
    try:
        assert mod.add(2, 3) == 5
        folder = tmp_path / "cache" / "_selftest_kernel"
        assert sorted(p.suffix for p in folder.iterdir()) == [".nbc", ".nbi"]
        assert sum(mod.add.stats.cache_misses.values()) == 1
        mod = importlib.reload(mod)
        assert mod.add(2, 3) == 5 and sum(mod.add.stats.cache_hits.values()) == 1
    finally:
        sys.modules.pop("_selftest_kernel", None)
