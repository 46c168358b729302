"""The cast controller's scene: placements relative to another character, composing every
character and giving the views what changed.

:class:`CastScene` is a part of :class:`~sketchanim.app.controllers.cast_controller.CastController`
(its ``slots``, ``model`` and window ``w`` are the controller's): a placement stated relative to
another character is resolved, each time the scene is composed, with
:func:`sketchanim.core.cast.relative_pose` against the other character's root at the placed
block's start (anchors composed first); :meth:`CastScene.recompose` composes the characters that
are not selected with the selected one's clip motions, their own calibration and placements,
and the timeline, the animation and the interaction panel are given only what changed.
:meth:`CastScene.place_from_photo` places another character where the Sketch view over the
photo fits it to its own sketched figure (an absolute placement of its block there).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

from sketchanim.app.controllers.project_controller import canvas_pages
from sketchanim.app.models.sketch_pose import reconstruct_pose
from sketchanim.core import quat
from sketchanim.core.cast import (
    CastError,
    CastMember,
    ComposedCast,
    relative_pose,
    root_pose,
)
from sketchanim.core.timeline import TimelineError
from sketchanim.storage.scene import Placement, compose_in_context

log = logging.getLogger("sketchanim.app")

__all__ = ["CastScene"]


def _same(a, b) -> bool:
    """Whether ``a`` and ``b`` hold the same things: sequences item by item, everything else
    equal when it is a plain value (str, number, None, dict of them), identical otherwise."""
    if a is b:
        return True
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(v, b[k]) for k, v in a.items())
    if isinstance(a, CastMember) and isinstance(b, CastMember):
        return a.name == b.name and a.colour == b.colour and a.composed is b.composed and a.start_s == b.start_s
    return isinstance(a, (str, int, float, type(None))) and type(a) is type(b) and a == b


class CastScene:
    """Relative placements, the composition of every character and the views (see the module docstring)."""

    # -- placements relative to another character -----------------------------------------------

    def selected_block(self) -> int:
        sel = getattr(self.w.timeline_view, "selected", None)
        return sel if isinstance(sel, int) and sel >= 0 else 0

    def n_blocks(self) -> int:
        return len(self.w.sequence)

    def place_relative(self, block: int, other: str, distance_m: float, bearing_deg: float = 0.0,
                       facing: str = "toward") -> bool:
        """Place the selected character's block ``block`` relative to character ``other``
        (FORMATS.md ``relative_to``: ``distance_m`` from its root, ``bearing_deg`` from its
        facing, ``facing`` one of :data:`~sketchanim.core.cast.FACINGS`), resolved at the
        block's start. False (and a message) when refused."""
        me = self.model.current.name
        try:
            if not 0 <= int(block) < len(self.w.sequence):
                raise CastError(f"{me} has no block {int(block) + 1} (it has {len(self.w.sequence)})")
            if other == me or other not in self.model.names:
                raise CastError(f"place {me} relative to another character of the scene, not {other!r}")
            rel = {"character": other, "distance_m": float(distance_m), "bearing_deg": float(bearing_deg),
                   "facing": str(facing)}
            relative_pose((0.0, 0.0, 0.0), rel["distance_m"], rel["bearing_deg"], rel["facing"])  # checks the values
            slot = self.slots[self.model.selected]
            if self._depends_on(other, me):
                raise CastError(f"{other} is placed relative to {me}: placing {me} relative to {other} is a cycle")
            old = slot.relative.get(int(block))
            slot.relative[int(block)] = rel
            if not self._resolve_selected():
                if old is None:
                    slot.relative.pop(int(block))
                else:
                    slot.relative[int(block)] = old
                return False
        except CastError as exc:
            self.message.emit(str(exc), 10000)
            return False
        self.w.forensic_ctl.record("scene.place_relative", {"block": int(block), "relative_to": rel})
        self.w.project_ctl.mark_dirty()
        self.message.emit(f"{me} block {int(block) + 1}: {rel['distance_m']:g} m from {other}, facing {facing}", 8000)
        return True

    def place_from_photo(self, i: int) -> bool:
        """Place character ``i`` where the Sketch view over the photo draws it: its block under
        the playhead (at the scene time of the view's frame) gets an absolute placement
        (``settings.scene.placements`` of that character, replacing any placement of that block,
        relative ones too) at its root at that block's first frame moved (and turned) by the fit
        of ``i`` to its own sketched figure (``animation.photo_view.fits``, see
        :meth:`~sketchanim.app.animation_cast.AnimationCast.fit_others`). The scene is
        composed again, so the views, the export and the report have it there. False (and a
        message) when refused: the selected character (its fit is the camera), no Sketch view
        over the photo, no fit of ``i`` (no sketch, not in the scene), nothing composed.
        Edit > Undo takes it back (:class:`~sketchanim.app.controllers.cast_history.CastHistory`,
        through :class:`~sketchanim.app.controllers.cast_controller.CastController`); placing it
        again, or :meth:`place_relative`, replaces it."""
        a = self.w.animation
        pv_ = getattr(a, "photo_view", None)
        try:
            if not 0 <= int(i) < len(self.model):
                raise CastError(f"there is no character {int(i) + 1}")
            i = int(i)
            name = self.model.names[i]
            if i == self.model.selected:
                raise CastError(f"{name} is the character the photo's camera is fitted to; select another one "
                                "to place it by its sketch")
            if pv_ is None:
                raise CastError(f"place {name} from the photo: open the Sketch view over the sketch's photo first")
            fit = pv_.fits.get(name)
            if fit is None:
                raise CastError(f"{name} has no fit to its own sketched figure in this view "
                                "(no sketch, or not in the scene at this time)")
            slot, composed = self.slots[i], self.slots[i].composed
            if composed is None or slot.project is None:
                raise CastError(f"{name} has nothing composed to place")
            t = a.scene_time(pv_.frame)
            lay = composed.layout
            f = (t - float(composed.timeline.start)) * composed.fps
            block = min(lay.order, key=lambda k: (0 if lay.first[k] <= f <= lay.first[k] + lay.count[k] - 1 else
                                                  min(abs(f - lay.first[k]), abs(f - lay.first[k] - lay.count[k] + 1)),
                                                  -lay.first[k]))
            first = int(lay.first[block])
            root = composed.positions[first, 0]
            moved = fit.apply(root)
            facing = (math.degrees(float(quat.yaw(composed.motion.rotations[first, 0]))) + fit.turn_deg + 180.0) \
                % 360.0 - 180.0
            placement = {"block": int(block), "position": [float(moved[0]), float(moved[2])],
                         "facing_deg": float(facing)}
        except CastError as exc:
            self.message.emit(str(exc), 10000)
            return False
        slot.relative.pop(block, None)
        settings = dict(slot.project.settings)
        scene = dict(settings.get("scene") or {})
        scene["placements"] = [p for p in scene.get("placements") or []
                               if not (isinstance(p, dict) and int(p.get("block", -1)) == block)] + [placement]
        settings["scene"] = scene
        slot.project = replace(slot.project, settings=settings)
        self._store_placements(i)
        self.w.forensic_ctl.record("scene.place_from_photo", {
            "placed": name, "block": int(block), "position": placement["position"],
            "facing_deg": placement["facing_deg"], "rms_before_px": fit.rms_before, "rms_after_px": fit.rms_after})
        self.w.project_ctl.mark_dirty()
        pv_.fits.pop(name, None)  # composed there now: drawn as composed
        self.recompose()
        self.message.emit(f"{name} block {block + 1} placed where the photo shows it: "
                          f"({placement['position'][0]:.2f}, {placement['position'][1]:.2f}) m, facing "
                          f"{placement['facing_deg']:.0f} deg ({fit.rms_before:.1f} -> {fit.rms_after:.1f} px RMS)",
                          8000)
        return True

    def _depends_on(self, name: str, target: str, seen=None) -> bool:
        """Whether character ``name``'s placements lead (through relative ones) to ``target``."""
        seen = set() if seen is None else seen
        if name in seen:
            return False
        seen.add(name)
        i = self.model.index(name)
        for rel in self.slots[i].relative.values():
            o = rel.get("character")
            if o == target or self._depends_on(o, target, seen):
                return True
        return False

    def _resolve(self, i: int, timeline, members: dict, relative: dict | None = None) -> list[dict]:
        """Character ``i``'s relative placements (or those of ``relative``: block ->
        ``relative_to``) as absolute placement dicts (anchors in ``members``: name -> CastMember)."""
        out = []
        for block, rel in sorted((self.slots[i].relative if relative is None else relative).items()):
            other = rel.get("character")
            if other not in members:
                raise CastError(f"{self.model.names[i]} block {block + 1} is placed relative to {other}, "
                                f"which has nothing composed")
            if not 0 <= block < len(timeline):
                raise CastError(f"{self.model.names[i]}: a placement of block {block + 1}, which it does not have")
            t = float(timeline.blocks[block].start)
            anchor = root_pose(ComposedCast((members[other],)), other, t)
            (x, z), facing = relative_pose(anchor, float(rel["distance_m"]), float(rel.get("bearing_deg", 0.0)),
                                           str(rel.get("facing", "toward")))
            out.append({"block": block, "position": [x, z], "facing_deg": facing})
        return out

    def _resolve_selected(self) -> bool:
        """Resolve the selected character's relative placements against the others now and put
        them into the forensic context (which recomposes the animation); False when refused."""
        sel = self.model.selected
        slot = self.slots[sel]
        members = {}
        for j, name in enumerate(self.model.names):
            if j != sel and self.slots[j].composed is not None:
                members[name] = self._member(j, self.slots[j].composed)
        try:
            resolved = self._resolve(sel, self.w.sequence.timeline, members)
        except CastError as exc:
            self.message.emit(str(exc), 10000)
            return False
        f = self.w.forensic_ctl
        keep = tuple(p for p in f.scene_context.placements if p.block not in slot.relative)
        new = tuple(sorted(keep + tuple(Placement(p["block"], p["position"], p["facing_deg"]) for p in resolved),
                           key=lambda p: p.block))
        if new != f.scene_context.placements:
            f.scene_context = replace(f.scene_context, placements=new)
            f.changed.emit(False)
        return True

    # -- composition ------------------------------------------------------------------------------

    def _member(self, i: int, composed) -> CastMember:
        c = self.model.characters[i]
        return CastMember(c.name, c.colour, composed, float(composed.timeline.start))

    def recompose(self) -> None:
        """Compose every other character that needs it (anchors first; the selected one is the
        animation's), then :attr:`cast_changed`."""
        if self._composing:
            return
        self._composing = True
        try:
            self._compose_others()
        finally:
            self._composing = False
        self._publish()

    def _compose_others(self) -> None:
        sel = self.model.selected
        names = self.model.names
        members: dict[str, CastMember] = {}
        pending = list(range(len(names)))
        motions = self.w.animation.motions
        while pending:
            ready = [i for i in pending
                     if all(r.get("character") in members or r.get("character") not in names
                            for r in self.slots[i].relative.values())]
            if not ready:  # a cycle (refused when placing; a hand-edited file may hold one)
                for i in pending:
                    self.slots[i].error = "its placements relative to other characters form a cycle"
                return
            for i in ready:
                pending.remove(i)
                slot = self.slots[i]
                if i == sel:
                    if slot.relative:
                        self._resolve_selected()  # may recompose the animation (then we run again)
                    composed = self.w.animation.composed
                else:
                    composed = self._compose_slot(i, motions, members)
                if composed is not None:
                    members[names[i]] = self._member(i, composed)

    def _compose_slot(self, i: int, motions, members):
        slot = self.slots[i]
        timeline = self.timeline_of(i)
        if not len(timeline):
            slot.composed, slot.inputs, slot.error = None, None, None
            return None
        try:
            absolute = self._absolute_of(slot)
            settings = {"scene": {"placements": absolute + self._resolve(i, timeline, members)}}
            if slot.project.settings.get("calibration"):
                settings["calibration"] = slot.project.settings["calibration"]
        except CastError as exc:
            slot.composed, slot.error = None, str(exc)
            return None
        inputs = (timeline, settings, motions.bone_lengths)
        if slot.inputs is not None and slot.inputs == inputs and slot.composed is not None:
            return slot.composed
        try:
            slot.composed = compose_in_context(timeline, motions, settings, cache=motions.cache)
            slot.error = None
        except (TimelineError, KeyError, ValueError) as exc:
            slot.composed, slot.error = None, f"{self.model.names[i]} cannot be composed: {exc}"
            log.warning("%s", slot.error)
        slot.inputs = inputs
        return slot.composed

    def full_cast(self) -> ComposedCast | None:
        """Every character with a composition, hidden ones too (what is exported)."""
        return self._build_cast(shown_only=False)

    def _joints_of(self, i: int) -> dict | None:
        """Character ``i``'s sketched joints on its shown canvas page (None: none sketched)."""
        slot = self.slots[i]
        if slot.joints is None and slot.project is not None:
            pages, current = canvas_pages(slot.project)
            slot.joints = dict(reconstruct_pose(pages[current].get("strokes", []))[0] or {}) if pages else {}
        return slot.joints or None

    def _build_cast(self, shown_only: bool = True) -> ComposedCast | None:
        members = tuple(self._member(i, c) for i in range(len(self.model))
                        if (self.model.visible(i) or not shown_only) and (c := self.composed_of(i)) is not None)
        if shown_only and self._cast is not None and _same(self._cast.members, members):
            return self._cast  # the same compositions: the same cast (the views skip it, measures are kept)
        return ComposedCast(members) if members else None

    def _publish(self) -> None:
        self._stale = True
        self._update_views()
        self.cast_changed.emit()

    def _update_views(self) -> None:
        """Give the timeline, the animation and the interaction panel every character, each only when what it shows changed: a composition of the selected
        character (every edit of its timeline) recomposes nothing else, so with one character
        nothing is redrawn here, and with several only the views whose input differs."""
        w = self.w
        several = self.model.several
        tracks = [(c.name, c.colour, self.timeline_of(i)) for i, c in enumerate(self.model.characters)]
        self._push("tracks", (tracks if several else [], self.model.selected), w.timeline_view.set_cast_tracks)
        inter = self.interactions() if several else ()
        self._push("contacts", ([(c.start_s, c.end_s) for it in inter for c in it.contacts],),
                   w.timeline_view.set_contacts)
        cast = self.scene_cast()
        me = self.model.current
        others = [] if cast is None or not several else [
            (m.name, m.colour, m.composed.positions, m.start_s, m.fps, self._joints_of(self.model.index(m.name)))
            for m in cast.members if m.name != me.name]
        self._push("others", (others,), w.animation.set_others)
        self._push("selected", (me.name, me.colour) if several else (None, None), w.animation.set_selected_character)
        self._push("cast", (cast if several else None,), w.interaction_panel.set_cast)

    def _push(self, view: str, args: tuple, setter) -> None:
        """``setter(*args)`` unless ``args`` are what ``view`` was last given (arrays,
        timelines and compositions compared by identity: they are never changed in place)."""
        last = self._pushed.get(view)
        if last is not None and _same(last, args):
            return
        self._pushed[view] = args
        setter(*args)
