"""Byte-compiling the package (qbss_pin.utils.bytecode): the files Python's import uses."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from qbss_pin.utils.bytecode import compile_package, stale_modules


def _package(folder: Path) -> Path:
    root = folder / "pkg"
    (root / "sub").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "answer.py").write_text("VALUE = 41\n")
    (root / "sub" / "__init__.py").write_text("")
    return root


def test_the_written_files_are_the_ones_an_import_loads_without_compiling(tmp_path):
    root = _package(tmp_path)
    assert len(stale_modules(root)) == 3
    assert compile_package(root) == 3
    assert stale_modules(root) == []
    assert compile_package(root) == 0  # all fresh: nothing again
    # same size and modification time, other code: an import that reads the .pyc says 41
    source = root / "answer.py"
    stat = source.stat()
    source.write_text("VALUE = 42\n")
    os.utime(source, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", "import pkg.answer; print(pkg.answer.VALUE)"],
        capture_output=True, text=True, env=env, check=True,
    )  # fmt: skip
    assert out.stdout.strip() == "41"


def test_an_edited_module_is_compiled_again_alone(tmp_path):
    root = _package(tmp_path)
    compile_package(root)
    source = root / "answer.py"
    source.write_text("VALUE = 43\n")
    later = source.stat().st_mtime_ns + 10**9
    os.utime(source, ns=(later, later))
    assert stale_modules(root) == [source]
    assert compile_package(root) == 1


def test_a_module_that_does_not_compile_is_left_to_its_import(tmp_path):
    root = _package(tmp_path)
    (root / "broken.py").write_text("def (:\n")
    assert compile_package(root) == 3
    assert stale_modules(root) == [root / "broken.py"]


def test_a_folder_this_user_may_not_write_is_left_alone(tmp_path, monkeypatch):
    root = _package(tmp_path)
    monkeypatch.setattr(os, "access", lambda path, mode: mode != os.W_OK)  # as for a non-root user
    assert compile_package(root) == 0
    assert len(stale_modules(root)) == 3
