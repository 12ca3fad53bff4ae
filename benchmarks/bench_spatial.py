"""Benchmark: one controller on the spatial UR5 pair, sampled at 1 kHz, outputs off (issue 27).

The issue's target: the 20 s ``ur5-pair-spatial`` study of one controller at least 5x real
time on this 2-core machine, also given in floor calls per simulated second. A 20 s run takes
minutes today, so this times ``HORIZON`` = 2 s of it (best of ``REPEATS`` runs after a
warm-up) and says that the real-time factor is extrapolated: the run is periodic work (one
controller sample and four plant evaluations per millisecond, a record every fifth), so its
cost per simulated second does not depend on the horizon.

The run: the ``ur5-pair-spatial`` scenario when one is shipped (``simulate_scenario``, the
study's own cell, path, gains and options, its horizon cut to ``HORIZON``); until then the
same cell file (:func:`~qbss_pin.model.spatial_cell_description.load_spatial_cell_description`),
its motors with a 48 V limit, the disturbance (84) on every joint, the ``observer`` law on
the tilted lemniscate with +-15 deg of orientation motion on two axes
(:class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate`, 0.1 m amplitude about the
cell's nominal pose), sampled at 1 kHz with one RK4 step of 1 ms per sample, recorded at
200 Hz. **Floor calls per simulated second** are the wall time per simulated second over the
host's Pinocchio-call floor (:mod:`pinocchio_floor`, the planar cell's nine calls, timed just
before each run; the unit of ``bench_sampled.py``): the target of 5x at the 5 us reference
floor is ``1 / (5 x 5 us) = 40 000`` of them. Beside it the benchmark times the parts of one
sample in a tight loop: the plant's ``derivatives`` (the sample's own mechanics), its fused
rest of an RK4 step (``rk4_step``: three fused stages, ``rk4_stage``, and the combination)
and the controller's ``evaluate``.

Run: ``python benchmarks/bench_spatial.py [--controller NAME] [--horizon S]`` (or
``make bench``).
"""

from __future__ import annotations

import argparse
import time
import timeit
import warnings

import numpy as np
from pinocchio_floor import REFERENCE_FLOOR_US, host_floor_us

import qbss_pin as qp
from qbss_pin.control.spatial_adaptive_controller import (
    SpatialFilteredErrorController,
    SpatialFullStateController,
    SpatialObserverController,
)
from qbss_pin.control.spatial_trajectories import SpatialLemniscate
from qbss_pin.errors import QbssPinError
from qbss_pin.model.spatial_arm import pose_placement
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.spatial_plant import SpatialPlant

CELL = "ur5-pair-spatial"
#: Simulated seconds per run [s]; the real-time factor is extrapolated to the 20 s study.
HORIZON = 2.0
#: The study's horizon [s].
STUDY_HORIZON = 20.0
#: Runs; the best (smallest) wall time is reported.
REPEATS = 3
#: Real-time factor target of issue 27 (one controller, this machine).
TARGET_REAL_TIME_FACTOR = 5.0
_CONTROLLERS = {
    "full": SpatialFullStateController,
    "observer": SpatialObserverController,
    "full-filtered": SpatialFilteredErrorController,
}


def _in_file_run(controller: str, horizon: float):
    """``run()``: the stand-in for the scenario (see the module docstring), and its parts."""
    described = load_spatial_cell_description(CELL)
    cell = described.build()
    plant = SpatialPlant(cell, qp.PaperDisturbance(1.0, arm_joints=cell.arm_sizes),
                         voltage_limit=48.0)  # fmt: skip
    centre = described.nominal_pose.translation
    path = SpatialLemniscate(center=tuple(float(c) for c in centre), amplitude=(0.1, 0.1),
                             plane_rotation=(0.4, 0.0, 0.0))  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        gains = qp.ControlGains(k_v=45.0, mu=80.0, k_internal=0.3)
    law = _CONTROLLERS[controller](
        cell, path, qp.Regressor(qp.QBSSBasis(N=10), time_scale=STUDY_HORIZON), gains=gains
    )
    y0 = plant.initial_state(pose_placement(path.evaluate(0.0)[0]))
    options = qp.SimulationOptions(t_final=horizon, mode="sampled", rate=1000.0, substep=1e-3,
                                   output_rate=200.0, progress=False)  # fmt: skip

    def run():
        return qp.simulate(plant, law, y0, options)

    return run, plant, law, y0


def _scenario_run(controller: str, horizon: float):
    """``run()`` of the shipped ``ur5-pair-spatial`` scenario, or None while there is none."""
    from qbss_pin.studies.scenario import load_scenario, with_horizon
    from qbss_pin.studies.study import simulate_scenario

    try:
        scenario = with_horizon(load_scenario(CELL), horizon)
    except QbssPinError:
        return None
    return lambda: simulate_scenario(scenario, controller, progress=False)


def _parts_us(plant, law, y0) -> tuple[float, float, float, float]:
    """Best time [us] of the plant's ``derivatives``, the controller's ``evaluate``, the
    plant's fused RK4 stage (``rk4_stage``) and its fused rest of a step (``rk4_step``: three
    stages and the combination; NaN without them) at ``y0``."""
    mech = plant.mechanics(0.0, y0)
    meas = plant.measure(0.0, y0, mech)
    z = np.asarray(law.initial_state(meas), dtype=float)
    v = np.asarray(plant.holding_voltages(y0), dtype=float)

    def derivatives():
        plant._q_last = mech.q  # the warm start a run gives (the IK converges at once)
        plant._fast_mech = None  # one evaluation, not the reuse of the last one's result
        plant.derivatives(0.0, y0, v)

    def evaluate():
        law.evaluate(0.0, z, meas)

    def stage():
        plant._q_last = mech.q  # as for derivatives
        plant.rk4_stage(0.0, y0, v, 1e-3, y0)

    k1 = plant.derivatives(0.0, y0, v)[0]

    def step():
        plant._q_last = mech.q  # as for derivatives
        plant.rk4_step(0.0, y0, k1, v, 1e-3)

    fused = {
        stage: plant.rk4_stage(0.0, y0, v, 1e-3, y0) is not None,
        step: plant.rk4_step(0.0, y0, k1, v, 1e-3) is not None,
    }
    best = []
    for fn in (derivatives, evaluate, stage, step):
        if not fused.get(fn, True):
            best.append(float("nan"))
            continue
        fn()
        best.append(min(timeit.repeat(fn, number=50, repeat=5)) / 50 * 1e6)
    return best[0], best[1], best[2], best[3]


def main(controller: str = "observer", horizon: float = HORIZON) -> dict[str, float]:
    run = _scenario_run(controller, horizon)
    source = f"scenario {CELL}"
    stand_in, plant, law, y0 = _in_file_run(controller, horizon)
    if run is None:
        run, source = stand_in, f"cell {CELL}, the stand-in of bench_spatial.py"
    with warnings.catch_warnings():  # a warm-up, not a measurement
        warnings.simplefilter("ignore")
        _in_file_run(controller, 0.01)[0]()
    walls, floors = [], []
    for _ in range(REPEATS):
        floors.append(host_floor_us())
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = run()
        walls.append(time.perf_counter() - start)
    wall, floor = min(walls), min(floors)
    rtf = horizon / wall
    floor_calls = wall / horizon / (floor * 1e-6)  # per simulated second
    target_floor_calls = 1.0 / (TARGET_REAL_TIME_FACTOR * REFERENCE_FLOOR_US * 1e-6)
    met = "met" if rtf >= TARGET_REAL_TIME_FACTOR else "NOT met"
    derivatives_us, evaluate_us, stage_us, step_us = _parts_us(plant, law, y0)
    span = "the whole study" if horizon >= STUDY_HORIZON else "extrapolated"
    print(f"spatial sampled-data run ({source}; {controller}, 1 kHz, {horizon:g} s of the "
          f"{STUDY_HORIZON:g} s study, {span}; best of {REPEATS})")  # fmt: skip
    print(
        f"  wall {wall:6.2f} s for {horizon:g} s (runs: {', '.join(f'{w:.2f}' for w in walls)}; "
        f"the {STUDY_HORIZON:g} s study: about {wall * STUDY_HORIZON / horizon:.1f} s), "
        f"real-time factor {rtf:5.2f}x (target >= {TARGET_REAL_TIME_FACTOR:g}x: {met})"
    )
    print(
        f"  cost {floor_calls:7.0f} floor calls per simulated second (best floor {floor:.2f} us; "
        f"target <= {target_floor_calls:.0f}, i.e. {TARGET_REAL_TIME_FACTOR:g}x at the "
        f"{REFERENCE_FLOOR_US:g} us floor); {result.metadata['rhs_evaluations']} plant "
        f"evaluations, completed: {result.completed}"
    )
    print(
        f"  one sample's parts: plant derivatives {derivatives_us:.0f} us (x1, the sample's "
        f"mechanics), the rest of its RK4 step {step_us:.0f} us (x1: three fused stages of "
        f"{stage_us:.0f} us and the combination), controller evaluate {evaluate_us:.0f} us "
        f"(x1); "
        f"{rtf * floor / REFERENCE_FLOOR_US:5.2f}x at the {REFERENCE_FLOOR_US:g} us floor"
    )
    return {
        "wall_s": wall,
        "real_time_factor": rtf,
        "floor_us": floor,
        "floor_calls_per_simulated_second": floor_calls,
        "derivatives_us": derivatives_us,
        "evaluate_us": evaluate_us,
        "rk4_stage_us": stage_us,
        "rk4_step_us": step_us,
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="observer", choices=sorted(_CONTROLLERS))
    parser.add_argument("--horizon", type=float, default=HORIZON, help="simulated seconds [s]")
    arguments = parser.parse_args()
    main(arguments.controller, arguments.horizon)
