"""Benchmark: one controller sampled at 1 kHz on the default cell, outputs off (issue 26).

Times ``simulate_scenario("paper-sampled-1khz", controller)`` (20 s, the controller at
1 kHz with a zero-order hold, one sample of computation delay, the digital internal-force
law; the Python form of ``qbss-pin run paper-sampled-1khz --controller observer --outputs
none``): the wall time of the whole call (building the cell, the plant and the controller,
the sampled-data stability check, the run), its real-time factor against the target of
issue 26 (at least 15x on this 2-core machine), the engine's own wall time, and the cost in
**floor calls per simulated second**: the wall time per simulated second divided by the
host's Pinocchio-call floor (:mod:`pinocchio_floor`, the nine Pinocchio calls a plant
evaluation made before round 14), timed just before each run. Each 1 kHz sample needs four
plant evaluations (one RK4 step of 1 ms); on the planar cells an evaluation now makes six of
those nine calls (the end effectors' drifts are in closed form, docs/performance.md round 14),
so the Pinocchio calls alone cost about 2600 floor calls per simulated second (4000 before); the
rest is the controller's law, the RK4 arithmetic, the recording at 200 Hz and the Python
between them. Unlike the wall time, that cost does not move with the host's
speed. The target in the same units is 15x at the 5 us floor of docs/performance.md's
reference figures: ``1 / (15 x 5 us) = 13 333`` floor calls per simulated second.

Best of ``REPEATS`` runs after a warm-up. Run: ``python benchmarks/bench_sampled.py
[--controller NAME]`` (or ``make bench``, which times ``observer``).
"""

from __future__ import annotations

import argparse
import time
import warnings

from pinocchio_floor import REFERENCE_FLOOR_US, host_floor_us

from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import simulate_scenario

SCENARIO = "paper-sampled-1khz"
#: Runs; the best (smallest) wall time is reported.
REPEATS = 3
#: Real-time factor target of issue 26 (one controller, outputs off, this machine).
TARGET_REAL_TIME_FACTOR = 15.0
#: Plant evaluations per simulated second at 1 kHz (one RK4 step of four stages per sample).
PLANT_EVALUATIONS_PER_SECOND = 4000


def main(controller: str = "observer") -> dict[str, float]:
    scenario = load_scenario(SCENARIO)
    horizon = scenario.simulation.horizon
    with warnings.catch_warnings():  # a warm-up, not a measurement
        warnings.simplefilter("ignore")
        simulate_scenario(with_horizon(scenario, 0.05), controller, progress=False)
    walls, engine_walls, floors = [], [], []
    for _ in range(REPEATS):
        floors.append(host_floor_us())
        start = time.perf_counter()
        result = simulate_scenario(scenario, controller, progress=False)
        walls.append(time.perf_counter() - start)
        engine_walls.append(result.metadata["wall_time_s"])
    wall, floor = min(walls), min(floors)
    rtf = horizon / wall
    floor_calls = wall / horizon / (floor * 1e-6)  # per simulated second
    target_floor_calls = 1.0 / (TARGET_REAL_TIME_FACTOR * REFERENCE_FLOOR_US * 1e-6)
    met = "met" if rtf >= TARGET_REAL_TIME_FACTOR else "NOT met"
    met_floor = "met" if floor_calls <= target_floor_calls else "NOT met"
    print(f"sampled-data run ({SCENARIO}, {horizon:g} s at 1 kHz, {controller}, outputs off, "
          f"best of {REPEATS})")  # fmt: skip
    print(
        f"  wall {wall:6.2f} s (runs: {', '.join(f'{w:.2f}' for w in walls)}; engine "
        f"{min(engine_walls):.2f} s), real-time factor {rtf:5.1f}x (target >= "
        f"{TARGET_REAL_TIME_FACTOR:g}x: {met})"
    )
    print(
        f"  cost {floor_calls:7.0f} floor calls per simulated second (best floor {floor:.2f} us; "
        f"target <= {target_floor_calls:.0f}, i.e. {TARGET_REAL_TIME_FACTOR:g}x at the "
        f"{REFERENCE_FLOOR_US:g} us floor: {met_floor}); "
        f"{PLANT_EVALUATIONS_PER_SECOND} plant evaluations of six Pinocchio calls each"
    )
    print(
        f"  ({rtf * floor / REFERENCE_FLOOR_US:5.1f}x at the {REFERENCE_FLOOR_US:g} us floor; "
        f"RMS tracking error last half "
        f"{_rms_last_half(result) * 1e3:.2f} mm, {result.metadata['rhs_evaluations']} plant "
        f"evaluations)"
    )
    return {
        "wall_s": wall,
        "real_time_factor": rtf,
        "floor_us": floor,
        "floor_calls_per_simulated_second": floor_calls,
    }


def _rms_last_half(result) -> float:
    from qbss_pin.studies.metrics import run_metrics

    return float(run_metrics(result)["rms_position_error_last_half_m"] or float("nan"))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="observer")
    main(parser.parse_args().controller)
