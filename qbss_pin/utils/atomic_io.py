"""Atomic file output: a file is either written whole or not at all.

Every file the package writes goes through :func:`atomic_path`: the content is written to
a temporary file in the destination folder and moved into place with ``os.replace``, so an
interrupted run never leaves a half-written file and never damages an earlier result.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(destination: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path; on success, move it onto ``destination`` atomically.

    Args:
        destination: Final file path. Its folder is created if missing.
        suffix: Suffix of the temporary file (defaults to the destination's, so that
            writers which infer the format from the name, like matplotlib, still work).

    Yields:
        The temporary path to write to. If the block raises, the temporary file is removed
        and ``destination`` is left untouched.
    """
    destination = Path(destination)
    destination.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{destination.name}.", suffix=suffix or destination.suffix, dir=destination.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, _default_file_mode())  # mkstemp makes 0600; a result is for sharing
        os.replace(tmp, destination)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _default_file_mode() -> int:
    """``0o666`` less the process umask: the mode ``open()`` would give a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def write_text_atomic(destination: str | Path, text: str) -> Path:
    """Write ``text`` to ``destination`` atomically and return the path."""
    with atomic_path(destination) as tmp:
        tmp.write_text(text)
    return Path(destination)
