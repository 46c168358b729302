"""The report is a layer of its own (app -> report -> storage -> core) and knows no Qt: the
import-linter contracts in pyproject catch storage importing the report and the report
importing Qt (a module planted in a copy of the installed layout)."""

import os
import subprocess
import sys
from pathlib import Path

from test_architecture import _installed_layout


def _lint(root: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("lint-imports")
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([str(exe), "--no-cache"], cwd=root, capture_output=True, text=True, env=env, timeout=600)


def test_storage_importing_the_report_breaks_the_layers(tmp_path):
    root = _installed_layout(tmp_path)
    (root / "sketchanim" / "storage" / "_bad.py").write_text("from sketchanim.report import build_report\n")
    proc = _lint(root)
    assert proc.returncode != 0
    assert "Layers: app -> report -> storage -> core BROKEN" in proc.stdout
    assert "sketchanim.storage._bad -> sketchanim.report" in proc.stdout


def test_the_report_importing_qt_breaks_its_contract(tmp_path):
    root = _installed_layout(tmp_path)
    (root / "sketchanim" / "report" / "_bad.py").write_text("from PyQt6 import QtCore\n")
    proc = _lint(root)
    assert proc.returncode != 0 and "report knows no Qt BROKEN" in proc.stdout
    assert "sketchanim.report._bad -> PyQt6" in proc.stdout


def test_the_report_is_not_in_storage_any_more():
    import importlib.util

    import sketchanim.report

    assert Path(sketchanim.report.__file__).parent == Path(__file__).resolve().parents[1] / "sketchanim" / "report"
    for old in ("report", "report_html", "report_browser"):
        assert importlib.util.find_spec(f"sketchanim.storage.{old}") is None
