"""sketchanim: sketch a stick figure, retrieve motion capture that contains the pose."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("sketchanim")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"
