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


# Short CMU takes of different kinds (run, walk, backflip, dance...): fast to import.
MOCAP_SUBSET = [
    "cmu-asfamc/09/09_06.amc",
    "cmu-asfamc/02/02_01.amc",
    "cmu-asfamc/renamed-unknown-subject/gsimchoni/backflip.amc",
    "cmu-asfamc/05/05_03.amc",
    "cmu-asfamc/16/16_15.amc",
    "cmu-asfamc/07/07_05.amc",
    "cmu-asfamc/renamed-unknown-subject/gsimchoni/charleston1.amc",
    "cmu-asfamc/05/05_16.amc",
]


@pytest.fixture(scope="session")
def mocap_db(tmp_path_factory, mocap):
    """A library of :data:`MOCAP_SUBSET` imported once per session (shared by the window and
    timeline tests)."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths
    from sketchanim.storage.library import Library

    path = tmp_path_factory.mktemp("library") / "library.sqlite"
    with Database.open(path) as db:
        report = import_paths(db, [str(mocap / f) for f in MOCAP_SUBSET], jobs=1)
        assert [o.status for o in report.outcomes] == ["imported"] * len(MOCAP_SUBSET), \
            [o.reason for o in report.failed]
    # Compile the matching kernels here, once: on a fresh numba cache that takes about 45 s,
    # which would otherwise land inside whichever window test queries first (and its timeouts
    # are about the window, not the compiler).
    lib = Library(path)
    try:
        lib.warm_up()
    finally:
        lib.close()
    return path


@pytest.fixture(scope="session")
def mocap_subset() -> list[str]:
    """:data:`MOCAP_SUBSET`, the files behind ``mocap_db`` (relative to the mocap folder)."""
    return list(MOCAP_SUBSET)


@pytest.fixture
def data_dir(tmp_path, monkeypatch):
    """A private data folder and user database path, so no test touches the real ones."""
    d = tmp_path / "data"
    monkeypatch.setenv("SKETCHANIM_DATA_DIR", str(d))
    monkeypatch.setenv("SKETCHANIM_DB", str(tmp_path / "user" / "library.sqlite"))
    return d
