"""BVH read throughput on the largest files of the shared motion-capture folder.

Prints MB/s (file bytes per second, best of ``--repeat`` runs) for each of the largest
``--count`` BVH files, three ways:

- ``text``: decoding, the hierarchy and the MOTION block parsed into a float array [F, C];
- ``read``: the whole :func:`read_bvh`, adding Euler -> quaternion conversion and the Motion;
- ``write``: :func:`format_bvh` of the document with its own channels (quaternion -> Euler and
  ``%.6f`` text), for comparison.

With ``--against REV`` the ``text`` stage is also timed with ``storage/bvh.py`` as it was at git
revision REV (loaded beside the current one), the two interleaved (new, old, new, old, ...) on
each file: medians of wall and process CPU time, and the ratio. Use it to check that a change
to the reader costs no parse speed on a busy machine.

Usage: ``python bench/bvh_parse.py [--root DIR] [--count 5] [--repeat 5] [--against REV]``
(default root: $SKETCHANIM_TEST_DATA or ../shared/mocap next to the repository).
"""

from __future__ import annotations

import argparse
import atexit
import importlib.util
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sketchanim.storage import bvh


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _text_only(path: Path, mod=bvh) -> None:
    # The reader's own stages up to the value array, without the rotations (private API on
    # purpose: this is what the figure measures).
    text = path.read_bytes().decode("utf-8-sig")
    warns: list[str] = []
    header = mod._parse_header(text, str(path), warns)
    mod._parse_motion_block(text, header, str(path), warns)


def load_revision(rev: str, relpath: str):
    """The module at ``relpath`` (e.g. ``storage/bvh.py``) as it was at git revision ``rev``,
    imported beside the current one as ``sketchanim.storage._at_<rev>_<name>`` (so that its
    relative imports resolve to the current package)."""
    repo = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "-C", str(repo), "show", f"{rev}:{relpath}"], capture_output=True, text=True,
                         check=True).stdout
    safe = re.sub(r"\W", "_", rev)
    name = f"sketchanim.storage._at_{safe}_{Path(relpath).stem}"
    folder = Path(tempfile.mkdtemp(prefix="sketchanim-rev-"))
    atexit.register(shutil.rmtree, folder, True)  # the copy and its numba cache
    f = folder / f"{name.rsplit('.', 1)[1]}.py"
    f.write_text(src)
    spec = importlib.util.spec_from_file_location(name, f)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def interleaved(fns: dict, repeat: int) -> dict:
    """``{name: (median wall s, median process CPU s)}`` of each function, run in turn ``repeat``
    times (A, B, A, B, ...) so that a change in the machine's load hits all of them alike."""
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in fns}


def interleaved_files(files, new, old, repeat: int):
    """The rows of a this-tree-vs-revision throughput table: for every file ``(path, MB, timings)``
    with :func:`interleaved` timings of ``new(path)`` and ``old(path)``, then ``(None, total MB,
    summed timings)``."""
    tot = {"new": [0.0, 0.0], "old": [0.0, 0.0]}
    tot_mb = 0.0
    for p in files:
        mb = p.stat().st_size / 1e6
        r = interleaved({"new": lambda: new(p), "old": lambda: old(p)}, repeat)
        for k in tot:
            tot[k][0] += r[k][0]
            tot[k][1] += r[k][1]
        tot_mb += mb
        yield p, mb, r
    yield None, tot_mb, tot


def compare(files, root: Path, rev: str, repeat: int) -> None:
    old = load_revision(rev, "storage/bvh.py")
    for p in files[:1]:  # compile / load both kernels before timing
        _text_only(p)
        _text_only(p, old)
    print(f"\ntext stage, this tree vs {rev} (interleaved, median of {repeat}; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())})")
    print(f"{'file':36s} {'MB':>6s} {'new MB/s':>9s} {'old MB/s':>9s} {'new/old':>8s} {'CPU new/old':>12s}")
    for p, mb, r in interleaved_files(files, _text_only, lambda f: _text_only(f, old), repeat):
        name = p.relative_to(root).as_posix() if p is not None else f"all {len(files)}"
        print(f"{name:36s} {mb:6.2f} {mb / r['new'][0]:9.1f} {mb / r['old'][0]:9.1f} "
              f"{r['old'][0] / r['new'][0]:8.3f} {r['old'][1] / max(r['new'][1], 1e-9):12.3f}"
              + ("" if p is not None else "   (new/old > 1: this tree is faster)"))


def main(argv=None) -> int:
    repo = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path(os.environ.get("SKETCHANIM_TEST_DATA", repo.parent / "shared" / "mocap")))
    ap.add_argument("--count", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--against", metavar="REV", help="also time the text stage of storage/bvh.py at git revision REV")
    args = ap.parse_args(argv)
    files = sorted(args.root.rglob("*.bvh"), key=lambda p: p.stat().st_size, reverse=True)[: args.count]
    if not files:
        print(f"no .bvh files under {args.root}")
        return 1
    print(f"{'file':36s} {'MB':>6s} {'frames':>7s} {'joints':>6s} {'text MB/s':>10s} {'read MB/s':>10s} {'write MB/s':>11s}")
    tot_mb = tot_text = tot_read = tot_write = 0.0
    for p in files:
        mb = p.stat().st_size / 1e6
        t_text = _best(lambda: _text_only(p), args.repeat)
        t_read = _best(lambda: bvh.read_bvh(p), args.repeat)
        doc = bvh.read_bvh(p)
        t_write = _best(
            lambda: bvh.format_bvh(doc.skeleton, doc.motion, doc.end_sites, doc.channels, 6, doc.frame_time), args.repeat
        )
        tot_mb += mb
        tot_text += t_text
        tot_read += t_read
        tot_write += t_write
        name = p.relative_to(args.root).as_posix()
        print(
            f"{name:36s} {mb:6.2f} {doc.n_frames:7d} {doc.skeleton.n_joints:6d} "
            f"{mb / t_text:10.1f} {mb / t_read:10.1f} {mb / t_write:11.1f}"
        )
    print(
        f"{'all ' + str(len(files)):36s} {tot_mb:6.2f} {'':7s} {'':6s} "
        f"{tot_mb / tot_text:10.1f} {tot_mb / tot_read:10.1f} {tot_mb / tot_write:11.1f}"
    )
    if args.against:
        compare(files, args.root, args.against, args.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
