"""2D pose reconstruction from a stick-figure sketch, and motion / rotation curve features.

Yoo et al. 2013, section 4.2 and 5.3. The sketch is six body strokes in the fixed order
spine, head, arm, arm, leg, leg (plus optional ``motion`` and ``rotation`` strokes), in image
pixels with y DOWN. :func:`reconstruct` turns them into joint positions of the canonical
skeleton (``CANONICAL_NAMES``), with left/right unknown (``lr_known=False``): the first arm
stroke is labelled ``l_`` and the second ``r_`` only as a grouping.

This module is the public entry point; the code lives in three modules:

- :mod:`sketchanim.core.sketch_types`: :class:`Sketch`, :class:`Stroke`, :class:`SketchPose`,
  :class:`StrokeReport`, :class:`SketchError` and the stroke roles;
- :mod:`sketchanim.core.sketch_reconstruct`: :func:`reconstruct` and its thresholds (how each
  joint is found is described there);
- :mod:`sketchanim.core.sketch_curves`: :class:`MotionCurve`, :class:`RotationCurve` and the
  curve features (feature frame, monotone blocks, tangent and curvature samples).
"""

from __future__ import annotations

from .sketch_curves import (
    DIRECTION_NAMES,
    DOWN_LEFT,
    DOWN_RIGHT,
    UP_LEFT,
    UP_RIGHT,
    MotionCurve,
    RotationCurve,
    block_features,
    curve_frame,
    monotone_blocks,
    motion_curve,
    motion_curve_features,
    nearest_joint,
    rotation_curve,
    to_frame,
)
from .sketch_reconstruct import (
    ALONG_SPINE_WEIGHT,
    ANCHOR_RADIUS,
    CORNER_MIN_DEG,
    DEFAULT_SHOULDER_DIST,
    MIN_SPINE_PX,
    SHOULDER_MAX_DIST,
    SHOULDER_MAX_FRACTION,
    SOFT_BEND_DEG,
    SOFT_BEND_MIN,
    reconstruct,
)
from .sketch_types import (
    BODY_ORDER,
    CURVE_ROLES,
    POSE2D_JOINTS,
    ROLES,
    Sketch,
    SketchError,
    SketchPose,
    Stroke,
    StrokeReport,
)

__all__ = [
    "ALONG_SPINE_WEIGHT",
    "ANCHOR_RADIUS",
    "BODY_ORDER",
    "CORNER_MIN_DEG",
    "CURVE_ROLES",
    "DEFAULT_SHOULDER_DIST",
    "DIRECTION_NAMES",
    "DOWN_LEFT",
    "DOWN_RIGHT",
    "MIN_SPINE_PX",
    "MotionCurve",
    "POSE2D_JOINTS",
    "ROLES",
    "RotationCurve",
    "SHOULDER_MAX_DIST",
    "SHOULDER_MAX_FRACTION",
    "SOFT_BEND_DEG",
    "SOFT_BEND_MIN",
    "Sketch",
    "SketchError",
    "SketchPose",
    "Stroke",
    "StrokeReport",
    "UP_LEFT",
    "UP_RIGHT",
    "block_features",
    "curve_frame",
    "monotone_blocks",
    "motion_curve",
    "motion_curve_features",
    "nearest_joint",
    "reconstruct",
    "rotation_curve",
    "to_frame",
]
