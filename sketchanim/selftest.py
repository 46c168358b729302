"""``sketchanim --selftest``: check that an installation (source or the frozen bundle) works.

Opens no window. The checks, in order (rendering last: VTK with no usable OpenGL backend kills
the process instead of raising, and the lines printed before it then still say how far it got):

``imports``
    every command module of :data:`sketchanim.cli.COMMANDS` and the window's module (in the
    bundle these are imported by name at run time, so a missing hidden import shows here);
``qt``
    a ``QApplication`` on the ``offscreen`` platform, the platform plugins found (``offscreen``
    and the desktop's own: ``xcb``, ``windows`` or ``cocoa``), the bundled icon, a painted image;
``library``
    the starter library built into a temporary database, a query (:func:`answer`, through
    ``Library.query`` as the window and ``sketchanim query`` ask) with the 2D projection of a
    known starter pose (the ``kick`` clip at its highest feet, seen from 40 degrees off its
    front), which must rank that clip first at the right frame;
``numba``
    the compiled kernels of the package that the steps above used (the matcher's
    ``_refine_kernel`` among them) and, for ``cache=True`` kernels, their cache index on disk;
``render``
    a stick figure drawn by ``pyvista.Plotter(off_screen=True)`` (EGL when there is no
    ``DISPLAY`` on Linux), whose screenshot must not be blank.

Prints one line per check (``ok`` or ``FAILED``, seconds, details) after a line of versions,
and returns 0 when every check passed, 1 otherwise.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Callable, TextIO

import numpy as np

QUERY_CLIP = "kick"
QUERY_AZIMUTH_OFFSET_DEG = 40.0
MIN_QUERY_SCORE = 0.9
RENDER_SIZE = (400, 400)
# The figure must cover at least this fraction of the screenshot's pixels and this fraction of
# its height; a blank or background-only image has neither.
MIN_FIGURE_PIXELS = 0.005
MIN_FIGURE_HEIGHT = 0.3

_NATIVE_PLATFORM = {"linux": "xcb", "win32": "windows", "darwin": "cocoa"}


class CheckFailed(Exception):
    """A check ran but its result is wrong; the message says what was expected."""


def versions() -> dict[str, str]:
    """Versions of sketchanim, Python, numpy, numba, VTK and Qt (``"missing: ..."`` when absent)."""
    from sketchanim import __version__

    out = {"sketchanim": __version__, "Python": platform.python_version(), "numpy": np.__version__}
    try:
        import numba

        out["numba"] = numba.__version__
    except Exception as exc:  # noqa: BLE001 - reported, not fatal
        out["numba"] = f"missing: {exc}"
    try:
        from vtkmodules.vtkCommonCore import vtkVersion

        out["VTK"] = vtkVersion.GetVTKVersion()
    except Exception as exc:  # noqa: BLE001
        out["VTK"] = f"missing: {exc}"
    try:
        from PyQt6.QtCore import PYQT_VERSION_STR, QT_VERSION_STR

        out["Qt"] = f"{QT_VERSION_STR} (PyQt6 {PYQT_VERSION_STR})"
    except Exception as exc:  # noqa: BLE001
        out["Qt"] = f"missing: {exc}"
    return out


# --------------------------------------------------------------------------------------- checks


def check_imports() -> str:
    import importlib

    from sketchanim.cli import COMMANDS

    for module, _ in COMMANDS.values():
        importlib.import_module(module)
    importlib.import_module("sketchanim.app.main_window")
    return f"{len(COMMANDS)} command modules and the window's module"


def check_qt() -> str:
    from importlib import resources

    from PyQt6.QtCore import QCoreApplication, QPointF
    from PyQt6.QtGui import QColor, QImage, QPainter, QPen
    from PyQt6.QtWidgets import QApplication

    app = QApplication.instance()
    if app is None:
        # The command-line option wins over QT_QPA_PLATFORM: never a window, whatever is set.
        app = QApplication([sys.argv[0] if sys.argv else "sketchanim", "-platform", "offscreen"])
    check_qt.app = app  # keep it alive for the rest of the run
    if app.platformName() != "offscreen":
        raise CheckFailed(f"Qt platform is {app.platformName()!r}, expected 'offscreen'")
    found = set()
    for d in QCoreApplication.libraryPaths():
        folder = Path(d) / "platforms"
        if folder.is_dir():
            for f in folder.iterdir():
                stem = f.name.split(".")[0]
                found.add(stem[len("libq"):] if stem.startswith("libq") else stem.lstrip("q"))
    want = {"offscreen"} | ({_NATIVE_PLATFORM[sys.platform]} if sys.platform in _NATIVE_PLATFORM else set())
    if not want <= found:
        raise CheckFailed(f"Qt platform plugins {sorted(want - found)} not found (found {sorted(found)} "
                          f"in {QCoreApplication.libraryPaths()})")
    icon = QImage()
    data = resources.files("sketchanim.assets").joinpath("icon.png").read_bytes()
    if not icon.loadFromData(data) or icon.width() < 64:
        raise CheckFailed("the bundled icon sketchanim.assets/icon.png does not load")
    img = QImage(64, 64, QImage.Format.Format_RGB32)
    img.fill(QColor("white"))
    p = QPainter(img)
    p.setPen(QPen(QColor("black"), 4))
    p.drawLine(QPointF(32, 8), QPointF(32, 56))
    p.end()
    if img.pixelColor(32, 32) != QColor("black") or img.pixelColor(8, 32) != QColor("white"):
        raise CheckFailed("QPainter did not draw on a QImage")
    return f"platform offscreen; platform plugins {', '.join(sorted(found))}; icon {icon.width()} px"


def _projected_pose(world: np.ndarray, az_deg: float, el_deg: float = 5.0) -> dict:
    """Joints ``{name: (x, y)}`` (pixels, y down) of a world pose ``[18, 3]`` (metres) seen by an
    orthographic camera, the figure 500 px tall."""
    from sketchanim.core.skeleton import CANONICAL_NAMES
    from sketchanim.core.sketchgen import Camera, figure_height

    cam = Camera(az_deg, el_deg, 500.0 / figure_height(world), (600.0, 450.0))
    xy = cam.project(world)
    return {n: (float(xy[i, 0]), float(xy[i, 1])) for i, n in enumerate(CANONICAL_NAMES)}


def answer(library, query):
    """The self-test's query: :meth:`Library.query <sketchanim.storage.library.Library.query>`
    of a :class:`~sketchanim.core.sketchquery.SketchQuery`, the window's and the command line's
    path to the engine, answered by the fast kernels (``engine="fast"``: the check is that they
    compile or load from the cache on this machine, where a query of the window or the command
    line may be answered by the numpy reference while they compile). Returns the
    :class:`~sketchanim.storage.results.QueryOutcome`."""
    return library.query(query, engine="fast")


def check_library() -> str:
    from sketchanim.core.skeleton import CANONICAL_INDEX
    from sketchanim.core.sketchquery import SketchQuery
    from sketchanim.storage.library import Library, build_starter_database

    with tempfile.TemporaryDirectory(prefix="sketchanim-selftest-") as tmp:
        t0 = time.perf_counter()
        path = build_starter_database(Path(tmp) / "starter.sqlite")
        t_build = time.perf_counter() - t0
        lib = Library(path, is_starter=True)
        try:
            clip = next((c for c in lib.clips() if c.name == QUERY_CLIP), None)
            if clip is None:
                raise CheckFailed(f"the starter library has no clip {QUERY_CLIP!r} "
                                  f"(has {[c.name for c in lib.clips()]})")
            world = lib.clip_positions(clip.id)
            feet = world[:, CANONICAL_INDEX["l_foot"], 1] + world[:, CANONICAL_INDEX["r_foot"], 1]
            frame = int(np.argmax(feet))
            side = world[frame, CANONICAL_INDEX["l_hip"]] - world[frame, CANONICAL_INDEX["r_hip"]]
            yaw = float(np.degrees(np.arctan2(-side[2], side[0])))  # the body's facing, about +Y
            pose = _projected_pose(world[frame], yaw + QUERY_AZIMUTH_OFFSET_DEG)
            query = SketchQuery.of_pose(pose, top_k=5)
            out = answer(lib, query)
            again = answer(lib, query)  # warm: the time the window sees
            if not out.results:
                raise CheckFailed("the query returned no result")
            best = out.results[0]
            ranked = ", ".join(f"{r.name} {r.score:.3f}" for r in out.results[:3])
            if best.name != QUERY_CLIP:
                raise CheckFailed(f"{QUERY_CLIP!r} frame {frame} ranked {best.name!r} first ({ranked})")
            if abs(best.frame - frame) > 0.25 * clip.fps or best.score < MIN_QUERY_SCORE:
                raise CheckFailed(f"{QUERY_CLIP!r} found at frame {best.frame} (drawn {frame}), "
                                  f"score {best.score:.3f} (want >= {MIN_QUERY_SCORE})")
            if [r.clip_id for r in again.results] != [r.clip_id for r in out.results]:
                raise CheckFailed("the same query ranked differently the second time")
            return (f"{lib.n_clips} starter clips, {lib.n_snapshots} snapshots built in {t_build:.1f} s; "
                    f"{QUERY_CLIP!r} frame {frame} ranked first at frame {best.frame} ({ranked}); "
                    f"query {out.elapsed_ms:.0f} ms, again {again.elapsed_ms:.1f} ms")
        finally:
            lib.close()


def compiled_kernels() -> list[tuple[str, object]]:
    """``(qualified name, dispatcher)`` of every numba kernel of the loaded sketchanim modules
    that has at least one compiled signature."""
    from numba.core.dispatcher import Dispatcher

    seen, out = set(), []
    for name, module in list(sys.modules.items()):
        if not (name == "sketchanim" or name.startswith("sketchanim.")) or module is None:
            continue
        for attr, value in list(vars(module).items()):
            if isinstance(value, Dispatcher) and id(value) not in seen and value.signatures:
                seen.add(id(value))
                out.append((f"{name}.{attr}", value))
    return sorted(out, key=lambda kv: kv[0])


def check_numba() -> str:
    from numba.core.caching import FunctionCache

    from sketchanim.numba_cache import DISABLED_PATH, cache_status

    kernels = compiled_kernels()
    names = [n for n, _ in kernels]
    if "sketchanim.core.match.kernels._refine_kernel" not in names:
        raise CheckFailed(f"the matcher's kernel was not compiled (compiled: {names})")
    hits = misses = 0
    folders, unsaved = set(), []
    for name, d in kernels:
        hits += sum(d.stats.cache_hits.values())
        misses += sum(d.stats.cache_misses.values())
        cache = getattr(d, "_cache", None)
        if isinstance(cache, FunctionCache):
            path = getattr(cache, "_cache_path", "?")
            if path == DISABLED_PATH:  # compiled in memory: no safe cache folder (cache_status says why)
                continue
            folders.add(path)
            # numba internals: where the kernel's cache index is (skipped if numba renames them)
            index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
            if index is not None and not os.path.isfile(index):
                unsaved.append(name)
    if unsaved:
        raise CheckFailed(f"cache=True kernels without a cache index on disk: {unsaved} (in {sorted(folders)})")
    where = ", ".join(sorted(folders)) if folders else "none (no cache=True kernel cached)"
    status = cache_status()
    return (f"{len(kernels)} kernels compiled: {hits} signatures loaded from the cache, "
            f"{misses} compiled now; cache in {where}" + (f"; {status}" if status else ""))


def _use_egl_without_display() -> None:
    """With no X or Wayland display on Linux, make VTK render with EGL (it would otherwise try
    an X connection first). Never set to an empty string: VTK would then find no window class."""
    if (sys.platform.startswith("linux") and not os.environ.get("DISPLAY")
            and not os.environ.get("VTK_DEFAULT_OPENGL_WINDOW")):
        os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"


def check_render() -> str:
    _use_egl_without_display()
    import pyvista as pv

    from sketchanim.core.skeleton import CANONICAL_PARENTS
    from sketchanim.storage.starter import starter_clip

    clip = starter_clip("wave")
    pts = np.asarray(clip.positions[len(clip.positions) // 2], dtype=np.float64)  # [18, 3] metres
    bones = [(int(p), j) for j, p in enumerate(CANONICAL_PARENTS) if p >= 0]
    lines = np.array([[2, a, b] for a, b in bones], dtype=np.int64).ravel()
    figure = pv.PolyData(pts, lines=lines)
    pl = pv.Plotter(off_screen=True, window_size=RENDER_SIZE)
    try:
        pl.set_background("white")
        pl.add_mesh(figure.tube(radius=0.03), color="black")
        pl.add_mesh(pv.Sphere(radius=0.11, center=pts[5]), color="black")  # head
        pl.view_xy()  # looking at the character's front (it faces +Z)
        pl.reset_camera()
        img = np.asarray(pl.screenshot(return_img=True))
        window = pl.render_window.GetClassName()
    finally:
        pl.close()
    if img.ndim != 3 or img.shape[:2] != (RENDER_SIZE[1], RENDER_SIZE[0]):
        raise CheckFailed(f"screenshot has shape {img.shape}, expected {RENDER_SIZE[1]}x{RENDER_SIZE[0]} pixels")
    dark = img[..., :3].astype(np.int32).sum(axis=-1) < 3 * 128
    frac = float(dark.mean())
    rows = np.flatnonzero(dark.any(axis=1))
    height = (rows[-1] - rows[0] + 1) / img.shape[0] if len(rows) else 0.0
    if frac < MIN_FIGURE_PIXELS or height < MIN_FIGURE_HEIGHT:
        raise CheckFailed(f"the rendered image is blank ({100 * frac:.2f} % figure pixels, figure "
                          f"{100 * height:.0f} % of the height) with {window}")
    return (f"{img.shape[1]}x{img.shape[0]} off screen with {window}: {100 * frac:.1f} % figure pixels, "
            f"{100 * height:.0f} % of the height")


CHECKS: tuple[tuple[str, Callable[[], str]], ...] = (
    ("imports", check_imports),
    ("qt", check_qt),
    ("library", check_library),
    ("numba", check_numba),
    ("render", check_render),
)


def run(out: TextIO | None = None) -> int:
    """Run every check, print the report to ``out`` (default stdout); 0 when all passed, else 1."""
    out = sys.stdout if out is None else out

    def say(line: str) -> None:
        print(line, file=out, flush=True)

    t_all = time.perf_counter()
    say(f"sketchanim selftest ({'frozen bundle ' + os.path.dirname(sys.executable) if getattr(sys, 'frozen', False) else 'source install'}, "
        f"{platform.system()} {platform.machine()})")
    say("versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()))
    failed = []
    for name, fn in CHECKS:
        t0 = time.perf_counter()
        try:
            detail, ok = fn(), True
        except CheckFailed as exc:
            detail, ok = str(exc), False
        except Exception as exc:  # noqa: BLE001 - an unexpected error is a failed check, reported
            detail, ok = f"{type(exc).__name__}: {exc}\n" + "".join(traceback.format_exc()), False
        dt = time.perf_counter() - t0
        if not ok:
            failed.append(name)
        say(f"{'ok' if ok else 'FAILED':6} {name:8} {dt:6.2f} s  {detail}")
    total = time.perf_counter() - t_all
    if failed:
        say(f"selftest FAILED: {', '.join(failed)} ({len(failed)} of {len(CHECKS)} checks, {total:.1f} s)")
        return 1
    say(f"selftest ok: {len(CHECKS)} checks passed in {total:.1f} s")
    return 0


def main() -> int:
    return run()
