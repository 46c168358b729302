"""The welcome strip shown on the first start, over the bundled starter library."""

from __future__ import annotations

from PyQt6.QtWidgets import QFrame, QHBoxLayout, QLabel, QPushButton, QWidget

__all__ = ["FirstRunBanner"]


class FirstRunBanner(QFrame):
    """A yellow strip: what the starter library is, and buttons to import or download motion.

    Parameters
    ----------
    n_clips : int
        Motions in the starter library (named in the text).

    Attributes
    ----------
    import_button, download_button : QPushButton
        Connected by the window; "Dismiss" hides the strip.
    """

    def __init__(self, n_clips: int, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("first_run_banner")
        self.setStyleSheet("#first_run_banner { background: #fff4d6; border-bottom: 1px solid #d9b860; }")
        text = QLabel("Welcome to sketchanim. You are sketching against the bundled starter library "
                      f"({n_clips} short keyframed motions). Import your own motion capture "
                      "(BVH, ASF/AMC) or download the CMU collection for real results.", self)
        text.setWordWrap(True)
        self.import_button = QPushButton("Import folder...", self)
        self.download_button = QPushButton("Download CMU collection", self)
        close = QPushButton("Dismiss", self)
        close.clicked.connect(self.hide)
        lay = QHBoxLayout(self)
        lay.addWidget(text, 1)
        for b in (self.import_button, self.download_button, close):
            lay.addWidget(b)
