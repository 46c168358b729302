"""Qt test set-up for the application's widgets.

Widgets here run on Qt's ``offscreen`` platform unless the environment says otherwise: when
``QT_QPA_PLATFORM`` is unset and no X display is there (pytest-xvfb sets ``DISPLAY`` during
``pytest_configure``, hence ``trylast``), ``offscreen`` is chosen before any QApplication exists.
Under an X display (Xvfb) Qt's default ``xcb`` is kept, which the pyvistaqt widgets need.
"""

from __future__ import annotations

import os

import pytest


def _choose_platform() -> None:
    if not os.environ.get("QT_QPA_PLATFORM") and not os.environ.get("DISPLAY"):
        os.environ["QT_QPA_PLATFORM"] = "offscreen"


@pytest.hookimpl(trylast=True)
def pytest_configure(config) -> None:
    _choose_platform()
