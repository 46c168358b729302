# PyInstaller pre-safe-import hook for the `sketchanim` package (used by pyinstaller.spec).
# setuptools installs the repository's top-level folders core/, storage/, app/ and assets/ as
# sketchanim.core, .storage, .app and .assets (package-dir); PyInstaller's analysis only looks
# inside sketchanim/. Adding the repository root to the package's search path lets it find
# them there under the same names.
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def pre_safe_import_module(api):
    api.append_package_path(str(ROOT))
