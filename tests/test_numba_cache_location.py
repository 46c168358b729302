"""A source (editable or checkout) install caches its numba kernels in the user cache folder,
never in the source tree: a query and a motion-file read in a fresh process with a fresh user
cache leave no ``*.nbi`` / ``*.nbc`` file new or changed under the package's folders."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import sketchanim.core
import sketchanim.storage

import sketchanim

SCRIPT = r"""
import json, sys
from sketchanim.storage.library import Library, build_starter_database
from sketchanim.storage.loader import load_clip
from sketchanim import numba_cache
lib = Library(build_starter_database(sys.argv[1]), is_starter=True)
seconds = lib.warm_up()  # a query on the fast path: the matching kernels (sketchanim.core)
load_clip(sys.argv[2])  # a BVH read: the scan kernels (sketchanim.storage)
print(json.dumps({"clips": lib.n_clips, "seconds": seconds, "status": numba_cache.cache_status()}))
"""


def _package_folders() -> list[Path]:
    """The folders the package's modules (and so numba's default ``__pycache__``) live in."""
    roots = {Path(sketchanim.__file__).parent, *map(Path, sketchanim.core.__path__),
             *map(Path, sketchanim.storage.__path__)}
    return sorted(roots)


def _kernel_files(folders) -> dict[str, int]:
    found = {}
    for folder in folders:
        for pattern in ("*.nbi", "*.nbc"):
            for p in folder.rglob(pattern):
                found[str(p)] = p.stat().st_mtime_ns
    return found


def test_a_fresh_process_caches_kernels_in_the_user_cache_not_the_source_tree(tmp_path, mocap):
    folders = _package_folders()
    assert any(f.name == "core" for f in folders) and any(f.name == "storage" for f in folders)
    before = _kernel_files(folders)
    xdg = tmp_path / "xdg"
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_CACHE_LOCATOR_CLASSES")}
    env.update(XDG_CACHE_HOME=str(xdg), SKETCHANIM_DATA_DIR=str(tmp_path / "data"))
    bvh = sorted(mocap.rglob("*.bvh"))[0]
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path / "starter.sqlite"), str(bvh)],
                          capture_output=True, text=True, env=env, timeout=900, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["clips"] > 0 and out["status"] is None  # cached on disk, nothing refused
    after = _kernel_files(folders)
    assert after == before, sorted(set(after.items()) - set(before.items()))
    # the kernels went to the user cache folder, one sub-folder per source folder (core, storage)
    cache = xdg / "sketchanim" / "numba"
    index = sorted(p.parent.name.rsplit("_", 1)[0] for p in cache.rglob("*.nbi"))
    assert {"core", "storage"} <= set(index), index
    assert all(p.stat().st_mode & 0o077 == 0 for p in [cache, *cache.iterdir()])
