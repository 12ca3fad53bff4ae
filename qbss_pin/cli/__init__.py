"""The ``qbss-pin`` command line (``main``), one module per group of commands.

``main()`` as the ``qbss-pin`` command first asks a resident server (``qbss-pin serve``,
:mod:`qbss_pin.cli.serve`) to run it, and runs it here when none runs for this
installation; ``main(argv)`` from Python always runs here. Importing this package loads
only the standard library, so that a served command starts at once.

May import: foundation, approximation, model, plant, control, simulation, viewer, studies,
sweeps.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``qbss-pin`` with ``argv`` (default: the process arguments); return the status.

    Without ``argv`` (the ``qbss-pin`` command, ``python -m qbss_pin``), a running
    ``qbss-pin serve`` for this installation runs the command; with ``argv`` it runs here.
    """
    if argv is None:
        from qbss_pin.cli.resident_client import forward

        status = forward(sys.argv[1:])
        if status is not None:
            return status
    from qbss_pin.cli.commands import main as run_here

    return run_here(argv)


__all__ = ["main"]
