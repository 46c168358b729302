"""Data files installed with sketchanim (the starter motion library under ``starter/``).

Read them with :mod:`importlib.resources` (``files("sketchanim.assets") / "starter"``) so that
they are found in a source checkout, an installed wheel and a frozen application alike.
"""
