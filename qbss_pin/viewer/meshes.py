"""Robot meshes for Meshcat: STL copies with their normals repaired, and where they are kept.

The collision meshes of the UR robots in example-robot-data are binary STL files whose facet
normals are all zero; three.js' STL loader uses the stored normals, so Meshcat draws those
meshes black. :func:`with_stl_normals` points a geometry model at copies of such files with
the normals recomputed from the vertices (same size), written once to
:func:`mesh_cache_directory`.

Why collision meshes by default (the cell key ``meshes``): the offline ``run.html`` embeds
every mesh once per run and arm (Meshcat has no instancing). A UR5's visual meshes are
6.7 MB of DAE, a Panda's 10.5 MB; its collision STLs 0.27 MB and 0.12 MB. A study of three
controllers on two UR5s shows six arms: about 57 MB of base64 with the DAE, 6.3 MB in all with
the STLs (docs/real-robots.md has the measured sizes).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from qbss_pin.utils.atomic_io import atomic_path

_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (9,)), ("attribute", "<u2")])


def mesh_cache_directory() -> Path:
    """The folder of repaired mesh copies: ``$QBSS_PIN_CACHE/meshes``, else the user cache.

    ``$XDG_CACHE_HOME/qbss_pin/meshes`` or ``~/.cache/qbss_pin/meshes``; a temporary folder
    if that cannot be created.
    """
    root = os.environ.get("QBSS_PIN_CACHE")
    if root:
        folder = Path(root) / "meshes"
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        folder = Path(base) / "qbss_pin" / "meshes"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        folder = Path(tempfile.gettempdir()) / f"qbss_pin-meshes-{os.getuid()}"
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def stl_with_normals(data: bytes) -> bytes | None:
    """A binary STL with its facet normals recomputed, or ``None`` if there is nothing to fix.

    Each facet's normal becomes the unit vector of ``(v1 - v0) x (v2 - v0)`` (zero for a
    degenerate facet). ``None`` for an ASCII STL or one whose normals are all set.
    """
    if len(data) < 84:
        return None
    count = int(np.frombuffer(data[80:84], dtype="<u4")[0])
    if len(data) != 84 + 50 * count:  # not a binary STL
        return None
    records = np.frombuffer(data[84:], dtype=_STL_RECORD).copy()
    if np.all(np.linalg.norm(records["normal"], axis=1) > 0.5):
        return None
    v = records["vertices"].reshape(-1, 3, 3).astype(np.float64)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    records["normal"] = np.where(norm > 0, n / np.where(norm > 0, norm, 1.0), 0.0)
    return data[:84] + records.tobytes()


def with_stl_normals(geometry: Any, cache_dir: Path | None = None) -> Any:
    """A copy of a ``pin.GeometryModel`` whose STL meshes with zero normals point to fixed copies.

    Args:
        geometry: The geometry model (not modified).
        cache_dir: Where the fixed copies go (default :func:`mesh_cache_directory`); each is
            written once, named by a hash of the original's path, size and time.

    Returns:
        The copy (meshes that need no repair keep their path).
    """
    folder = mesh_cache_directory() if cache_dir is None else Path(cache_dir)
    fixed = geometry.copy()
    for obj in fixed.geometryObjects:
        path = Path(obj.meshPath)
        if path.suffix.lower() != ".stl" or not path.is_file():
            continue
        stat = path.stat()
        key = hashlib.sha1(f"{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}".encode())
        target = folder / f"{key.hexdigest()[:16]}_{path.name}"
        if not target.is_file():
            repaired = stl_with_normals(path.read_bytes())
            if repaired is None:
                continue
            folder.mkdir(parents=True, exist_ok=True)
            with atomic_path(target) as tmp:
                tmp.write_bytes(repaired)
        obj.meshPath = str(target)
    return fixed
