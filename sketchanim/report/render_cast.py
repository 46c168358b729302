"""Images of a scene of several characters for the report: scene frames with everyone, each
in its colour (pyvista, off screen), and the plots of every character and interaction.

pyvista and matplotlib are imported by the functions that draw (:mod:`.render`, :mod:`.plots`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from sketchanim.core.cast import ComposedCast, Interaction

from .interactions import plot_interaction
from .plots import plot_scores, plot_speeds
from .render import (
    _add,
    _camera_position,
    _ensure_offscreen,
    _figure,
    _joint_balls,
    _scene_plotter,
    _snapshot,
    camera_above_floor,
)

__all__ = ["cast_images", "render_scene_frames", "scene_frame_choice"]


def _rgb(colour: str) -> tuple[float, float, float]:
    """``"#rrggbb"`` as RGB in [0, 1] (grey for anything else)."""
    try:
        c = str(colour).lstrip("#")
        return tuple(int(c[i:i + 2], 16) / 255.0 for i in (0, 2, 4)) if len(c) == 6 else (0.3, 0.3, 0.3)
    except ValueError:
        return (0.3, 0.3, 0.3)


def scene_frame_choice(cast: ComposedCast, interactions: Sequence[Interaction], limit: int = 6) -> list[int]:
    """Scene frames worth showing: every interaction's closest approach, then the first and last
    scene frames, at most ``limit``, in order."""
    frames: list[int] = []
    for it in interactions:
        if np.isfinite(it.distance).any():
            frames.append(int(np.nanargmin(it.distance)))
    frames += [0, cast.n_frames - 1]
    return sorted(dict.fromkeys(f for f in frames if 0 <= f < cast.n_frames))[: max(1, int(limit))]


def render_scene_frames(cast: ComposedCast, frames: Sequence[int], *, scene=None, camera: Mapping | None = None,
                        size=(480, 360)) -> list[bytes]:
    """PNG images of scene ``frames`` of ``cast``: every character in the scene at that time as
    a stick figure in its colour, on a ground grid (1 m squares) with the scene's images and
    meshes; the camera (``azimuth_deg``, ``elevation_deg``, mirrored above the floor as for the
    key frames) looks at the middle of the characters from far enough to see them all."""
    camera = camera_above_floor(camera)["used"]
    _ensure_offscreen()
    times = cast.times()
    poses = {m.name: cast.positions_at(m.name, times[list(frames)]) for m in cast.members}
    roots = np.concatenate([m.composed.positions[:, 0][:, [0, 2]] for m in cast.members])
    bounds = np.array([roots.min(axis=0), roots.max(axis=0)])
    out = []
    pl = _scene_plotter(scene, bounds, size)
    try:
        for n, f in enumerate(frames):
            actors, present = [], []
            for m in cast.members:
                pos = poses[m.name][n]
                if not np.isfinite(pos).all():
                    continue
                present.append(pos)
                rgb = _rgb(m.colour)
                for g, mesh in _figure(pos).items():
                    # left side lighter, right side darker: the sides stay legible in one colour
                    shade = 1.25 if g == "l_" else 0.75 if g == "r_" else 1.0
                    actors.append(_add(pl, mesh, color=tuple(min(1.0, c * shade) for c in rgb), smooth_shading=True))
                actors.append(_joint_balls(pl, pos, 0.03))
            if present:
                allpos = np.concatenate(present)
                target = allpos[:, :].mean(axis=0)
                target[1] = 0.5 * (allpos[:, 1].max() + min(0.0, allpos[:, 1].min()))
                spread = float(np.ptp(allpos[:, [0, 2]], axis=0).max())
            else:
                target, spread = np.zeros(3), 0.0
            pl.camera_position = _camera_position(target, {**camera, "distance_m": max(5.0, 2.2 * spread + 3.0)}, 5.0)
            out.append(_snapshot(pl, actors))
    finally:
        pl.close()
    return out


def cast_images(doc: dict, cast: ComposedCast, interactions: Sequence[Interaction], *, scene=None,
                camera: Mapping | None = None, size=(480, 360), max_frames: int = 6) -> dict[str, bytes]:
    """The page's images: ``"interaction:<n>"`` (plot of interaction n, 0-based), ``"speeds:<k>"``
    and ``"scores:<k>"`` (character k's joint speeds and its blocks' match scores) and
    ``"scene:<f>"`` (scene frame f rendered with everyone)."""
    images: dict[str, bytes] = {}
    for n, it in enumerate(interactions):
        images[f"interaction:{n}"] = plot_interaction(it, cast.fps)
    for k, c in enumerate(doc["characters"]):
        composed = cast.member(c["name"]).composed
        mine = [f for f in doc.get("flags") or [] if f.get("character") == c["name"]]
        images[f"speeds:{k}"] = plot_speeds(composed.positions, composed.fps, composed.provenance.kind, mine)
        images[f"scores:{k}"] = plot_scores([b for b in doc.get("blocks") or [] if b.get("character") == c["name"]])
    frames = scene_frame_choice(cast, interactions, max_frames)
    for f, png in zip(frames, render_scene_frames(cast, frames, scene=scene, camera=camera, size=size)):
        images[f"scene:{f}"] = png
    return images
