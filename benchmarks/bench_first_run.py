"""Benchmark: what a user waits for around the engine, command by command.

Times whole ``qbss-pin run paper`` processes (wall clock, from the shell's point of view) and
compares them with the simulated runs' own ``wall_time_s`` (from their ``metrics.json``):

- the first run after ``make install`` against the second (target: at most 1.3x; both find
  the kernels compiled, ``make install`` ran ``qbss-pin warmup``);
- ``--controller all`` and ``--controller full`` with every default output (targets: at most
  1.5x and 2x the sum of the runs' wall times), and with the outputs switched off
  (``--outputs results,metrics``; target: at most 1.1x);
- where the rest of a process's time goes: starting Python and importing the package's
  dependencies (printed as the import floor).

The ratios are measured in one run of this script; the machine's speed varies from day to
day, and the import floor says how much of a process is not this package's work.

Run: ``python benchmarks/bench_first_run.py [--rounds 3]`` (or ``make bench``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

QBSS_PIN = str(Path(sys.executable).with_name("qbss-pin"))


def _process(args: list[str]) -> float:
    """Wall time [s] of one ``qbss-pin`` process."""
    start = time.perf_counter()
    subprocess.run([QBSS_PIN, *args], check=True, capture_output=True, text=True)
    return time.perf_counter() - start


def _study(out: Path, controller: str, *extra: str) -> tuple[float, float]:
    """(process wall time, sum of the runs' wall_time_s) [s] of ``qbss-pin run paper``."""
    shutil.rmtree(out, ignore_errors=True)
    wall = _process(["run", "paper", "--controller", controller, "--out", str(out),
                     "--no-progress", *extra])  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    return wall, sum(m["wall_time_s"] for m in metrics.values())


def _import_floor() -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", "import numpy, scipy.integrate, pinocchio, numba, matplotlib"],
        check=True,
    )
    return time.perf_counter() - start


def main(rounds: int = 3) -> dict[str, float]:
    results: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-first-run-") as tmp:
        folder = Path(tmp)
        first, _ = _study(folder / "first", "full")
        second, _ = _study(folder / "second", "full")
        results["first_over_second"] = first / second
        print(f"first qbss-pin run paper --controller full: {first:.2f} s, second {second:.2f} s"
              f": {first / second:.2f}x (target <= 1.3x, "
              f"{'met' if first / second <= 1.3 else 'NOT met'})")  # fmt: skip
        cases = (
            ("all", (), 1.5, "all outputs"),
            ("full", (), 2.0, "all outputs"),
            ("all", ("--outputs", "results,metrics"), 1.1, "outputs off"),
            ("full", ("--outputs", "results,metrics"), 1.1, "outputs off"),
        )
        for controller, extra, target, label in cases:
            best = min(
                (_study(folder / f"{controller}-{k}", controller, *extra) for k in range(rounds)),
                key=lambda pair: pair[0] / pair[1],
            )
            ratio = best[0] / best[1]
            results[f"{controller}_{label.replace(' ', '_')}"] = ratio
            print(f"--controller {controller:4s} {label:11s}: process {best[0]:6.2f} s for "
                  f"{best[1]:5.2f} s of runs: {ratio:.2f}x (target <= {target}x, "
                  f"{'met' if ratio <= target else 'NOT met'}; best of {rounds})")  # fmt: skip
    floor = min(_import_floor() for _ in range(rounds))
    results["import_floor_s"] = floor
    print(f"import floor (python + numpy, scipy, pinocchio, numba, matplotlib): {floor:.2f} s")
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    main(parser.parse_args().rounds)
