"""Every example script runs headless to completion, and the notebook executes.

The scripts run as a user runs them (a fresh interpreter, their own working folder, an
output folder as their argument). Their running time is measured by
``benchmarks/bench_examples.py`` (at most 30 s each is the target), never asserted here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"
EXAMPLES = sorted(EXAMPLES_DIR.glob("*.py"))
NOTEBOOK = EXAMPLES_DIR / "paper_study.ipynb"


def _run(script: Path, tmp_path: Path) -> tuple[str, Path]:
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, str(script), str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip()
    assert "Traceback" not in done.stderr
    return done.stdout, out


def test_there_are_the_examples_of_the_gallery():
    names = {p.stem for p in EXAMPLES}
    assert {
        "paper_study", "gain_comparison", "custom_trajectory", "custom_controller",
        "custom_approximator", "swapped_cell", "meshcat_viewer", "sweep_with_pandas",
    } <= names  # fmt: skip
    for script in EXAMPLES:
        assert len(script.read_text().splitlines()) <= 80, f"{script.name} is over 80 lines"


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script: Path, tmp_path: Path) -> None:
    stdout, out = _run(script, tmp_path)
    if script.stem == "custom_controller":
        # the user's controller reaches the report and the viewer like the paper's
        report = (out / "report.md").read_text()
        assert "computed-torque" in report and "observer" in report
        assert "computed-torque" in (out / "run.html").read_text()
        assert (out / "computed-torque" / "result.npz").is_file()
    if script.stem == "sweep_with_pandas":
        assert (out / "results.csv").is_file() and "runs stable" in stdout
    if script.stem == "meshcat_viewer":
        assert "http://127.0.0.1:" in stdout and (out / "two_runs.html").is_file()


def test_the_notebook_executes_without_error(tmp_path: Path) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    assert all(not c.get("outputs") for c in notebook.cells if c.cell_type == "code"), (
        "examples/paper_study.ipynb is stored with outputs; clear them"
    )
    client = nbclient.NotebookClient(
        notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": tmp_path}}
    )
    client.execute()  # raises CellExecutionError with the cell and its traceback
    outputs = [o for c in notebook.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    html = [o["data"]["text/html"] for o in outputs if "text/html" in o.get("data", {})]
    assert any("srcdoc" in h and "MeshCat" in h for h in html)  # the inline Meshcat playback
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 3  # the figures
