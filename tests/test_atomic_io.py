"""Atomic output: an interrupted write leaves the earlier file intact and no debris."""

from __future__ import annotations

from pathlib import Path

import pytest

from qbss_pin.utils.atomic_io import atomic_path, write_text_atomic


def test_failed_write_keeps_previous_content(tmp_path: Path) -> None:
    target = tmp_path / "result.json"
    write_text_atomic(target, "first")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half-writ")
        raise RuntimeError("interrupted")
    assert target.read_text() == "first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]


def test_write_creates_folder_and_replaces(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "out.txt"
    write_text_atomic(target, "one")
    write_text_atomic(target, "two")
    assert target.read_text() == "two"


def test_written_files_get_the_usual_permissions(tmp_path: Path) -> None:
    import os
    import stat

    mask = os.umask(0o022)
    try:
        target = write_text_atomic(tmp_path / "shared.txt", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o644
