"""``sketchanim`` with no arguments: the application window.

Opens the user's database (:func:`sketchanim.storage.db.default_path`, ``$SKETCHANIM_DB``) when
it holds clips, else the bundled starter library (built on first start into the data folder,
``$SKETCHANIM_DATA_DIR``), with a first-run banner offering to import or download motion.
"""

from __future__ import annotations

import argparse
import logging
import sys
import traceback
from importlib import resources

from PyQt6.QtGui import QIcon
from PyQt6.QtWidgets import QApplication, QMessageBox

from sketchanim.app.main_window import APPLICATION, ORGANISATION, MainWindow, setup_logging
from sketchanim.storage.library import Library, LibraryError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", default=None, help="database file (default: the user's, else the starter library)")


def run(args: argparse.Namespace) -> int:
    return run_app(db=args.db)


def _icon():
    """The application icon from the installed assets (also inside the PyInstaller bundle)."""
    return QIcon(str(resources.files("sketchanim.assets") / "icon.png"))


def run_app(argv: list[str] | None = None, db=None) -> int:
    """Open the window and run the Qt event loop; returns the exit code."""
    log_path = setup_logging()
    log = logging.getLogger("sketchanim.app")
    app = QApplication.instance() or QApplication([sys.argv[0]] + list(argv or []))
    app.setOrganizationName(ORGANISATION)
    app.setApplicationName(APPLICATION)
    app.setWindowIcon(_icon())
    try:
        library, choice = Library.open_default(db)
    except (LibraryError, OSError, ValueError) as exc:
        log.error("cannot open the library:\n%s", traceback.format_exc())
        QMessageBox.critical(None, "sketchanim", f"Cannot open the motion library:\n{exc}\n\nDetails: {log_path}")
        return 1
    win = MainWindow(library, choice=choice)

    def excepthook(kind, value, tb):  # errors in slots reach the user, not a terminal traceback
        win.report_error(f"Unexpected error: {kind.__name__}: {value} (details in {log_path})",
                         "".join(traceback.format_exception(kind, value, tb)))

    sys.excepthook = excepthook
    win.show()
    log.info("window opened on %s (%d clips)", library.path, library.n_clips)
    return int(app.exec())
