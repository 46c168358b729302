"""Where sketchanim keeps its files: one place for the user's data folder and what lives in it.

``$SKETCHANIM_DATA_DIR`` moves everything (tests and portable installs use it); otherwise the
platform's user data folder (platformdirs: ``~/.local/share/sketchanim`` on Linux,
``~/Library/Application Support/sketchanim`` on macOS, ``%LOCALAPPDATA%\\sketchanim`` on Windows).
"""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs

APP_NAME = "sketchanim"


def data_dir() -> Path:
    """The user's data folder: ``$SKETCHANIM_DATA_DIR`` or ``platformdirs.user_data_dir``."""
    env = os.environ.get("SKETCHANIM_DATA_DIR")
    if env:
        return Path(env)
    return Path(platformdirs.user_data_dir(APP_NAME))
