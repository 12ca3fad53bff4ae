"""Whether the compiled kernels are in Numba's cache, and where that cache is.

Numba compiles each kernel on its first call (tens of seconds for the whole package on a
2-core machine) and keeps the machine code on disk (``cache=True``): next to the source in
``__pycache__`` when the package folder is writable, else in the user's cache folder
(``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``; ``$NUMBA_CACHE_DIR`` when set). A later
process loads it in well under a second.

This module keeps a small marker beside that cache once every kernel has been compiled
(:func:`mark_warm`, written by :func:`qbss_pin.studies.warmup.warm_up`). The marker's name
holds a fingerprint of the kernels' sources and of the Numba and Python versions: an edit to
a kernel, or another Numba, makes the cache cold again, as it makes Numba recompile.

Foundation layer: imports nothing of the package.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import sys
import tempfile
from pathlib import Path

#: The modules that hold every compiled kernel of the package (one per layer), relative to
#: the package folder.
KERNEL_MODULES = (
    "approximation/kernels.py",
    "model/kernels.py",
    "model/spatial_kernels.py",
    "plant/kernels.py",
    "plant/spatial_stage.py",
    "control/kernels.py",
    "control/spatial_kernels.py",
    "simulation/kernels/bdf.py",
    "simulation/kernels/loop.py",
    "simulation/kernels/record.py",
    "simulation/kernels/spatial.py",
    "simulation/kernels/stepping.py",
)

#: Wall time [s] of compiling every kernel on the 2-core machine of the documented figures
#: (``qbss-pin warmup`` on a fresh clone: 33 s, idle, before the spatial plant's kernels,
#: which add about 30 %: 45.7 -> 59.9 s of CPU on a busy host); the cold-cache message
#: quotes it.
COMPILE_ESTIMATE_S = 50.0

_PACKAGE = Path(__file__).resolve().parents[1]
_announced = False


@functools.cache
def fingerprint() -> str:
    """A digest of the kernels' sources and of the Numba, Python and machine they run on."""
    import numba

    digest = hashlib.sha256()
    for name in KERNEL_MODULES:
        digest.update(name.encode())
        digest.update((_PACKAGE / name).read_bytes())
    for part in (numba.__version__, sys.version, platform.machine()):
        digest.update(part.encode())
    return digest.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


@functools.cache
def cache_folder() -> Path:
    """Where Numba keeps this package's compiled kernels (and this module its marker).

    ``$NUMBA_CACHE_DIR`` when set; else the package's ``__pycache__`` when it is writable
    (a source checkout, a user's own environment); else the user's cache folder, as for a
    read-only installation.
    """
    configured = os.environ.get("NUMBA_CACHE_DIR")
    if configured:
        return Path(configured)
    in_tree = _PACKAGE / "__pycache__"
    if _writable(in_tree):
        return in_tree
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "numba"


def _marker() -> Path:
    return cache_folder() / f"qbss_pin-kernels-{fingerprint()}.warm"


def is_warm() -> bool:
    """Whether every kernel was compiled and cached for these sources and this Numba."""
    try:
        return _marker().is_file()
    except OSError:  # pragma: no cover - an unreadable cache folder
        return False


def mark_warm(seconds: float) -> None:
    """Record that every kernel is cached (after a complete warm-up of ``seconds`` [s])."""
    marker = _marker()
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(f"{seconds:.1f}\n", encoding="utf-8")
    except OSError:  # pragma: no cover - nowhere to write: the next process compiles again
        pass


def cold_cache_message() -> str:
    """The one line printed before the kernels are compiled for the first time."""
    return (
        f"qbss_pin: compiling the numerical kernels once, about {COMPILE_ESTIMATE_S:.0f} s on a "
        f"2-core machine (cached in {cache_folder()}; `qbss-pin warmup` does it ahead of time)"
    )


def announce_if_cold(show: bool = True) -> bool:
    """Print :func:`cold_cache_message` on stderr once per process if the cache is cold.

    Args:
        show: Print it; ``False`` only notes that it was said (a caller with its own line).

    Returns:
        Whether the cache is cold.
    """
    global _announced
    if is_warm():
        return False
    if not _announced:
        _announced = True
        if show:
            print(cold_cache_message(), file=sys.stderr, flush=True)
    return True
