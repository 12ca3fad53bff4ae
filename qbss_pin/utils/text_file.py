"""Reading the package's text files (scenarios, cells, sweeps) with one clear error."""

from __future__ import annotations

from pathlib import Path


def read_text_file(path: Path, error: type[Exception], kind: str) -> str:
    """The UTF-8 text of ``path``.

    Args:
        path: The file.
        error: The exception to raise, called with one message (e.g. ``ScenarioError``).
        kind: What the file is, for the message (``"scenario"``, ``"cell"``, ``"sweep"``).

    Raises:
        error: The file is missing, unreadable or not UTF-8 (the message names the path and
            the reason).
    """
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read {kind} file {path}: {exc}") from exc
