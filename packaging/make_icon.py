"""Draw the application icon (a stick figure on a rounded square) and write assets/icon.png and .ico.

Run from the repository root: ``QT_QPA_PLATFORM=offscreen python packaging/make_icon.py``.
The outputs are committed; rerun only to change the drawing. Qt draws the figure (antialiased),
Pillow writes the multi-resolution Windows ``.ico`` from the 256 px image.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIZE = 256

# Joint positions of the drawn figure in a 0..1 box (x right, y down): a walking, waving pose.
JOINTS = {
    "head": (0.50, 0.20), "neck": (0.50, 0.31), "pelvis": (0.50, 0.58),
    "l_elbow": (0.68, 0.33), "l_hand": (0.74, 0.17),      # raised, waving
    "r_elbow": (0.35, 0.46), "r_hand": (0.30, 0.59),
    "l_knee": (0.60, 0.72), "l_foot": (0.66, 0.87),
    "r_knee": (0.44, 0.73), "r_foot": (0.34, 0.86),
}
BONES = [("neck", "pelvis"), ("neck", "l_elbow"), ("l_elbow", "l_hand"), ("neck", "r_elbow"),
         ("r_elbow", "r_hand"), ("pelvis", "l_knee"), ("l_knee", "l_foot"), ("pelvis", "r_knee"),
         ("r_knee", "r_foot")]


def draw(size: int = SIZE):
    """The icon as a ``QImage`` (ARGB32, ``size`` x ``size`` pixels, transparent corners)."""
    from PyQt6.QtCore import QPointF, QRectF, Qt
    from PyQt6.QtGui import QBrush, QColor, QImage, QPainter, QPen

    img = QImage(size, size, QImage.Format.Format_ARGB32)
    img.fill(Qt.GlobalColor.transparent)
    p = QPainter(img)
    p.setRenderHint(QPainter.RenderHint.Antialiasing)
    m = size * 0.04
    p.setPen(Qt.PenStyle.NoPen)
    p.setBrush(QBrush(QColor("#2b5d8a")))
    p.drawRoundedRect(QRectF(m, m, size - 2 * m, size - 2 * m), size * 0.18, size * 0.18)

    def pt(name):
        x, y = JOINTS[name]
        return QPointF(x * size, y * size)

    pen = QPen(QColor("#fdf6e3"), size * 0.055, Qt.PenStyle.SolidLine, Qt.PenCapStyle.RoundCap,
               Qt.PenJoinStyle.RoundJoin)
    p.setPen(pen)
    for a, b in BONES:
        p.drawLine(pt(a), pt(b))
    p.setBrush(QBrush(QColor("#fdf6e3")))
    r = size * 0.075
    p.drawEllipse(pt("head"), r, r)
    # A pen stroke under the feet: the sketching the app is about.
    p.setPen(QPen(QColor("#f0a030"), size * 0.03, Qt.PenStyle.SolidLine, Qt.PenCapStyle.RoundCap))
    p.drawLine(QPointF(0.22 * size, 0.92 * size), QPointF(0.78 * size, 0.92 * size))
    p.end()
    return img


def main() -> int:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PIL import Image
    from PyQt6.QtGui import QGuiApplication

    app = QGuiApplication.instance() or QGuiApplication(sys.argv[:1])  # noqa: F841 - needed for fonts/paint
    png = ROOT / "assets" / "icon.png"
    if not draw().save(str(png), "PNG"):
        print(f"cannot write {png}", file=sys.stderr)
        return 1
    Image.open(png).save(ROOT / "assets" / "icon.ico", sizes=[(16, 16), (32, 32), (48, 48), (64, 64), (128, 128), (256, 256)])
    print(f"wrote {png} ({png.stat().st_size} bytes) and icon.ico ({(ROOT / 'assets' / 'icon.ico').stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
