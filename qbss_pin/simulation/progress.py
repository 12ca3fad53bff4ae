"""The engine's progress bar: on stderr, only on a terminal, only for runs longer than 2 s."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qbss_pin.simulation.options import (
    SimulationOptions,
)

Array = NDArray[np.float64]


#: The line (below the cursor) and the name of this process's bars (see :func:`set_bar_slot`).
_SLOT: dict[str, Any] = {"position": 0, "label": "simulating"}


def set_bar_slot(position: int, label: str) -> None:
    """Draw this process's simulation bars on line ``position``, named ``label``.

    A study that runs its controllers side by side, in forked children, gives each child
    its own line, named for its controller.
    """
    _SLOT.update(position=position, label=label)


class _Progress:
    """A progress bar on stderr (only on a terminal, only for runs longer than 2 s)."""

    #: Wall time [s] before the bar appears (short runs show nothing).
    DELAY = 2.0

    def __init__(self, options: SimulationOptions) -> None:
        enabled = options.progress
        if enabled is None:
            enabled = sys.stderr.isatty()
        self.bar = None
        if enabled:
            from qbss_pin.utils.progress_bar import progress_bar

            self.bar = progress_bar(
                total=options.t_final,
                unit="s",
                unit_scale=False,
                desc=_SLOT["label"],
                position=_SLOT["position"],
                delay=self.DELAY,
                leave=False,
                bar_format=(
                    "{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s simulated "
                    "[{elapsed}<{remaining}]"
                ),
            )
        self.last = 0.0

    def update(self, t: float) -> None:
        if self.bar is not None and t - self.last >= 0.01 * self.bar.total:
            self.bar.update(t - self.last)
            self.last = t

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
