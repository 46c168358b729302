"""Small QObject controllers of the window, each owning one job (the window only wires them).

:mod:`~sketchanim.app.controllers.live_query`
    The live query: the sketch's key poses to the query thread and the answer to the results.
:mod:`~sketchanim.app.controllers.project_controller`
    The window's document: a ``.sketchanim`` project opened, saved, autosaved and recovered.
:mod:`~sketchanim.app.controllers.forensic_controller`
    The project's forensic context and its audit log: calibration, scene, measurements, report.
:mod:`~sketchanim.app.controllers.library_controller`
    The motion library: imports, the CMU download, reloads, the user library.
:mod:`~sketchanim.app.controllers.sketch_pages`
    The key-pose pages on the canvas, and showing how a block was found.
"""
