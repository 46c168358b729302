"""``sketchanim validate [--db DB] [--n N] [--seed S] [--json]``: the method's error rates on this library.

Runs the robustness protocol of :mod:`sketchanim.storage.validation` (random frames at least
0.5 s from a take's ends, random cameras, drawing error 2 % and 5 % of the figure's height,
left/right labels shuffled) through :meth:`Library.query`, the window's query path, with a
progress bar on stderr; stores the figures with the library's content sha256 and the date in
``<data dir>/validation.json``, signed with the user's Ed25519 key (reports of this library cite
them while the signature verifies by a trusted key), and prints them: a table, or with
``--json`` the ``validation`` object a report of this library cites now (the figures as
measured when they could not be stored).

``--n`` defaults to 300 trials per level (600 queries): a binomial standard error of at most
0.029 on each rate (0.021 at a rate of 0.85). Measured on the 2-core machine: 2-5 s on the
starter library (145 snapshots), 62 s at load 3 and 104 s at load 5 on a library of 200,011
snapshots, the kernels' first compile not counted. The database is opened read-only and never
changed.
"""

from __future__ import annotations

import argparse
import json
import sys

from sketchanim.cli import UserError

DEFAULT_N = 300  # storage.validation.DEFAULT_N, repeated so that --help does not load the storage layer


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} is below 1")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db", default=None,
        help="database file (default: library.sqlite in the user data folder; the bundled starter "
        "library while that has no clips)",
    )
    parser.add_argument("--n", type=_positive_int, default=DEFAULT_N,
                        help=f"trials per drawing-error level (default {DEFAULT_N})")
    parser.add_argument("--seed", type=int, default=1, help="random seed of frames, cameras and drawing errors (default 1)")
    parser.add_argument("--json", action="store_true", help="print the report's validation object as JSON")


def _table(fig: dict, path, stored, signer) -> str:
    n = fig["trials_per_level"]
    se = fig["standard_error"]
    lines = [f"error rates of {path}",
             f"library sha256 {fig['library_sha256']} ({fig['clips']:,} clips, {fig['snapshots']:,} snapshots)",
             (f"{fig['trials']:,} trials ({n:,} per level), seed {fig['seed']}, {fig['date']}, {fig['seconds']:.1f} s "
              f"(median {fig['median_query_ms']:.0f} ms a query)"), "",
             f"{'drawing error':<15}{'pose hit@1':<16}{'pose hit@10':<16}{'take hit@1':<16}"]
    for key in fig["pose_hit@1"]:
        cells = [f"{fig[m][key]:.3f} ± {se[m][key]:.3f}" for m in ("pose_hit@1", "pose_hit@10", "take_hit@1")]
        lines.append(f"{float(key) * 100:.0f} % of height".ljust(15) + "".join(c.ljust(16) for c in cells))
    lines += ["", ("± is the binomial standard error; pose hit: a result's 3D pose within 5 % of stature of the "
                   "drawn one; take hit: the same take within 0.5 s")]
    if fig.get("failed_queries"):
        lines.append(f"{fig['failed_queries']} queries were refused by the engine (counted as misses)")
    if stored is not None and signer is not None:
        lines.append(f"stored in {stored}, signed by {signer}: reports of this library cite them")
    elif stored is not None:
        lines.append(f"stored in {stored}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    # storage (numpy, numba, SQLite) and tqdm: loaded for this command only
    from tqdm import tqdm

    from sketchanim.storage import validation
    from sketchanim.storage.db import DatabaseError
    from sketchanim.storage.library import Library, LibraryError, choose_database
    from sketchanim.storage.projectdoc import database_sha256

    # A store that cannot be read is refused before a minute of queries, and left as it is.
    try:
        validation.load_records()
    except validation.ValidationStoreError as exc:
        raise UserError(f"{exc} (move the file aside to store new figures)") from None
    starter_note = None
    try:
        if args.db is None:
            choice = choose_database(None)  # as the window: the user's database, else the starter library
            lib = Library(choice.path, is_starter=choice.is_starter)
            if choice.is_starter:
                starter_note = f"the bundled starter library: no motion imported yet into {choice.user_path}"
        else:
            lib = Library(args.db)
    except (LibraryError, OSError, ValueError) as exc:
        raise UserError(str(exc)) from None
    try:
        if lib.n_snapshots == 0:
            raise UserError(f"{lib.path}: the database holds no snapshots (import some motion first)")
        try:
            sha = database_sha256(lib.db())
        except (DatabaseError, LibraryError) as exc:
            raise UserError(str(exc)) from None
        lib.warm_up()  # the kernels' first compile (about 45 s on a fresh cache) is not a query's time
        infos = lib.clips()
        counts = {"clips": len(infos), "snapshots": int(lib.n_snapshots)}
        eligible = len(validation.eligible_frames([c.n_frames for c in infos], [c.fps for c in infos])[0])
        bar = tqdm(total=min(args.n, eligible) * len(validation.LEVELS), desc="validating", unit="query", disable=None,
                   file=sys.stderr, dynamic_ncols=True)
        with bar:
            try:
                fig = validation.measure(lib, args.n, seed=args.seed, library_sha256=sha,
                                         progress=lambda _trial: bar.update(1))
            except ValueError as exc:
                raise UserError(str(exc)) from None
        try:
            stored, problem = validation.store(fig, lib.path), None
        except validation.ValidationStoreError as exc:
            stored, problem = None, str(exc)
    finally:
        lib.close()
    # what a report cites now: the signed record, checked as a report checks it
    shown = fig if stored is None else validation.cited(lib.path, sha, stored, **counts)
    signer = None
    if stored is not None and not (shown or {}).get("verified"):
        problem = (f"{stored}: the figures were stored but reports will not cite them: "
                   f"{(shown or {}).get('problem') or 'no record matches this library'}")
        shown = fig
    elif stored is not None:
        signer = shown["signed_by"]
    # printed before a failed store is reported: a minute of measurement is not thrown away
    if starter_note and not args.json:
        print(starter_note)
    print(json.dumps(shown, allow_nan=False) if args.json else _table(fig, lib.path, stored, signer))
    if fig["trials_per_level"] < args.n:
        print(f"sketchanim validate: {lib.path} has only {fig['trials_per_level']:,} frames at least "
              f"{validation.MARGIN_S:g} s from a take's ends: {fig['trials_per_level']:,} trials per level, "
              f"not {args.n:,}", file=sys.stderr)
    if problem is not None:
        raise UserError(problem if stored is not None else f"{problem}: the figures above were not stored")
    return 0
