"""Benchmark: what a user waits for around the engine, command by command.

Times whole ``qbss-pin run paper`` processes (wall clock, from the shell's point of view) and
compares them with the simulated runs' own ``wall_time_s`` (from their ``metrics.json``):

- the first run after ``make install`` against the second (target: at most 1.3x; both find
  the kernels compiled, ``make install`` ran ``qbss-pin warmup``);
- ``--controller all`` and ``--controller full`` with every default output (targets: at most
  1.5x and 2x the sum of the runs' wall times), and with the outputs switched off
  (``--outputs results,metrics``; target: at most 1.1x);
- each of those twice: a command on its own (``QBSS_PIN_NO_SERVER=1``: it starts Python,
  imports its libraries and loads its kernels), and served by a warm ``qbss-pin serve``
  started by this script in a private runtime folder;
- where the rest of a process's time goes: starting Python and importing the package's
  dependencies (printed as the import floor).

The ratios are measured in one run of this script; the machine's speed varies from day to
day, and the import floor says how much of a process is not this package's work.

Run: ``python benchmarks/bench_first_run.py [--rounds 3]`` (or ``make bench``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

QBSS_PIN = str(Path(sys.executable).with_name("qbss-pin"))

#: (controller, extra arguments, target ratio, label) of each measured command.
CASES = (
    ("all", (), 1.5, "all outputs"),
    ("full", (), 2.0, "all outputs"),
    ("all", ("--outputs", "results,metrics"), 1.1, "outputs off"),
    ("full", ("--outputs", "results,metrics"), 1.1, "outputs off"),
)


def _process(args: list[str], env: dict[str, str]) -> float:
    """Wall time [s] of one ``qbss-pin`` process."""
    start = time.perf_counter()
    subprocess.run([QBSS_PIN, *args], check=True, capture_output=True, text=True, env=env)
    return time.perf_counter() - start


def _study(out: Path, controller: str, env: dict[str, str], *extra: str) -> tuple[float, float]:
    """(process wall time, sum of the runs' wall_time_s) [s] of ``qbss-pin run paper``."""
    shutil.rmtree(out, ignore_errors=True)
    wall = _process(["run", "paper", "--controller", controller, "--out", str(out),
                     "--no-progress", *extra], env)  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    return wall, sum(m["wall_time_s"] for m in metrics.values())


def _import_floor() -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", "import numpy, scipy.integrate, pinocchio, numba, matplotlib"],
        check=True,
    )
    return time.perf_counter() - start


def _cases(folder: Path, env: dict[str, str], rounds: int, how: str) -> dict[str, float]:
    results = {}
    for controller, extra, target, label in CASES:
        best = min(
            (_study(folder / f"{how}-{controller}-{k}", controller, env, *extra)
             for k in range(rounds)),
            key=lambda pair: pair[0] / pair[1],
        )  # fmt: skip
        ratio = best[0] / best[1]
        results[f"{how.replace(' ', '_')}_{controller}_{label.replace(' ', '_')}"] = ratio
        print(f"{how:9s} --controller {controller:4s} {label:11s}: process {best[0]:6.2f} s for "
              f"{best[1]:5.2f} s of runs: {ratio:.2f}x (target <= {target}x, "
              f"{'met' if ratio <= target else 'NOT met'}; best of {rounds})")  # fmt: skip
    return results


def _start_server(env: dict[str, str]) -> subprocess.Popen[str]:
    server = subprocess.Popen([QBSS_PIN, "serve", "--idle", "10"], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
    assert server.stdout is not None
    for line in server.stdout:
        if "ready in" in line:
            print(line.strip())
            return server
    raise RuntimeError(f"qbss-pin serve did not start (exit {server.wait()})")


def main(rounds: int = 3) -> dict[str, float]:
    results: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-first-run-") as tmp:
        folder = Path(tmp)
        runtime = folder / "runtime"
        runtime.mkdir(mode=0o700)
        env = {**os.environ, "XDG_RUNTIME_DIR": str(runtime)}  # no other server answers
        own = {**env, "QBSS_PIN_NO_SERVER": "1"}
        first, _ = _study(folder / "first", "full", own)
        second, _ = _study(folder / "second", "full", own)
        results["first_over_second"] = first / second
        print(f"first qbss-pin run paper --controller full: {first:.2f} s, second {second:.2f} s"
              f": {first / second:.2f}x (target <= 1.3x, "
              f"{'met' if first / second <= 1.3 else 'NOT met'})")  # fmt: skip
        results |= _cases(folder, own, rounds, "on its own")
        server = _start_server(env)
        try:
            results |= _cases(folder, env, rounds, "served")
        finally:
            subprocess.run([QBSS_PIN, "serve", "--stop"], env=env, capture_output=True)
            server.wait(timeout=60)
    floor = min(_import_floor() for _ in range(rounds))
    results["import_floor_s"] = floor
    print(f"import floor (python + numpy, scipy, pinocchio, numba, matplotlib): {floor:.2f} s")
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    main(parser.parse_args().rounds)
