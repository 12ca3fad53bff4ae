"""Locate the URDF files shipped with qbss_pin.

The repository keeps them in ``urdf/`` at its top level; the wheel installs the same
files as the package data ``qbss_pin/urdf`` (``pyproject.toml`` maps one onto the other),
so both a source checkout and a non-editable install find them here.
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

from qbss_pin.errors import ParameterError


@functools.cache  # the package does not move while it runs (3 ms a call after a fork)
def urdf_directory() -> Path:
    """Return the folder holding the shipped URDF files."""
    installed = Path(str(resources.files("qbss_pin.model"))) / "urdf"
    if installed.is_dir():
        return installed
    return Path(__file__).resolve().parents[2] / "urdf"


def shipped_urdfs() -> list[str]:
    """Return the names of the shipped URDF files (e.g. ``"arm_left.urdf"``)."""
    return sorted(p.name for p in urdf_directory().glob("*.urdf"))


def urdf_path(name: str) -> Path:
    """Return the path of a shipped URDF file.

    Args:
        name: File name, with or without the ``.urdf`` suffix.

    Raises:
        ParameterError: No shipped URDF has that name; the message lists those that exist.
    """
    file_name = name if name.endswith(".urdf") else f"{name}.urdf"
    path = urdf_directory() / file_name
    if not path.is_file():
        raise ParameterError(
            f"no shipped URDF named {name!r}; shipped URDFs: {', '.join(shipped_urdfs())}"
        )
    return path
