"""Where the shared motion capture is: ``$SKETCHANIM_TEST_DATA`` or ``../shared/mocap``.

A plain module (not conftest) so test modules can import it: several conftest.py files share
the module name ``conftest``, so ``from conftest import ...`` gets whichever was loaded last.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def mocap_root() -> Path:
    return Path(os.environ.get("SKETCHANIM_TEST_DATA", REPO.parent / "shared" / "mocap")).resolve()
