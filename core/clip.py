"""A clip mapped onto the canonical skeleton: what importers produce and the database stores."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .skeleton import N_CANONICAL, Motion


@dataclass(frozen=True, eq=False)
class CanonicalClip:
    """One take on the canonical 18-joint skeleton.

    Attributes
    ----------
    positions : float array [F, 18, 3]
        World joint positions in metres, Y up, in ``CANONICAL_NAMES`` order. Row ``i`` is frame
        ``i`` of the source file (0-based, the source's own frame rate).
    fps : float
        Source frame rate.
    source : str
        The path as given to the importer.
    kind : str
        ``"bvh"`` or ``"amc"`` (or ``"starter"`` for the bundled library).
    motion : Motion or None
        The same take as local rotations on a canonical skeleton with this clip's bone
        offsets (for export and blending); its forward kinematics reproduces ``positions``.
    mapping : dict
        Canonical joint name -> source joint name.
    units : str
        Detected source length unit (``"m"``, ``"cm"``, ``"inch"``, ``"cmu"``, ...).
    scale_to_m : float
        Factor that turned source lengths into metres.
    up_axis : str
        Detected source up axis, ``"y"`` or ``"z"``.
    warnings : tuple of str
        Non-fatal problems met while reading (each names the file).
    """

    positions: np.ndarray
    fps: float
    source: str
    kind: str
    motion: Motion | None = None
    mapping: dict = field(default_factory=dict)
    units: str = "m"
    scale_to_m: float = 1.0
    up_axis: str = "y"
    warnings: tuple = ()

    def __post_init__(self):
        pos = np.ascontiguousarray(np.asarray(self.positions, dtype=np.float64))
        if pos.ndim != 3 or pos.shape[1:] != (N_CANONICAL, 3):
            raise ValueError(f"positions must have shape (F, {N_CANONICAL}, 3), got {pos.shape}")
        if pos.shape[0] == 0:
            raise ValueError(f"{self.source}: a clip needs at least one frame")
        pos.setflags(write=False)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "warnings", tuple(self.warnings))

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.fps
