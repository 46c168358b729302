"""Build the PyInstaller bundle and run its --selftest (minutes, 1+ GB): only with
SKETCHANIM_BUILD_BUNDLE=1. CI runs packaging/build.sh as its own step instead."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(os.environ.get("SKETCHANIM_BUILD_BUNDLE") != "1",
                       reason="builds the 1 GB bundle: set SKETCHANIM_BUILD_BUNDLE=1 (CI runs packaging/build.sh)"),
]


def test_bundle_builds_and_passes_its_selftest():
    proc = subprocess.run(["bash", str(ROOT / "packaging" / "build.sh")], capture_output=True, text=True,
                          cwd=ROOT, timeout=1800)
    out = proc.stdout
    assert proc.returncode == 0, out[-4000:] + proc.stderr[-4000:]
    assert "sketchanim selftest (frozen bundle" in out
    assert "selftest ok: 5 checks passed" in out
    assert (ROOT / "dist" / "sketchanim" / "sketchanim").exists() or (ROOT / "dist" / "sketchanim" / "sketchanim.exe").exists()
