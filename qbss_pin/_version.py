"""The installed version of qbss_pin (foundation layer: imports nothing of the package)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("qbss_pin")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+source"
