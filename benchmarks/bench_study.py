"""Benchmark: wall time of the paper study (``paper`` scenario, 20 s) per controller.

Prints, for each controller, the wall time and the real-time factor (simulated seconds per
wall second) of the continuous-time study, and of the sampled-data study at 1 kHz. Targets
(this 2-core machine): continuous, at least 5x faster than real time for each controller
(issue 4); sampled data at 1 kHz, 8x (the performance issue; reported, not yet met).

Run: ``python benchmarks/bench_study.py`` (or ``make bench``).
"""

from __future__ import annotations

from qbss_pin.metrics import run_metrics
from qbss_pin.scenario import CONTROLLERS, load_scenario, with_horizon
from qbss_pin.study import run_controller


def main() -> dict[str, float]:
    results: dict[str, float] = {}
    for scenario_name in ("paper", "paper-sampled-1khz"):
        scenario = load_scenario(scenario_name)
        run_controller(with_horizon(scenario, 0.05), "observer", progress=False)  # warm-up
        horizon = scenario.simulation.horizon
        target = 5.0 if scenario.simulation.mode == "continuous" else 8.0
        print(f"{scenario_name} study ({horizon:g} s, {scenario.simulation.mode})")
        for name in CONTROLLERS:
            result = run_controller(scenario, name, progress=False)
            m = run_metrics(result)
            wall = result.metadata["wall_time_s"]
            rtf = horizon / wall
            print(
                f"  {name:13s}: wall {wall:6.2f} s, real-time factor {rtf:5.1f}x "
                f"(target >= {target:g}x: {'met' if rtf >= target else 'NOT met'}), "
                f"{result.metadata['rhs_evaluations']} right-hand sides, "
                f"{result.metadata['jacobian_evaluations']} Jacobians, RMS error last half "
                f"{(m['rms_position_error_last_half_m'] or float('nan')) * 1e3:.2f} mm"
            )
            results[f"{scenario_name}/{name}_real_time_factor"] = rtf
    return results


if __name__ == "__main__":
    main()
