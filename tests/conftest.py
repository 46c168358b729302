"""Shared fixtures. Real motion capture comes from SKETCHANIM_TEST_DATA (default ../shared/mocap)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SYNTHETIC = REPO / "tests" / "data" / "synthetic"
SCREENSHOTS = REPO / "tests" / "screenshots"


from _testdata import mocap_root  # noqa: E402  (tests/ is on sys.path: this file's folder)


@pytest.fixture(scope="session", autouse=True)
def _private_data_dir(tmp_path_factory):
    """Without ``SKETCHANIM_DATA_DIR``, a per-session temporary data folder: no test writes a
    signing key (or anything else) into the real user folder."""
    import os

    if os.environ.get("SKETCHANIM_DATA_DIR"):
        yield
        return
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SKETCHANIM_DATA_DIR", str(tmp_path_factory.mktemp("sketchanim-data")))
        yield


@pytest.fixture(scope="module")
def starter_db(tmp_path_factory) -> Path:
    """A database of the bundled starter library, built for the module that asks for it."""
    from sketchanim.storage.library import build_starter_database

    return build_starter_database(tmp_path_factory.mktemp("starter") / "starter.sqlite")


@pytest.fixture(scope="module")
def starter_lib(starter_db):
    """:func:`starter_db` opened read-only as a :class:`~sketchanim.storage.library.Library`."""
    from sketchanim.storage.library import Library

    lib = Library(starter_db, read_only=True)
    yield lib
    lib.close()


@pytest.fixture(scope="session")
def mocap() -> Path:
    """The shared motion-capture folder; tests needing it skip with the reason when absent."""
    root = mocap_root()
    if not (root / "MANIFEST.tsv").is_file():
        pytest.skip(f"motion-capture test data not found at {root} (set SKETCHANIM_TEST_DATA)")
    return root


@pytest.fixture(scope="session")
def screenshots() -> Path:
    """Folder where UI and render tests save images for review."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS


@pytest.fixture(scope="session")
def cmu_zip(mocap) -> bytes:
    """A zip laid out like CMU's ``allasfamc.zip``, of a few shared mocap files (``_range_server``)."""
    from _range_server import build_cmu_zip

    return build_cmu_zip(mocap)


@pytest.fixture
def server(cmu_zip):
    """A 127.0.0.1 HTTP server with Range support (``_range_server.RangeServer``) serving
    ``cmu_zip`` as ``allasfamc.zip``."""
    from _range_server import RangeServer

    srv = RangeServer({"allasfamc.zip": cmu_zip})
    yield srv
    srv.close()
