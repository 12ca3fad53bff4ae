"""Benchmark: the 20 s ``ur5-pair`` study against the default cell's ``paper`` study.

Issue 16's bar: a study on two UR5 sub-chains costs at most 1.5x the default cell's, measured
in the same run. Each study is ``run_study(scenario, all three controllers)`` into a
temporary folder: the simulations, the figures, the report and ``run.html`` (for the UR5s
with their meshes). The two studies alternate, ``REPEATS`` times each after one warm-up
(compiled kernels loaded, meshes repaired once), and the best wall time of each is compared:
the machine is shared, single runs are noisy. The simulations' own wall time (the sum of the
three runs') is printed beside it.

Run: ``python benchmarks/bench_real_robots.py`` (or ``make bench``).
"""

from __future__ import annotations

import tempfile
import time
import warnings
from pathlib import Path

from qbss_pin.studies.scenario import CONTROLLERS, load_scenario, with_horizon
from qbss_pin.studies.study import run_controller, run_study

REPEATS = 2
#: Issue 16: ur5-pair study wall time / paper study wall time.
TARGET_RATIO = 1.5
SCENARIOS = ("paper", "ur5-pair")


def _study(name: str) -> tuple[float, float]:
    """Wall time of the whole study [s] and the sum of its simulations' [s]."""
    scenario = load_scenario(name)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        outcome = run_study(scenario, CONTROLLERS, Path(tmp) / name, progress=False,
                            log=lambda _: None)  # fmt: skip
        wall = time.perf_counter() - start
    simulated = sum(r.metadata["wall_time_s"] for r in outcome.results.values())
    return wall, simulated


def main() -> dict[str, float]:
    for name in SCENARIOS:  # warm-up: compiled kernels, the UR5's repaired meshes
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for controller in CONTROLLERS:
                run_controller(with_horizon(load_scenario(name), 0.05), controller, False)
    best = {name: (float("inf"), float("inf")) for name in SCENARIOS}
    for _ in range(REPEATS):
        for name in SCENARIOS:
            wall, simulated = _study(name)
            best[name] = (min(best[name][0], wall), min(best[name][1], simulated))
    ratio = best["ur5-pair"][0] / best["paper"][0]
    sim_ratio = best["ur5-pair"][1] / best["paper"][1]
    print(f"20 s studies, three controllers, best of {REPEATS}")
    for name in SCENARIOS:
        print(f"  {name:9s}: study {best[name][0]:6.1f} s (simulations {best[name][1]:5.1f} s)")
    verdict = "met" if ratio <= TARGET_RATIO else "NOT met"
    print(
        f"  ur5-pair / paper: study {ratio:.2f}x (target <= {TARGET_RATIO:g}x: {verdict}), "
        f"simulations {sim_ratio:.2f}x"
    )
    return {"ur5_pair_study_ratio": ratio, "ur5_pair_simulation_ratio": sim_ratio}


if __name__ == "__main__":
    main()
