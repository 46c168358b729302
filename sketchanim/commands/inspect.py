"""``sketchanim inspect FILE [--frames A:B] [--json] [--mapping MAP.json] [--units cm|inch|cmu|m]``.

A file that cannot be mapped exits 1 with its joint tree, a mapping file to start from and how
to pass it (``--mapping``). Shows how a motion file is read and mapped: format, frame rate and count, detected units with
their evidence (the figure's stature in each candidate unit, which was chosen and why, the
skeleton signature) and up axis, the joint mapping, warnings, and canonical world joint
positions (metres, Y up) for the requested frames (frame 0 by default). ``--json`` prints the
``sketchanim.inspect/1`` document of FORMATS.md plus the evidence keys
(:func:`sketchanim.storage.loader.units_evidence`).
"""

from __future__ import annotations

import json
import sys

from sketchanim.cli import UserError


def add_arguments(parser) -> None:
    parser.add_argument("file", metavar="FILE", help="a .bvh or .amc file (an AMC is paired with the ASF beside it)")
    parser.add_argument("--frames", metavar="A:B", default=None,
                        help="frames whose positions to show: A:B (B exclusive), or one frame A; default 0")
    parser.add_argument("--json", action="store_true", help="print the sketchanim.inspect/1 JSON document")
    parser.add_argument("--mapping", metavar="MAP.json", default=None,
                        help="JSON object canonical joint -> source joint name, overriding the heuristics")
    parser.add_argument("--fps", type=float, default=None, help="frame rate to use instead of the file's (AMC: 120)")
    parser.add_argument("--units", choices=("cm", "inch", "cmu", "m"), default=None,
                        help="source unit to read the file in, instead of the one its figure's height gives")


def run(args) -> int:
    # the loader (numpy, scipy, numba): +0.6 s that `sketchanim inspect --help` does not wait for
    from sketchanim.storage import loader
    from sketchanim.storage.mapping import MappingError

    try:
        clip = loader.load_clip(args.file, mapping_override=args.mapping, fps=args.fps,
                                units=getattr(args, "units", None))
        frames = loader.parse_frames(args.frames, clip.n_frames)
        doc = loader.describe(args.file, frames, clip=clip)
    except MappingError as e:
        if not e.detail:
            raise UserError(str(e)) from None
        # The joints and a mapping file to start from, one line each (control characters escaped).
        from sketchanim.cli import one_line

        print(f"sketchanim inspect: {one_line(e)}", file=sys.stderr)
        for line in e.detail.splitlines():
            print(one_line(line), file=sys.stderr)
        return 1
    except OSError as e:
        raise UserError(f"{args.file}: cannot read it ({e.strerror or e})") from None
    except ValueError as e:  # reader errors (BvhError, AsfAmcError), --frames, unknown suffix
        raise UserError(str(e)) from None
    if args.json:
        try:  # allow_nan=False: NaN is not JSON (the loader refuses non-finite motion, so never met)
            text = json.dumps(doc, indent=1, allow_nan=False)
        except ValueError as e:
            raise UserError(f"{args.file}: the description holds a value that is not a number ({e})") from None
        sys.stdout.write(text + "\n")
        return 0
    sys.stdout.write(format_text(doc))
    return 0


def _units_evidence_lines(doc: dict) -> list[str]:
    """The stature in each candidate unit, which was chosen and why (empty without evidence)."""
    cands = doc.get("unit_candidates")
    if not cands:
        return []
    out = [f"stature:   {doc['stature_file_units']:.4g} file units; in metres as each candidate unit:"]
    out += [f"  {u:<5} {m:8.3f} m{'  <- chosen' if u == doc['units'] else ''}" for u, m in cands.items()]
    out.append(f"units from: {doc['units_from']}")
    out.append(f"skeleton:  {doc['skeleton_signature']}")
    return out


def format_text(doc: dict) -> str:
    """The human-readable rendering of a ``sketchanim.inspect/1`` document."""
    out = [
        f"file:      {doc['source']}",
        f"format:    {doc['kind']}",
        f"fps:       {doc['fps']:g}",
        f"frames:    {doc['frames']}",
        f"units:     {doc['units']} (x {doc['scale_to_m']:g} -> metres)",
        *_units_evidence_lines(doc),
        f"up axis:   {doc['up_axis']}",
        "mapping (canonical <- source):",
    ]
    width = max(len(k) for k in doc["mapping"])
    out += [f"  {k:<{width}}  {v}" for k, v in doc["mapping"].items()]
    out.append("warnings:" + ("" if doc["warnings"] else " none"))
    out += [f"  {w}" for w in doc["warnings"]]
    out.append("positions (metres, Y up):")
    for frame, joints in doc["positions"].items():
        out.append(f"  frame {frame}")
        out += [f"    {k:<{width}}  {x:9.4f} {y:9.4f} {z:9.4f}" for k, (x, y, z) in joints.items()]
    return "\n".join(out) + "\n"
