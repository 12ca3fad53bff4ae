"""The ``qbss-pin`` command line (``main``), one module per group of commands.

May import: foundation, approximation, model, plant, control, simulation, viewer, studies,
sweeps.
"""

from qbss_pin.cli.main import main

__all__ = ["main"]
