"""The ``qbss-pin`` command line (``main``), one module per group of commands.

The ``qbss-pin`` command (:func:`command`, as ``main()``) first asks a resident server
(``qbss-pin serve``, :mod:`qbss_pin.cli.serve`) to run it, and runs it here when none runs
for this installation; ``main(argv)`` from Python always runs here. Importing this package
loads only the standard library, so that a served command starts at once.

May import: foundation, approximation, model, plant, control, simulation, viewer, studies,
sweeps.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``qbss-pin`` with ``argv`` (default: the process arguments); return the status.

    Without ``argv`` (as ``python -m qbss_pin`` and the ``qbss-pin`` command do), a running
    ``qbss-pin serve`` for this installation runs the command; with ``argv`` it runs here.
    """
    if argv is None:
        status = _served()
        if status is not None:
            return status
    from qbss_pin.cli.commands import main as run_here

    return run_here(argv)


def command() -> None:
    """The ``qbss-pin`` command: :func:`main` of the process arguments, then exit with it.

    A command that a server ran ends this process at once (``os._exit``, its streams
    flushed first): it holds nothing to tidy, and Python's own shutdown of the modules its
    start-up imported (``site``'s) would take 5 ms more.
    """
    status = _served()
    if status is None:
        sys.exit(main(sys.argv[1:]))
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):  # a closed or missing stream
            pass
    os._exit(status)


def _served() -> int | None:
    """The status of this process's command, run by a server (``None``: none runs it).

    See :func:`~qbss_pin.cli.resident_client.forward`.
    """
    from qbss_pin.cli.resident_client import forward

    return forward(sys.argv[1:])


__all__ = ["command", "main"]
