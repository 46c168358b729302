"""Longer fuzz run of the file readers: the CI fuzzers' mutations for a fixed time, seeded.

    nice -n 19 python bench/fuzz_long.py --minutes 15 --seed 1

Uses the mutations and checks of tests/hardening (_mutate.py, _oracles.py) with a
``random.Random(seed)``: the same seed gives the same inputs. Time is split evenly between
the fuzzers (BVH reader, BVH loader, ASF, AMC, sketch / pose2d / project JSON, sketches with
many points and strokes read and reconstructed as ``query --sketch`` does, ``--poses``
JSON-lines streams through the command's stream code, and hostile databases: schema and blob
mutations of a real imported database, _dbmutate.py). Each input is
parsed in this process under a per-input time limit (SIGALRM) and the memory bound of
_oracles.py; a failure prints the fuzzer, the seed file and the operation list that rebuilds
the input, and saves the input under --out. Prints how many inputs each fuzzer tried and
their outcomes; exit status 1 if anything failed.
"""

from __future__ import annotations

import argparse
import json
import random
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "hardening"))
sys.path.insert(0, str(REPO / "tests"))

from _mutate import (N_OPS, POSE2D_DOC, PROJECT_DOC, SKETCH_DOC, asf_amc_seeds, bvh_seeds, json_mutate,  # noqa: E402
                     mutate, poses_stream, sketch_points_doc)
from _oracles import (check_amc, check_asf, check_bvh, check_json, check_load, check_poses_stream,  # noqa: E402
                      check_sketch_query)
from conftest import mocap_root  # noqa: E402


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def random_ops(rng: random.Random, n_ops: int) -> list[tuple[int, int, int]]:
    return [(rng.randrange(n_ops), rng.randrange(1 << 20), rng.randrange(1 << 20)) for _ in range(rng.randint(1, 6))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=15.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=20.0, help="seconds one input may take")
    ap.add_argument("--out", default=str(REPO / "bench" / "out" / "fuzz_failures"))
    args = ap.parse_args()

    root = mocap_root()
    mocap = root if (root / "MANIFEST.tsv").is_file() else None
    bvh = bvh_seeds(mocap)
    human = [d for n, d in bvh if "/" in n] or [d for _, d in bvh]
    asf_amc = asf_amc_seeds(mocap)
    amc = [(n, a, m) for n, a, m in asf_amc if m is not None]
    work = Path(tempfile.mkdtemp(prefix="fuzz_long_"))
    from sketchanim.storage.asfamc import AsfAmcError, read_asf

    skels = []
    for k, (_, a, _) in enumerate(amc):
        p = work / f"s{k}.asf"
        p.write_bytes(a)
        skels.append(read_asf(p))

    def w(name: str, data: bytes) -> Path:
        p = work / name
        p.write_bytes(data)
        return p

    def f_bvh(rng):
        k = rng.randrange(len(bvh))
        ops = random_ops(rng, N_OPS)
        data = mutate(bvh[k][1], ops)
        return bvh[k][0], ops, data, lambda: check_bvh(w("m.bvh", data), data)

    def f_load(rng):
        k = rng.randrange(len(human))
        ops = random_ops(rng, N_OPS)
        data = mutate(human[k], ops)
        return f"human seed {k}", ops, data, lambda: check_load(w("l.bvh", data), data)

    def f_asf(rng):
        k = rng.randrange(len(asf_amc))
        ops = random_ops(rng, N_OPS)
        data = mutate(asf_amc[k][1], ops)
        return asf_amc[k][0], ops, data, lambda: check_asf(w("m.asf", data), data)[0]

    def f_amc(rng):
        k = rng.randrange(len(amc))
        ops = random_ops(rng, N_OPS)
        data = mutate(amc[k][2], ops)
        if rng.random() < 0.7:
            return amc[k][0], ops, data, lambda: check_amc(w("m.amc", data), data, skels[k])
        asf_ops = random_ops(rng, N_OPS)
        asf_data = mutate(amc[k][1], asf_ops)

        def run():
            asf_path = w("m_skel.asf", asf_data)
            try:
                return check_amc(w("m.amc", data), data, asf_path)
            except AsfAmcError as exc:
                assert str(asf_path) in str(exc), str(exc)
                return "refused"

        return amc[k][0] + f" (asf ops {asf_ops})", ops, data, run

    def json_fuzzer(kind, doc):
        def f(rng):
            ops = random_ops(rng, 4 if kind == "pose2d_dict" else 16)  # from_dict takes decoded JSON
            data = json_mutate(doc, ops)
            return kind, ops, data, lambda: check_json(kind, w(f"m.{kind}", data), data)

        return f

    from sketchanim.storage.sketchfile import MAX_POINTS_PER_STROKE, MAX_STROKES_PER_SKETCH

    big_docs: dict[tuple, bytes] = {}

    def f_sketch_points(rng):
        # Sizes at and around the limits of storage/sketchfile.py; a large document is mutated
        # as text (json_mutate walks every path of its structure).
        # Mostly small figures (structural mutations), then the stroke limit, then one stroke at
        # the point limit (read under tracemalloc, a 100,000-point stroke takes seconds).
        u = rng.random()
        if u < 0.75:
            n_str, n_pts = rng.choice([1, 2, 6, 8, 40]), rng.choice([1, 2, 3, 20, 200])
        elif u < 0.92:
            n_str, n_pts = rng.choice([MAX_STROKES_PER_SKETCH, MAX_STROKES_PER_SKETCH + 1]), rng.choice([1, 3])
        else:
            n_str = 1
            n_pts = rng.choice([MAX_POINTS_PER_STROKE - 1, MAX_POINTS_PER_STROKE, MAX_POINTS_PER_STROKE + 1])
        shape = rng.randrange(9)  # sketch_points_doc's point forms and scales
        if n_str * n_pts <= 2000:
            ops = random_ops(rng, 16)
            data = json_mutate(sketch_points_doc(n_str, n_pts, shape), ops)
        else:
            key = (n_str, n_pts, shape)
            if key not in big_docs:  # built once: a document at the limits takes a second to make
                big_docs[key] = json.dumps(sketch_points_doc(*key)).encode()
            ops = random_ops(rng, N_OPS)
            data = mutate(big_docs[key], ops)
        recipe = {"sketch_points_doc": [n_str, n_pts, shape], "ops": ops}
        return f"{n_str} strokes x {n_pts} points", recipe, data, lambda: check_sketch_query(w("m.sketch", data), data)

    def f_poses(rng):
        # A JSON-lines stream of poses, each line possibly mutated, then the whole stream.
        line_ops = [random_ops(rng, 16) if rng.random() < 0.6 else [] for _ in range(rng.randint(1, 8))]
        stream_ops = random_ops(rng, N_OPS) if rng.random() < 0.5 else []
        data = poses_stream(line_ops, stream_ops)
        recipe = {"poses_stream": [line_ops, stream_ops]}
        return f"{len(line_ops)} lines", recipe, data, lambda: check_poses_stream(w("m.jsonl", data), data)

    import _dbmutate

    seed_db = _dbmutate.seed_database(work / "db", mocap)

    def f_database(rng):
        # Schema and blob mutations of a real imported database (tests/hardening/_dbmutate.py),
        # opened read-only by everything a command reads (check_db).
        ops = _dbmutate.random_ops(rng)
        path = _dbmutate.mutate_db(seed_db, work / "mutant.sqlite", ops)
        return "seed.sqlite", ops, path.read_bytes(), lambda: _dbmutate.check_db(path)

    # One entry per fuzzer: name -> make(rng) returning (seed name, recipe, input bytes, check).
    fuzzers = {
        "bvh read_bvh": f_bvh,
        "bvh load_clip": f_load,
        "asf read_asf": f_asf,
        "amc read_amc": f_amc,
        "json sketch": json_fuzzer("sketch", SKETCH_DOC),
        "json pose2d": json_fuzzer("pose2d", POSE2D_DOC),
        "json pose2d_dict": json_fuzzer("pose2d_dict", POSE2D_DOC),
        "json project": json_fuzzer("project", PROJECT_DOC),
        "sketch points": f_sketch_points,
        "query --poses": f_poses,
        "database": f_database,
    }
    rng = random.Random(args.seed)
    tally = {k: Counter() for k in fuzzers}
    slowest = {k: 0.0 for k in fuzzers}
    failures = []
    out = Path(args.out)
    signal.signal(signal.SIGALRM, _alarm)
    share = args.minutes * 60.0 / len(fuzzers)
    t_start = time.perf_counter()
    for name, make in fuzzers.items():
        t_end = time.perf_counter() + share
        while time.perf_counter() < t_end:
            seed_name, ops, data, run = make(rng)
            t0 = time.perf_counter()
            signal.setitimer(signal.ITIMER_REAL, args.timeout)
            try:
                outcome = run()
            except Hang:
                outcome = "FAILED"
                msg = f"took over {args.timeout} s"
            except BaseException as exc:  # noqa: BLE001 - every failure is reported
                if isinstance(exc, KeyboardInterrupt):
                    raise
                outcome = "FAILED"
                msg = "".join(traceback.format_exception_only(type(exc), exc)).strip()[:500]
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            slowest[name] = max(slowest[name], time.perf_counter() - t0)
            tally[name][outcome] += 1
            if outcome == "FAILED":
                out.mkdir(parents=True, exist_ok=True)
                keep = out / f"{name.replace(' ', '_')}_{len(failures)}.bin"
                keep.write_bytes(data)
                failures.append((name, seed_name, ops, msg, keep))
                print(f"FAILED {name} seed={seed_name} ops={json.dumps(ops)}: {msg} (input saved as {keep})", flush=True)
        print(f"{name}: {sum(tally[name].values())} inputs {dict(tally[name])}, slowest {slowest[name]:.2f} s", flush=True)
    total = sum(sum(c.values()) for c in tally.values())
    print(f"total {total} inputs in {time.perf_counter() - t_start:.0f} s, {len(failures)} failures")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
