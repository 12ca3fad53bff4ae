"""Byte-compiling the package's modules once, as pip does when it installs a wheel.

Python compiles a module's source on every import unless it finds the module's ``.pyc``
in ``__pycache__``. pip writes those when it installs a wheel; an editable install (``make
install``, ``pip install -e``) has none until an import writes them, and none ever where
imports may not write (``PYTHONDONTWRITEBYTECODE=1``, a read-only checkout): each
``qbss-pin`` process then compiled the whole package again, 0.15 s of its start on the
2-core machine of the documented figures. :func:`compile_package` writes the missing or
stale ones (``qbss-pin warmup`` calls it); a later source edit makes that module's file
stale, and Python then compiles that module alone, as always.

Foundation layer: imports nothing of the package.
"""

from __future__ import annotations

import importlib.util
import os
import py_compile
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parents[1]


def stale_modules(folder: Path = _PACKAGE) -> list[Path]:
    """The ``.py`` files under ``folder`` whose ``.pyc`` is missing or older than them."""
    stale = []
    for path in sorted(folder.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        cached = Path(importlib.util.cache_from_source(str(path)))
        try:
            fresh = cached.stat().st_mtime_ns >= path.stat().st_mtime_ns
        except OSError:
            fresh = False
        if not fresh:
            stale.append(path)
    return stale


def compile_package(folder: Path = _PACKAGE) -> int:
    """Write the ``.pyc`` of every module under ``folder`` that lacks a fresh one.

    Nothing happens where ``folder`` may not be written (a system-wide installation: pip
    compiled it there), and a module that does not compile is left to its import, which
    reports the error where it is used.

    Args:
        folder: The package folder (default: this installation's ``qbss_pin``).

    Returns:
        How many modules were compiled now (0 when every one was fresh).
    """
    if not os.access(folder, os.W_OK):
        return 0
    compiled = 0
    for path in stale_modules(folder):
        try:
            py_compile.compile(str(path), doraise=True)
        except (py_compile.PyCompileError, OSError):
            continue
        compiled += 1
    return compiled
