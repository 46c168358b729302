"""The Khronos glTF validator (``tests/gltf_validate.js``, npm ``gltf-validator``) for the
``.glb`` tests.

It is optional: without Node.js or the npm package the calling test is skipped with the
reason, and fails instead when ``SKETCHANIM_REQUIRE_GLTF_VALIDATOR`` is set (CI sets it where
it installs the package). A plain module (not conftest) so test modules can import it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Iterable
from pathlib import Path

import pytest

VALIDATE_JS = Path(__file__).resolve().parents[1] / "tests" / "gltf_validate.js"


def _skip_or_fail(msg: str) -> None:
    if os.environ.get("SKETCHANIM_REQUIRE_GLTF_VALIDATOR"):
        pytest.fail(msg)
    pytest.skip(msg)


def khronos_validate(paths: Iterable[Path]) -> list[dict]:
    """The validator's report (its own JSON object) of every file of ``paths``, in order;
    asserts the validator ran (exit 0)."""
    node = shutil.which("node")
    if node is None:
        _skip_or_fail("node is not installed: the Khronos glTF validator (npm gltf-validator) needs Node.js")
    proc = subprocess.run([node, str(VALIDATE_JS), *map(str, paths)], capture_output=True, text=True, timeout=120,
                          check=False)
    if proc.returncode == 3:
        _skip_or_fail("gltf-validator npm package missing: " + proc.stderr.strip())
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)
