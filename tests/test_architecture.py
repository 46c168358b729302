"""Import direction app -> storage -> core, enforced by import-linter's contracts in pyproject.

The three folders sit at the top of the repository and are mapped into ``sketchanim`` by
setuptools ``package-dir``; import-linter walks a package's directory, so the test lays the
tree out as it is installed (a copy in a temporary folder) and lints that.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LAYOUT = {"sketchanim": "sketchanim", "sketchanim/core": "core", "sketchanim/storage": "storage", "sketchanim/app": "app"}


def _installed_layout(tmp_path: Path) -> Path:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for dest, src in LAYOUT.items():
        shutil.copytree(REPO / src, tmp_path / dest, ignore=ignore, dirs_exist_ok=True)
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def test_import_contracts_hold(tmp_path):
    root = _installed_layout(tmp_path)
    exe = Path(sys.executable).with_name("lint-imports")
    env = dict(os.environ, PYTHONPATH=str(root))
    proc = subprocess.run([str(exe), "--no-cache"], cwd=root, capture_output=True, text=True, env=env)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "0 broken" in out, out


def test_contracts_catch_a_wrong_import(tmp_path):
    """The check is live: a core module importing storage breaks the layers contract."""
    root = _installed_layout(tmp_path)
    (root / "sketchanim" / "core" / "_bad.py").write_text("from sketchanim.storage import __name__ as _\n")
    exe = Path(sys.executable).with_name("lint-imports")
    env = dict(os.environ, PYTHONPATH=str(root))
    proc = subprocess.run([str(exe), "--no-cache"], cwd=root, capture_output=True, text=True, env=env)
    assert proc.returncode != 0
    assert "sketchanim.core._bad" in proc.stdout


def test_packages_install_under_one_name():
    import sketchanim.app
    import sketchanim.core
    import sketchanim.storage

    assert Path(sketchanim.core.__file__).parent == REPO / "core"
    assert Path(sketchanim.storage.__file__).parent == REPO / "storage"
    assert Path(sketchanim.app.__file__).parent == REPO / "app"


def test_every_package_folder_is_listed_for_installation():
    """A wheel holds only the packages pyproject lists: every folder with an __init__.py must be there."""
    import tomllib

    conf = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(conf["packages"])
    dirs = {name: Path(folder) for name, folder in conf["package-dir"].items()}
    found = set()
    for name, folder in dirs.items():
        for init in (REPO / folder).rglob("__init__.py"):
            if "__pycache__" in init.parts:
                continue
            rel = init.parent.relative_to(REPO / folder).parts
            found.add(".".join((name,) + rel))
    assert found - listed == set(), f"packages missing from pyproject [tool.setuptools] packages: {sorted(found - listed)}"
