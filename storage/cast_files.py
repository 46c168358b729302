"""Several characters in one project file (FORMATS.md "Several people"; issue 18).

A :class:`Character` is what a whole project of one person is: its sketches, queries, blocks,
edit log and its own settings (:data:`CHARACTER_SETTINGS`: ``calibration``, ``canvas``,
``measurements`` and ``scene.placements``), held as a
:class:`~sketchanim.storage.projectdoc.Project` without a database. A project of several
characters (:attr:`Project.characters <sketchanim.storage.projectdoc.Project.characters>`)
keeps the shared things itself: the database, the shared settings (``scene.meshes`` /
``scene.images``, ``bone_lengths``, ``camera``, ``audit_anchor``, ``interactions``, ...) and
the ``retrieved_only`` flag, which applies to every character.

The file form::

    {"format": "sketchanim.project/1", ..., "sketches": [], "queries": [], "edits": [],
     "sequence": {"format": "sketchanim.sequence/1", "retrieved_only": false,
                  "characters": [{"name": "A", "blocks": [...]}, {"name": "B", "blocks": [...]}]},
     "settings": {...shared...},
     "characters": [{"name": "A", "colour": "#d62728", "hidden": false, "sketches": [...],
                     "queries": [...], "edits": [...], "settings": {...its own...}}, ...]}

- ``sequence.characters`` and ``characters`` name the same characters in the same order; a
  block's ``query`` / ``result`` link into its own character's ``queries``.
- A character's ``settings.scene.placements`` may state a placement relative to another
  character (``relative_to``, :func:`sketchanim.storage.projectchecks.validate_placement`);
  the shared ``settings`` hold none of :data:`CHARACTER_SETTINGS`, and
  ``settings.interactions`` name only the project's characters.
- A project whose one character is named ``"A"``, has the first default colour and is not
  hidden is written in the single form (exactly as a project of one person always was), and
  such a file in the characters form is read as the single form.
- A character with no blocks is kept (a person not yet animated); composing leaves it out
  (:func:`sketchanim.storage.cast.cast_entries`).

Public API::

    DEFAULT_COLOURS, default_colour(i) -> str, CHARACTER_SETTINGS
    Character(name, colour, project, hidden=False)
    characters_of(project) -> tuple[Character, ...]
    with_characters(project, characters) -> Project
    is_several(project) -> bool
    split_settings(settings) -> (shared, own);  merge_settings(shared, own, template=None) -> dict
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

from .projectchecks import (MAX_CHARACTERS, _Check, check_unique_names, validate_colour,
                            validate_interactions, validate_links, validate_name, validate_placements,
                            validate_query, validate_sequence)
from .projectdoc import Project, validate_edits, validate_sketches
from .projectsettings import validate_settings

__all__ = [
    "DEFAULT_COLOURS",
    "CHARACTER_SETTINGS",
    "SHARED_SETTINGS",
    "Character",
    "default_colour",
    "characters_of",
    "with_characters",
    "is_several",
    "split_settings",
    "merge_settings",
]

#: Colours given to characters in their listed order (matplotlib's "tab10", red first).
DEFAULT_COLOURS: tuple[str, ...] = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
                                    "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
#: Settings that belong to one character (besides ``scene.placements``); the others are shared.
CHARACTER_SETTINGS = ("calibration", "canvas", "measurements")
#: Settings the scene shares, refused in a character's own ``settings`` (where nothing reads
#: them), with ``scene.meshes`` and ``scene.images``.
SHARED_SETTINGS = ("bone_lengths", "camera", "audit_anchor", "interactions", "animation", "top_k")
SHARED_SCENE_SETTINGS = ("meshes", "images")
_CHARACTER_KEYS = ("name", "colour", "hidden", "sketches", "queries", "edits", "settings")
_SEQUENCE_CHARACTER_KEYS = ("name", "blocks")  # of a project's sequence.characters[i]; the rest is kept


def default_colour(i: int) -> str:
    """The default colour of the ``i``-th character (0-based), cycling through :data:`DEFAULT_COLOURS`."""
    return DEFAULT_COLOURS[int(i) % len(DEFAULT_COLOURS)]


@dataclass(frozen=True)
class Character:
    """One person of a project.

    Attributes
    ----------
    name : str
        Unique in its project (after Unicode normalisation and case folding), at most 63 bytes
        of UTF-8, no ``":"`` (:func:`~sketchanim.storage.projectchecks.validate_name`).
    colour : str
        ``"#rrggbb"``.
    project : Project
        Its sketches, queries, blocks, ``retrieved_only``, edits, own settings and the fields
        of its entry this version does not know (``extra``); ``database`` None.
    hidden : bool
        Not drawn in the window's views (still composed and exported).
    sequence_extra : dict
        The fields of its ``sequence.characters[i]`` entry this version does not know (besides
        ``name`` and ``blocks``), written back unchanged.
    """

    name: str
    colour: str
    project: Project
    hidden: bool = False
    sequence_extra: dict = field(default_factory=dict)


def is_several(project: Project) -> bool:
    """Whether ``project`` is in the characters form (several people, or one not the default "A")."""
    return bool(project.characters)


def _is_default(ch: Character) -> bool:
    return (ch.name == "A" and ch.colour.lower() == DEFAULT_COLOURS[0] and not ch.hidden and not ch.project.extra
            and not ch.sequence_extra)


def split_settings(settings: Mapping[str, Any]) -> tuple[dict, dict]:
    """``settings`` of one person as ``(shared, own)``: ``own`` holds :data:`CHARACTER_SETTINGS`
    and ``{"scene": {"placements": [...]}}`` where present, ``shared`` the rest."""
    settings = dict(settings or {})
    own = {k: settings[k] for k in CHARACTER_SETTINGS if k in settings}
    shared = {k: v for k, v in settings.items() if k not in CHARACTER_SETTINGS}
    scene = settings.get("scene")
    if isinstance(scene, Mapping) and "placements" in scene:
        own["scene"] = {"placements": scene["placements"]}
        shared["scene"] = {k: v for k, v in scene.items() if k != "placements"}
    return shared, own


def _ordered(template, *parts) -> list:
    keys = list(template or ())
    for part in parts:
        keys += [k for k in part if k not in keys]
    return keys


def merge_settings(shared: Mapping[str, Any], own: Mapping[str, Any], template: Mapping[str, Any] | None = None) -> dict:
    """One person's settings from the shared ones and its own (the reverse of
    :func:`split_settings`): ``own`` gives :data:`CHARACTER_SETTINGS` and ``scene.placements``,
    ``shared`` the rest. Keys come in ``template``'s order where it has them (a project's
    settings as read: the file written back is the same text), then the others."""
    shared, own, template = dict(shared or {}), dict(own or {}), dict(template or {})
    out: dict[str, Any] = {}
    for k in _ordered(template, shared, own):
        if k == "scene":
            base, mine = shared.get("scene"), own.get("scene")
            if isinstance(mine, Mapping) and "placements" in mine:
                base = dict(base) if isinstance(base, Mapping) else {}
                ts = template.get("scene") if isinstance(template.get("scene"), Mapping) else {}
                out["scene"] = {x: (mine[x] if x == "placements" else base[x])
                                for x in _ordered(ts, base, ["placements"]) if x in base or x == "placements"}
            elif "scene" in shared:
                out["scene"] = base
            elif "scene" in own:
                out["scene"] = mine
        elif k in CHARACTER_SETTINGS:
            if k in own:
                out[k] = own[k]
        elif k in shared:
            out[k] = shared[k]
        elif k in own:
            out[k] = own[k]
    return out


def characters_of(project: Project) -> tuple[Character, ...]:
    """The characters of ``project``: its :attr:`~Project.characters`, or for the single form
    ``(Character("A", DEFAULT_COLOURS[0], <the project's own part>),)``."""
    if project.characters:
        return tuple(project.characters)
    own = split_settings(project.settings)[1]
    person = Project(project.sketches, project.queries, project.blocks, project.retrieved_only, project.edits,
                     None, own, {})
    return (Character("A", DEFAULT_COLOURS[0], person),)


def with_characters(project: Project, characters: Sequence[Character]) -> Project:
    """A copy of ``project`` (its database, shared settings and unknown fields) holding
    ``characters``; one default ``"A"`` gives the single form.

    ``retrieved_only`` of the scene is true when any character's is (it applies to all, and
    every character's project is given the scene's).

    Raises
    ------
    ProjectError
        What reading the project back would refuse: no character, too many, a bad or repeated
        name, a bad colour, a block linking to a query or result its character does not hold
        (``<project>: $.sequence.characters[1].blocks[0].query: ...``), a placement relative
        to a character not in the project, a character's setting among the shared ones, an
        interaction naming a character not in the project.
    """
    file = "<project>"
    chars = tuple(characters)
    c = _Check(file)
    if not chars:
        c.fail("$.characters", "a project holds at least one character")
    if len(chars) > MAX_CHARACTERS:
        c.fail("$.characters", f"{len(chars):,} characters, more than the {MAX_CHARACTERS:,} a scene may hold")
    for i, ch in enumerate(chars):
        validate_name(ch.name, f"$.characters[{i}].name", file)
        validate_colour(ch.colour, f"$.characters[{i}].colour", file)
        c.boolean(ch.hidden, f"$.characters[{i}].hidden")
    names = [ch.name for ch in chars]
    check_unique_names(names, lambda i: f"$.characters[{i}].name", file)
    shared = dict(project.settings) if project.characters else split_settings(project.settings)[0]
    if len(chars) == 1 and _is_default(chars[0]):
        a = chars[0].project
        blocks = validate_links(a.blocks, a.queries, "$.sequence.blocks", file)
        return Project(tuple(a.sketches), tuple(a.queries), tuple(blocks), bool(a.retrieved_only), tuple(a.edits),
                       project.database, merge_settings(shared, a.settings, project.settings), dict(project.extra))
    ro = any(bool(ch.project.retrieved_only) for ch in chars)
    # what reading the file back checks, so that no project is made that could not be opened
    _shared_settings(shared, file, names)
    out = []
    for i, ch in enumerate(chars):
        validate_links(ch.project.blocks, ch.project.queries, f"$.sequence.characters[{i}].blocks", file)
        _character_settings(ch.project.settings, f"$.characters[{i}].settings", file, names, ch.name)
        out.append(replace(ch, colour=ch.colour.lower(), hidden=bool(ch.hidden),
                           project=replace(ch.project, database=None, retrieved_only=ro, characters=())))
    return Project((), (), (), ro, (), project.database, shared, dict(project.extra), tuple(out))


# ----------------------------------------------------------------------------- the file form


def several_to_dict(project: Project, base_dir=None) -> dict:
    """The document of a project in the characters form (:meth:`Project.to_dict`)."""
    if len(project.characters) == 1 and _is_default(project.characters[0]):
        return with_characters(project, project.characters).to_dict(base_dir)
    d = project._header(base_dir)
    d["sketches"], d["queries"] = [], []
    d["sequence"] = project.sequence()
    d["edits"] = []
    d["settings"] = dict(project.settings)
    chars = []
    for ch in project.characters:
        p = ch.project
        e = {"name": ch.name, "colour": ch.colour, "hidden": bool(ch.hidden),
             "sketches": [dict(s) for s in p.sketches], "queries": [dict(q) for q in p.queries],
             "edits": [dict(x) for x in p.edits], "settings": dict(p.settings)}
        for k, v in p.extra.items():
            e.setdefault(k, v)
        chars.append(e)
    d["characters"] = chars
    for k, v in project.extra.items():
        d.setdefault(k, v)
    return d


def _character_settings(settings, at: str, file: str, names, own: str) -> dict:
    """A character's own settings, checked (placements may be relative); returned as given.

    A shared setting (:data:`SHARED_SETTINGS`, ``scene.meshes`` / ``scene.images``) is refused,
    naming its JSON path: nothing would read it there.

    A placement of a block the character does not have is left to composing (as in the single
    form: the window keeps a placement while its block is edited away).
    """
    c = _Check(file)
    s = dict(c.obj(settings, at))
    for k in SHARED_SETTINGS:
        if k in s:
            c.fail(f"{at}.{k}", f"{k} is shared by every character: state it once in the top-level "
                   f"settings ($.settings.{k})")
    scene = s.get("scene")
    if isinstance(scene, dict):
        for k in SHARED_SCENE_SETTINGS:
            if k in scene:
                c.fail(f"{at}.scene.{k}", f"scene {k} are shared by every character: state them once in the "
                       f"top-level settings ($.settings.scene.{k})")
    rest = s
    if isinstance(scene, dict) and scene.get("placements") is not None:
        validate_placements(scene["placements"], f"{at}.scene.placements", file, names=names, own=own)
        rest = {**s, "scene": {k: v for k, v in scene.items() if k != "placements"}}
    validate_settings(rest, at, file)
    return s


def _shared_settings(settings, file: str, names) -> dict:
    c = _Check(file)
    s = validate_settings(settings, "$.settings", file)
    for k in CHARACTER_SETTINGS:
        if s.get(k) is not None:
            c.fail(f"$.settings.{k}", f"a project with characters states {k} per character "
                   f"($.characters[i].settings.{k})")
    scene = s.get("scene")
    if isinstance(scene, dict) and scene.get("placements"):
        c.fail("$.settings.scene.placements", "a project with characters states placements per character "
               "($.characters[i].settings.scene.placements)")
    if s.get("interactions") is not None:
        validate_interactions(s["interactions"], "$.settings.interactions", file, names)
    return s


def several_from_dict(cls, doc: dict, file: str, database) -> Project:
    """:meth:`Project.from_dict` of a document in the characters form (``database`` already read)."""
    c = _Check(file)
    for key in ("sketches", "queries", "edits"):
        v = doc.get(key, [])
        if c.arr(v, f"$.{key}"):
            c.fail(f"$.{key}", f"holds {len(v):,} entries: a project with characters keeps its {key} in "
                   f"$.characters[i].{key}")
    if "characters" not in doc:
        c.fail("$.characters", "missing: the sequence lists characters ($.sequence.characters), the project none")
    top = c.arr(doc["characters"], "$.characters")
    if not top:
        c.fail("$.characters", "the list is empty: a project holds at least one character")
    if len(top) > MAX_CHARACTERS:
        c.fail("$.characters", f"{len(top):,} characters, more than the {MAX_CHARACTERS:,} a scene may hold")
    seq = validate_sequence(doc.get("sequence", {}), "$.sequence", file)
    if "characters" not in seq:
        c.fail("$.sequence.characters", "missing: the project lists characters ($.characters), its sequence "
               "blocks ($.sequence.blocks)")
    seq_chars = seq["characters"]
    names = []
    for i, e in enumerate(top):
        e = c.obj(e, f"$.characters[{i}]")
        if "name" not in e:
            c.fail(f"$.characters[{i}].name", "missing")
        names.append(validate_name(e["name"], f"$.characters[{i}].name", file))
    check_unique_names(names, lambda i: f"$.characters[{i}].name", file)
    if len(seq_chars) != len(top):
        c.fail("$.sequence.characters", f"lists {len(seq_chars)} characters, $.characters {len(top)}: "
               "both list the same characters in the same order")
    for i, sc in enumerate(seq_chars):
        if sc["name"] != names[i]:
            c.fail(f"$.sequence.characters[{i}].name", f"is {sc['name']!r}, but $.characters[{i}].name is "
                   f"{names[i]!r}: both list the same characters in the same order")
        if sc.get("placements") is not None:
            c.fail(f"$.sequence.characters[{i}].placements", "a project states a character's placements in "
                   f"$.characters[{i}].settings.scene.placements")
    chars = []
    for i, e in enumerate(top):
        at = f"$.characters[{i}]"
        colour = (validate_colour(e["colour"], f"{at}.colour", file) if e.get("colour") is not None
                  else default_colour(i))
        hidden = c.boolean(e.get("hidden", False), f"{at}.hidden")
        sketches = validate_sketches(e.get("sketches", []), f"{at}.sketches", file)
        queries = [validate_query(q, f"{at}.queries[{k}]", file, len(sketches))
                   for k, q in enumerate(c.arr(e.get("queries", []), f"{at}.queries"))]
        blocks = validate_links(seq_chars[i]["blocks"], queries, f"$.sequence.characters[{i}].blocks", file)
        edits = validate_edits(e.get("edits", []), f"{at}.edits", file, queries)
        own = _character_settings(e.get("settings", {}), f"{at}.settings", file, names, names[i])
        extra = {k: v for k, v in e.items() if k not in _CHARACTER_KEYS}
        person = Project(tuple(sketches), tuple(queries), tuple(blocks), seq["retrieved_only"], tuple(edits),
                         None, own, extra)
        seq_extra = {k: v for k, v in seq_chars[i].items() if k not in _SEQUENCE_CHARACTER_KEYS}
        chars.append(Character(names[i], colour, person, hidden, seq_extra))
    shared = _shared_settings(doc.get("settings", {}), file, names)
    from .projectdoc import _KNOWN_KEYS

    extra = {k: v for k, v in doc.items() if k not in _KNOWN_KEYS and k != "characters"}
    project = cls((), (), (), seq["retrieved_only"], (), database, shared, extra, tuple(chars))
    if len(chars) == 1 and _is_default(chars[0]):
        return with_characters(project, chars)
    return project
