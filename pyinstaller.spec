# -*- mode: python ; coding: utf-8 -*-
# PyInstaller build of the sketchanim application, a one-folder bundle for the platform it runs
# on: `pyinstaller --noconfirm --clean pyinstaller.spec` (or packaging/build.sh, which also runs
# `dist/sketchanim/sketchanim --selftest`). Output: dist/sketchanim/ (work files in build/).
#
# - entry point: the `sketchanim` command line (sketchanim/__main__.py), a console program; with
#   no arguments it opens the window;
# - no --strip / strip=True: it breaks numpy's OpenBLAS (shared/ENVIRONMENT.md);
# - the bundle carries no libGL/libEGL/Mesa: the target machine needs the system GL packages;
# - Python must be built with --enable-shared (PyInstaller needs libpython3.x.so).
import sys
from pathlib import Path

from PyInstaller.utils.hooks import copy_metadata

ROOT = Path(SPECPATH)

# Where each package's files are (pyproject.toml's package-dir): the folders core/, storage/,
# app/ and assets/ become sketchanim.core, ... (packaging/hooks/pre_safe_import_module tells the
# analysis the same).
PACKAGE_DIRS = {"sketchanim": "sketchanim", "sketchanim.core": "core", "sketchanim.storage": "storage",
                "sketchanim.app": "app", "sketchanim.assets": "assets"}


def package_modules():
    """Every module of the package, by walking the folders (pkgutil would only see sketchanim/)."""
    names = []
    for package, folder in PACKAGE_DIRS.items():
        base = ROOT / folder
        for f in sorted(base.rglob("*.py")):
            rel = f.relative_to(base).with_suffix("")
            if "__pycache__" in rel.parts:
                continue
            parts = [package, *rel.parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            names.append(".".join(parts))
    return sorted(set(names))


# Every module of the package: the command modules (and through them the window) are imported
# by name with importlib in sketchanim/cli.py, which PyInstaller's analysis cannot follow;
# sketchanim.numba_cache is named by the runtime hook in NUMBA_CACHE_LOCATOR_CLASSES.
hiddenimports = package_modules()
# The VTK modules pyvista needs at run time but imports through factories or lazily: OpenGL
# rendering (render-window classes, including vtkEGLRenderWindow, register on import), text,
# interaction styles; the contrib hooks add each module's own dependencies.
hiddenimports += [
    "vtkmodules.vtkRenderingOpenGL2",
    "vtkmodules.vtkRenderingFreeType",
    "vtkmodules.vtkRenderingUI",
    "vtkmodules.vtkRenderingVolumeOpenGL2",
    "vtkmodules.vtkRenderingContextOpenGL2",
    "vtkmodules.vtkInteractionStyle",
    "vtkmodules.vtkInteractionWidgets",
    "vtkmodules.vtkRenderingAnnotation",
]

# The starter library and the icon (read through importlib.resources from sketchanim.assets).
# Listed by hand: the package lives in assets/ (setuptools package-dir), and collect_data_files
# would place its files relative to that folder instead of under sketchanim/assets/.
datas = [(str(p), "sketchanim/assets/starter") for p in sorted((ROOT / "assets" / "starter").glob("*.json"))]
datas += [(str(ROOT / "assets" / name), "sketchanim/assets") for name in ("icon.png", "icon.ico")]
# The forensic report's HTML template (sketchanim/report/html.py reads it beside the module).
datas += [(str(p), "sketchanim/report/templates")
          for p in sorted((ROOT / "sketchanim" / "report" / "templates").glob("*.j2"))]
# The distribution's metadata: sketchanim.__version__ reads it.
datas += copy_metadata("sketchanim")

if sys.platform == "win32":
    icon = str(ROOT / "assets" / "icon.ico")
elif sys.platform == "darwin":
    icon = str(ROOT / "assets" / "icon.png")  # converted to .icns by PyInstaller (needs Pillow)
else:
    icon = None  # Linux executables carry no icon; the window sets it from sketchanim.assets

a = Analysis(
    [str(ROOT / "sketchanim" / "__main__.py")],
    pathex=[str(ROOT)],
    datas=datas,
    hiddenimports=hiddenimports,
    hookspath=[str(ROOT / "packaging" / "hooks")],
    runtime_hooks=[str(ROOT / "packaging" / "rthook_numba_cache.py")],
    # Not used by the application (tkinter and IPython come in through optional imports); matplotlib
    # stays: pyvista.plotting imports it for its colour tables.
    excludes=["tkinter", "IPython", "pytest", "hypothesis", "bvhio"],
    noarchive=False,
)
pyz = PYZ(a.pure)
exe = EXE(
    pyz,
    a.scripts,
    [],
    exclude_binaries=True,
    name="sketchanim",
    console=True,
    strip=False,
    upx=False,
    icon=icon,
)
coll = COLLECT(exe, a.binaries, a.datas, strip=False, upx=False, name="sketchanim")
