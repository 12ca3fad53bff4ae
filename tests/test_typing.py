"""The package's type hints reach its users (``py.typed``): their scripts are type-checked.

mypy checks the gallery's scripts against the package's annotations (found through the
source tree, as an installed wheel's ``py.typed`` gives them to an installed user), and a
script with two mistakes a user could make is refused for exactly those.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("mypy")

MISTAKES = """
import qbss_pin as qp

result = qp.simulate_scenario("paper", "observer", horizon="long")
cell: qp.CooperativeCell = qp.load_scenario("paper")
"""


def _mypy(*paths: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MYPYPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--ignore-missing-imports", "--follow-imports=silent",
         "--no-incremental", "--cache-dir", str(cwd / ".mypy"), *paths],
        capture_output=True, text=True, env=env, cwd=cwd, timeout=600,
    )  # fmt: skip


def test_the_gallery_type_checks(tmp_path):
    done = _mypy(*map(str, sorted((ROOT / "examples").glob("*.py"))), cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr


def test_a_users_mistakes_are_found(tmp_path):
    script = tmp_path / "mistakes.py"
    script.write_text(MISTAKES)
    done = _mypy(str(script), cwd=tmp_path)
    assert done.returncode == 1, done.stdout
    assert 'Argument "horizon" to "simulate_scenario" has incompatible type "str"' in done.stdout
    assert 'expression has type "Scenario", variable has type "CooperativeCell"' in done.stdout
