"""Progress bars on stderr that start no thread: ``tqdm`` without its monitor.

``tqdm`` starts, with its first bar (a disabled one too), a daemon thread that wakes every
10 s to lower the refresh threshold of stalled bars, and it keeps running after the bar is
closed. A process with a second thread can no longer fork its sweep workers safely
(:func:`qbss_pin.sweeps.runner._start_method` then spawns them, which costs each one to two
seconds), so the package's bars, which refresh on every run or every simulated percent,
are made without it.
"""

from __future__ import annotations

import functools
from typing import Any


@functools.cache
def _bar_class() -> type:
    from tqdm import tqdm

    class Bar(tqdm):  # type: ignore[misc]  # tqdm has no type hints
        """``tqdm`` without the monitor thread (``monitor_interval = 0``)."""

        monitor_interval = 0

    return Bar


def progress_bar(**options: Any) -> Any:
    """A ``tqdm`` bar (``options`` as for ``tqdm``) that starts no monitor thread."""
    return _bar_class()(**options)
