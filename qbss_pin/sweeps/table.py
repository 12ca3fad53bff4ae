"""The tidy table of a sweep: one CSV row per run, appended as runs finish.

Every row is written with one ``write`` and flushed to disk before the next run is
recorded, so an interrupted sweep leaves every finished row intact; a row cut short by a
crash is recognised (wrong field count or no final newline) and dropped when the sweep is
resumed. When the last run is recorded the table is rewritten in ``run_id`` order,
atomically, so that a sweep gives the same file whatever order its workers finished in.

Values: floats as the shortest text that reads back to the same double (``repr``), integers
as is, booleans ``true``/``false``, missing values (a metric that does not apply, the
metrics of a run that failed) as the empty string.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from qbss_pin.utils.atomic_io import atomic_path


def format_value(value: Any) -> str:
    """One cell of the table (see the module docstring)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    if isinstance(value, (list, tuple)):
        return json.dumps(list(value))
    return " ".join(str(value).split())  # one line, single spaces


def parse_float(text: str) -> float | None:
    """A numeric cell as a float (``None`` for an empty or non-numeric cell)."""
    try:
        return float(text) if text != "" else None
    except ValueError:
        return None


def csv_line(values: Sequence[str]) -> str:
    """One CSV record (quoted where needed) with its newline."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(values)
    return buffer.getvalue()


def read_rows(path: str | Path, columns: Sequence[str] | None = None) -> list[dict[str, str]]:
    """The complete rows of a table (a last row cut short by a crash is left out).

    Args:
        path: The CSV file.
        columns: The expected header; ``None`` accepts the file's own.

    Raises:
        ValueError: The header differs from ``columns`` (the message shows both).
    """
    text = Path(path).read_text(encoding="utf-8")
    if not text:
        return []
    complete = text if text.endswith("\n") else text[: text.rfind("\n") + 1]
    reader = csv.reader(io.StringIO(complete))
    header = next(reader, None)
    if header is None:
        return []
    if columns is not None and list(header) != list(columns):
        raise ValueError(f"{path}: header {header} differs from the expected {list(columns)}")
    return [dict(zip(header, row, strict=True)) for row in reader if len(row) == len(header)]


class AppendOnlyTable:
    """A CSV file that rows are appended to one at a time, each flushed to disk.

    Args:
        path: The CSV file.
        columns: Its header.
        rows: Rows to start from (the file is rewritten atomically with them).
    """

    def __init__(
        self, path: str | Path, columns: Sequence[str], rows: Iterable[dict[str, str]] = ()
    ) -> None:
        self.path = Path(path)
        self.columns = list(columns)
        self.rows: list[dict[str, str]] = list(rows)
        self._write_all(self.rows)
        self._file = self.path.open("a", encoding="utf-8")

    def append(self, row: dict[str, str]) -> None:
        """Write one row (keys: the columns) and flush it to disk."""
        self._file.write(csv_line([row.get(c, "") for c in self.columns]))
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows.append(row)

    def close(self, sort_key: str | None = None) -> None:
        """Close the file; with ``sort_key``, rewrite it sorted on that integer column."""
        self._file.close()
        if sort_key is not None:
            self.rows.sort(key=lambda r: int(r[sort_key]))
            self._write_all(self.rows)

    def _write_all(self, rows: Sequence[dict[str, str]]) -> None:
        with atomic_path(self.path) as tmp:
            with tmp.open("w", encoding="utf-8") as f:
                f.write(csv_line(self.columns))
                for row in rows:
                    f.write(csv_line([row.get(c, "") for c in self.columns]))


__all__ = ["AppendOnlyTable", "csv_line", "format_value", "parse_float", "read_rows"]
