"""The forensic report of a composition: provenance of every frame, renders, plots, audit log.

A layer of its own above :mod:`sketchanim.storage` (which reads and writes the files and the
database) and below the window; it imports no Qt (import-linter contracts in pyproject.toml).

:func:`build_report` composes a project (``.sketchanim``) or a ``sketchanim.sequence/1`` file
exactly as ``sketchanim export`` does (the same code path: :func:`sketchanim.storage.sequence.load_timeline`
then, for a project, :func:`sketchanim.storage.scene.compose_in_context`), writes the BVH to a temporary
file in the same process and records its sha256, and gathers:

- the verification (:func:`sketchanim.storage.verify.verify_input`, the code ``sketchanim verify`` runs):
  the document's ``verification`` (``ok``, ``problems``, FORMATS.md) and each source's
  ``sha256_now`` and ``verified``; when the database is not this program's or stored motion is
  not what was imported, nothing is composed and the report is the verification alone
  (``composition_refused``);
- the ``sketchanim.provenance/1`` document (:func:`sketchanim.storage.sequence.provenance`: per frame, its
  source, take and frame, or the inputs and weights it was synthesised from), with added fields
  (FORMATS.md allows them): ``input`` (the file and its sha256), ``settings`` (foot locking,
  units, calibration, scene), ``export`` (the exact rebuild command and the BVH's sha256),
  ``blocks`` (each block's window; ``found_by``: the query, sketches, rank and score of the
  result it was added from and the other candidates of that query, :mod:`.queries`; the
  results in its window as a fallback), ``sketches`` (the project's drawings), ``joins``
  (how every join was synthesised: ease curve, interpolation), ``ranges`` (runs of consecutive
  retrieved frames of one source collapsed), ``retrieved_only`` (the joins, resampled blocks
  and placements that would need synthesis), ``measurements``, ``placements`` (per placement:
  stated, achieved and composed position / facing, the match pivot's and how the join into the
  block absorbs the difference: :func:`sketchanim.storage.scene.placement_residuals`), ``scene_files``
  (re-hashed) and ``audit`` (the log's verification, its signers' key fingerprints, its entries);
- key frames rendered off screen (pyvista, :mod:`.render`) from the project's camera
  (:func:`sketchanim.core.camera.world_view`), with the scene;
- plots (matplotlib, Agg, :mod:`.plots`) of every block's match score and of joint speeds over time.

A project or sequence of several characters (FORMATS.md "Several people") is reported per
character and between them (:mod:`.cast_document`): ``characters`` (one ``per_frame`` list
each, with its fps, frames, scene start, flags, placements and export), ``blocks`` / ``joins``
/ ``flags`` naming their ``character``, the scene's shared ``sources``, ``interactions``
(distance, closing speed and contact intervals between joints of two characters,
:mod:`.interactions`) and ``scene_clock``; its page (:mod:`.html_cast`) has an Interactions
section with a distance and closing-speed plot and a contact table per measurement, and a
section per character. A one-character input gives the document it always has.

:func:`render_html` (:mod:`.html`: a Jinja2 template, autoescaped, no script, a
Content-Security-Policy that forbids one) turns it into one self-contained HTML file with the
verification's failures first, in a banner at the top; :func:`html_to_pdf`
(:mod:`.browser`) prints that same page with a headless Chromium-family browser,
JavaScript off, atomically. The database is opened read-only; no output may be one of the
report's inputs.

Public API (Qt-free; the window can call every one)::

    build_report(input_path, db=None, *, foot_lock=True, units="m", render=True,
                 max_keyframes=8, size=(480, 360)) -> Report
    Report.document -> dict          # the sketchanim.provenance/1 document (with the added fields)
    render_html(report, *, expand=False) -> str
    Report.verification -> sketchanim.storage.verify.Verification
    write_report(report, out, *, pdf=False, browser=None) -> Path   # .html, .json or .pdf
    refuse_inputs(out, protected_paths) -> None                     # ReportError when out is an input
    collapse_ranges(per_frame) -> list[dict]
    synthesis_joins(timeline) -> list[dict]
    block_matches(project, timeline) -> list[list[dict]]
    found_by(project, info, clip_name=...) -> dict | None            # how one block was found
    export_command(input_path, db_path, out="rebuilt.bvh", foot_lock=True, units="m") -> str
    render_keyframes(positions, frames, *, scene=None, camera=None, size=(480, 360)) -> list[bytes]
    find_browser() -> str | None
    html_to_pdf(html_path, pdf_path, browser=None) -> Path
    html_to_png(html_path, png_path, browser=None, window_size=(1200, 2000)) -> Path
    ReportError(ValueError), NoBrowserError(ReportError)

Modules: :mod:`.document` (building), :mod:`.cast_document` (a scene of several characters),
:mod:`.interactions` (measurements between them), :mod:`.html_cast` and :mod:`.render_cast`
(their page and images), :mod:`.queries` (blocks and their queries),
:mod:`.synthesis` (ranges, joins), :mod:`.verification` (verification and audit sections),
:mod:`.render`, :mod:`.plots`, :mod:`.html` (+ ``templates/``), :mod:`.browser`,
:mod:`.output` (writing files), :mod:`.errors`.
"""

from __future__ import annotations

from .browser import find_browser, html_to_pdf, html_to_png
from .document import Report, build_report, export_command
from .errors import NoBrowserError, ReportError
from .html import render_html
from .output import refuse_inputs, write_report
from .queries import block_matches, found_by
from .render import render_keyframes
from .synthesis import EASE_DESCRIPTIONS, collapse_ranges, synthesis_joins

__all__ = [
    "Report",
    "ReportError",
    "NoBrowserError",
    "build_report",
    "render_html",
    "write_report",
    "collapse_ranges",
    "synthesis_joins",
    "block_matches",
    "found_by",
    "export_command",
    "render_keyframes",
    "find_browser",
    "html_to_pdf",
    "html_to_png",
    "refuse_inputs",
    "EASE_DESCRIPTIONS",
]
