"""Benchmark: how long each example of the gallery, and the notebook, take to run.

Each ``examples/*.py`` runs in a fresh interpreter, as a user runs it, with an output folder
of its own; the notebook ``examples/paper_study.ipynb`` is executed with nbclient on a local
kernel. Target: at most 30 s each on this 2-core machine (the test suite runs them too,
without timing them).

Run: ``python benchmarks/bench_examples.py`` (or ``make bench``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TARGET_S = 30.0


def _notebook(folder: Path) -> float:
    import nbclient
    import nbformat

    notebook = nbformat.read(EXAMPLES / "paper_study.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        notebook, timeout=600, kernel_name="python3", resources={"metadata": {"path": folder}}
    )
    start = time.perf_counter()
    client.execute()
    return time.perf_counter() - start


def main() -> dict[str, float]:
    results: dict[str, float] = {}
    env = {**os.environ, "MPLBACKEND": "Agg"}
    with tempfile.TemporaryDirectory(prefix="bench-examples-") as tmp:
        for script in sorted(EXAMPLES.glob("*.py")):
            start = time.perf_counter()
            subprocess.run([sys.executable, str(script), str(Path(tmp) / script.stem)],
                           cwd=tmp, env=env, check=True, capture_output=True,
                           stdin=subprocess.DEVNULL)  # fmt: skip
            results[script.name] = time.perf_counter() - start
        results["paper_study.ipynb"] = _notebook(Path(tmp))
    print(f"examples (fresh interpreter each; target <= {TARGET_S:g} s each)")
    for name, seconds in results.items():
        verdict = "met" if seconds <= TARGET_S else "NOT met"
        print(f"  {name:26s} {seconds:6.1f} s ({verdict})")
    return results


if __name__ == "__main__":
    main()
