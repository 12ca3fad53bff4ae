"""A sweep's table as a pandas DataFrame, with typed columns.

``results.csv`` is text (:mod:`qbss_pin.sweeps.table`); :func:`read_sweep_table` reads it back
with the types a user analyses: integer run ids, booleans for ``stable`` and ``success``,
floats for numeric parameters and metrics (missing values as NaN), lists for vector
metrics, text for the rest. Nothing is lost: every row and column of the file is there.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from qbss_pin.sweeps.runner import ID_COLUMNS
from qbss_pin.sweeps.summary import load_table
from qbss_pin.utils.arguments import checked_arguments

#: Columns read as booleans.
_BOOLEAN = ("stable", "success")
#: Columns always read as text.
_TEXT = ("controller", "status", "error_kind", "error_message", "warnings")


def _cell(text: str) -> Any:
    """A cell as a number, a list (vector metrics), or its text."""
    if text == "":
        return math.nan
    if text.startswith("["):
        try:
            return json.loads(text)
        except ValueError:
            return text
    try:
        return float(text)
    except ValueError:
        return text


@checked_arguments
def read_sweep_table(out: str | Path) -> Any:
    """The table of a sweep folder as a :class:`pandas.DataFrame`, one row per run.

    Args:
        out: The sweep's output folder (``out/sweeps/NAME`` by default), as written by
            :func:`~qbss_pin.sweeps.runner.run_sweep` or ``qbss-pin sweep``.

    Returns:
        A DataFrame in ``run_id`` order with the table's columns: ids (integers), the
        swept parameters (floats, or text for a choice), ``status``, ``stable`` and
        ``success`` (booleans), the error columns (text) and the metrics (floats in the
        units of their keys, NaN where a metric does not apply or the run failed; lists
        for vector metrics).

    Raises:
        SweepError: ``out`` is not a sweep folder.

    Examples:
        >>> import qbss_pin as qp  # doctest: +SKIP
        >>> table = qp.read_sweep_table("out/sweeps/robustness")  # doctest: +SKIP
        >>> table.groupby("controller")["rms_position_error_last_half_m"].median()  # doctest: +SKIP
    """
    import pandas as pd

    manifest, rows = load_table(out)
    columns = list(manifest["columns"])
    data: dict[str, list[Any]] = {}
    for name in columns:
        texts = [row[name] for row in rows]
        if name in ID_COLUMNS and name != "controller":
            data[name] = [int(v) if v != "" else None for v in texts]
        elif name in _BOOLEAN:
            data[name] = [v == "true" for v in texts]
        elif name in _TEXT:
            data[name] = texts
        else:
            data[name] = [_cell(v) for v in texts]
    frame = pd.DataFrame(data, columns=columns)
    for name in columns:
        if name in ID_COLUMNS and name != "controller":
            frame[name] = frame[name].astype("Int64" if frame[name].isna().any() else "int64")
    return frame.sort_values("run_id", kind="stable").reset_index(drop=True)
