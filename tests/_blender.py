"""Blender for the export tests: the ``blender`` fixture and a run of
``tests/blender_glb_armatures.py`` on a ``.glb``.

Blender is optional: a test that asks for the fixture is skipped with the reason when
``blender`` is not on PATH, and fails instead with ``SKETCHANIM_REQUIRE_BLENDER=1`` (set by
CI, which installs Debian's ``blender``). A plain module (not conftest) so test modules can
import it; a module using the fixture imports it by name (``from _blender import blender``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Iterable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
GLB_ARMATURES = REPO / "tests" / "blender_glb_armatures.py"


@pytest.fixture(scope="module")
def blender() -> str:
    """The ``blender`` executable (checked before the module's data are built)."""
    exe = shutil.which("blender")
    if exe is None:
        msg = "blender is not installed (Debian: apt-get install --no-install-recommends blender)"
        if os.environ.get("SKETCHANIM_REQUIRE_BLENDER") == "1":
            pytest.fail(msg + ", and SKETCHANIM_REQUIRE_BLENDER=1 says it must be")
        pytest.skip(msg)
    return exe


def glb_armatures(blender: str, glb: Path, out: Path, fps: float, frames: Iterable[int]) -> dict:
    """The JSON :data:`GLB_ARMATURES` writes to ``out`` for ``glb`` read by Blender's glTF
    importer (``blender -b``), the scene at ``fps`` (a whole number) and the posed bones at
    Blender ``frames``; asserts that Blender exited 0 and wrote it (its output's tail otherwise)."""
    proc = subprocess.run(
        [blender, "-b", "--factory-startup", "-noaudio", "--python-exit-code", "1", "--python", str(GLB_ARMATURES),
         "--", str(glb), str(out), f"{fps:.0f}", *map(str, frames)],
        capture_output=True, text=True, timeout=180, check=False)
    assert proc.returncode == 0 and out.is_file(), proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(out.read_text())
