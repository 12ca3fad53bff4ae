"""Benchmark: wall time of the paper study (``paper`` scenario, 20 s) per controller.

Prints, for each controller, the wall time and the real-time factor (simulated seconds per
wall second) of the continuous-time study, and of the sampled-data study at 1 kHz, against
the targets of issue 8 (this 2-core machine): continuous, at least 20x for ``full`` and 10x
for ``observer`` (``full-filtered``: the 5x of issue 4); sampled data at 1 kHz, at least 8x
for every controller. Each controller is warmed up first (a 0.05 s run loads its compiled
kernels from Numba's cache, a one-time cost per process); the best of ``REPEATS`` runs is
reported, since the machine is shared and single runs are noisy. The host's Pinocchio-call
floor (``pinocchio_floor.host_floor_us``) is printed before and after: the real-time factors
scale about inversely with it, and it was 5.0 us when docs/performance.md's round-3 figures
were taken. Each controller's line also gives its real-time factor scaled to that 5 us
floor: the best run's factor times the best floor measured just before each of its runs
(both the fastest spell of the same window). It estimates the figure on a host as fast as
that day's, to tell slower code from a slower host; the verdict is on the measured figure.

Run: ``python benchmarks/bench_study.py`` (or ``make bench``).
"""

from __future__ import annotations

import warnings

from pinocchio_floor import REFERENCE_FLOOR_US, host_floor_us

from qbss_pin.studies.metrics import run_metrics
from qbss_pin.studies.scenario import CONTROLLERS, load_scenario, with_horizon
from qbss_pin.studies.study import run_controller

#: Runs per controller; the best (smallest) wall time is reported.
REPEATS = 3

#: Issue-8 real-time-factor targets by (mode, controller); others as issue 4 (5x).
TARGETS = {
    ("continuous", "full"): 20.0,
    ("continuous", "observer"): 10.0,
    ("continuous", "full-filtered"): 5.0,
    ("sampled", "full"): 8.0,
    ("sampled", "observer"): 8.0,
    ("sampled", "full-filtered"): 8.0,
}


def _print_floor(when: str) -> float:
    floor = host_floor_us()
    print(
        f"  (host, {when}: Pinocchio-call floor {floor:.2f} us, {floor / REFERENCE_FLOOR_US:.2f}x "
        f"the {REFERENCE_FLOOR_US:g} us of docs/performance.md's round-3 figures)"
    )
    return floor


def main() -> dict[str, float]:
    results: dict[str, float] = {"floor_before_us": _print_floor("before")}
    for scenario_name in ("paper", "paper-sampled-1khz"):
        scenario = load_scenario(scenario_name)
        for name in CONTROLLERS:  # warm-up: load each controller's compiled kernels
            with warnings.catch_warnings():
                # a warm-up, not a measurement: whatever it would say has been said
                warnings.simplefilter("ignore")
                run_controller(with_horizon(scenario, 0.05), name, progress=False)
        horizon = scenario.simulation.horizon
        mode = scenario.simulation.mode
        print(f"{scenario_name} study ({horizon:g} s, {mode}, best of {REPEATS})")
        for name in CONTROLLERS:
            floors, runs = [], []
            for _ in range(REPEATS):
                floors.append(host_floor_us())
                runs.append(run_controller(scenario, name, progress=False))
            floor = min(floors)
            result = min(runs, key=lambda r: r.metadata["wall_time_s"])
            m = run_metrics(result)
            wall = result.metadata["wall_time_s"]
            rtf = horizon / wall
            target = TARGETS.get((mode, name), 5.0)
            print(
                f"  {name:13s}: wall {wall:6.2f} s, real-time factor {rtf:5.1f}x "
                f"(target >= {target:g}x: {'met' if rtf >= target else 'NOT met'}; "
                f"{rtf * floor / REFERENCE_FLOOR_US:5.1f}x at the {REFERENCE_FLOOR_US:g} us floor, "
                f"best floor {floor:.2f} us), {result.metadata['rhs_evaluations']} right-hand "
                f"sides, {result.metadata['jacobian_evaluations']} Jacobians, RMS error last half "
                f"{(m['rms_position_error_last_half_m'] or float('nan')) * 1e3:.2f} mm"
            )
            results[f"{scenario_name}/{name}_real_time_factor"] = rtf
            results[f"{scenario_name}/{name}_real_time_factor_at_reference_floor"] = (
                rtf * floor / REFERENCE_FLOOR_US
            )
    results["floor_after_us"] = _print_floor("after")
    return results


if __name__ == "__main__":
    main()
