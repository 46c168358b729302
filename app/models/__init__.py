"""Qt-free models behind the application's widgets (psygnal events, no Qt imports)."""

from sketchanim.app.models.sketch_model import (
    BODY_ROLES,
    CURVE_ROLES,
    SLOT_LABELS,
    SketchModel,
    SketchModelError,
    Stroke,
    bones_of,
    reconstruct_pose,
)

__all__ = [
    "BODY_ROLES",
    "CURVE_ROLES",
    "SLOT_LABELS",
    "SketchModel",
    "SketchModelError",
    "Stroke",
    "bones_of",
    "reconstruct_pose",
]
