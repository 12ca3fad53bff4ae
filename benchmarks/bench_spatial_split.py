"""Benchmark: where one sample of the spatial sampled-data loop spends its time (issue 27).

``bench_spatial.py`` times the whole ``ur5-pair-spatial`` run and two parts in a tight loop
(the plant's ``derivatives`` at a state whose IK converges at once, the controller's
``evaluate``). This one runs the study's own plant and controller (the scenario, cut to
``--horizon``) and says, per sample:

1. **The split**: each call the loop makes timed where it happens (wall clock), so that the
   IK's iterations at the RK4 stages count where they belong: the plant's ``mechanics``
   (once per sample: the measurements, the controller and the first RK4 stage share it),
   ``state_derivative`` (the three other stages), ``measure``; the first stage's rate from
   those mechanics (``_plant_rate``, the tail of ``derivatives``: pose rate, ``dI/dt``); the
   controller's ``evaluate`` and, at a recorded sample, ``evaluate_recorded``; the rest is
   the loop's own work (the timers' own microsecond per call included).
2. **The loop's own work alone**: the same run with the plant's and the controller's calls
   (and ``_plant_rate``) replaced by stand-ins that return the values of the first sample at
   once, best of ``REPEATS``: what the loop adds per sample (the bound check, the RK4 and
   Euler arithmetic, the voltage queue and, at a recorded sample, the closure residual, the
   condition numbers, the pose error, the reference and the row; a record every fifth
   sample at the study's 200 Hz).

On a shared host the split's figures carry the other processes' interference (a long run
is preempted; the best of a tight loop is not), the stand-in run much less; it is also
given in floor calls (:mod:`pinocchio_floor`, timed beside it), the unit of
``bench_spatial.py``, and at the 5 us reference floor. Run:
``python benchmarks/bench_spatial_split.py [--controller NAME] [--horizon S]``.
"""

from __future__ import annotations

import argparse
import collections
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from pinocchio_floor import REFERENCE_FLOOR_US, host_floor_us

import qbss_pin as qp
from qbss_pin.simulation import spatial_loop
from qbss_pin.simulation.progress import _Progress
from qbss_pin.studies.builders import build_cell, build_controller, build_plant, offset_pose
from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import simulation_options

CELL = "ur5-pair-spatial"
#: Simulated seconds [s].
HORIZON = 0.5
#: Runs of the stand-in loop; the best is reported.
REPEATS = 20
_clock = time.perf_counter


def _timed(totals: dict[str, float], counts: collections.Counter, label: str,
           function: Callable[..., Any], inside: list[int]) -> Callable[..., Any]:  # fmt: skip
    """``function`` with its wall time added to ``totals[label]``.

    The plant's ``mechanics`` called from ``state_derivative`` counts there (``inside``).
    """

    def timed(*args: Any, **kwargs: Any) -> Any:
        name = label
        if label == "plant.mechanics" and inside[0]:
            name = "plant.mechanics within state_derivative"
        outer = label == "plant.state_derivative"
        inside[0] += outer
        start = _clock()
        try:
            return function(*args, **kwargs)
        finally:
            totals[name] += _clock() - start
            counts[name] += 1
            inside[0] -= outer

    return timed


def main(controller: str = "observer", horizon: float = HORIZON) -> dict[str, float]:
    scenario = with_horizon(load_scenario(CELL), horizon)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scenario's gain-condition note
        cell = build_cell(scenario)
        plant = build_plant(scenario, cell)
        law = build_controller(controller, scenario, cell)
    y0 = plant.initial_state(offset_pose(scenario, np.asarray(law.reference(0.0)[0])))
    options = simulation_options(scenario, False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        qp.simulate(plant, law, y0, simulation_options(with_horizon(scenario, 0.01), False))
    totals: dict[str, float] = collections.defaultdict(float)
    counts: collections.Counter = collections.Counter()
    inside = [0]
    for name in ("mechanics", "state_derivative", "measure"):
        setattr(plant, name, _timed(totals, counts, f"plant.{name}", getattr(plant, name), inside))
    for name in ("evaluate", "evaluate_recorded"):
        setattr(law, name, _timed(totals, counts, f"controller.{name}", getattr(law, name),
                                  inside))  # fmt: skip
    original = spatial_loop._SpatialLoop.__init__

    def instrumented(self: Any, *args: Any, **kwargs: Any) -> None:
        original(self, *args, **kwargs)
        for name in ("_plant_rate", "store", "check_state"):
            setattr(self, name, _timed(totals, counts, f"loop.{name}", getattr(self, name),
                                       inside))  # fmt: skip

    spatial_loop._SpatialLoop.__init__ = instrumented  # type: ignore[method-assign]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            start = _clock()
            qp.simulate(plant, law, y0, options)
            wall = _clock() - start
    finally:
        spatial_loop._SpatialLoop.__init__ = original  # type: ignore[method-assign]
    samples = round(horizon * options.rate)
    per = {name: value / samples * 1e6 for name, value in totals.items()}  # [us per sample]
    plant_us = per["loop._plant_rate"] + sum(
        per.get(f"plant.{name}", 0.0) for name in ("mechanics", "state_derivative", "measure")
    )  # the mechanics within state_derivative are in state_derivative
    controller_us = per.get("controller.evaluate", 0.0) + per.get("controller.evaluate_recorded",
                                                                  0.0)  # fmt: skip
    total_us = wall / samples * 1e6
    own_us = total_us - plant_us - controller_us
    print(f"spatial sampled loop, {CELL} scenario, {controller}, {horizon:g} s at "
          f"{options.rate:g} Hz: {total_us:.0f} us per sample ({samples} samples)")  # fmt: skip
    for name in sorted(per):
        print(f"  {name:42s} {per[name]:8.1f} us per sample ({counts[name]} calls, "
              f"{totals[name] / counts[name] * 1e6:.1f} us each)")  # fmt: skip
    print(f"  plant {plant_us:.0f} us, controller {controller_us:.1f} us, the loop's own work "
          f"{own_us:.1f} us per sample (store {per['loop.store']:.1f}, check_state "
          f"{per['loop.check_state']:.1f} of it)")  # fmt: skip
    floor = host_floor_us()
    alone_us = _loop_alone_us(plant, law, y0, options, samples)
    floor = min(floor, host_floor_us())
    print(f"  the loop's own work alone (plant and controller calls as stand-ins, best of "
          f"{REPEATS}): {alone_us:.1f} us per sample = {alone_us / floor:.2f} floor calls "
          f"(host floor {floor:.2f} us; {alone_us / floor * REFERENCE_FLOOR_US:.1f} us at the "
          f"{REFERENCE_FLOOR_US:g} us reference floor)")  # fmt: skip
    return {"sample_us": total_us, "plant_us": plant_us, "controller_us": controller_us,
            "loop_us": own_us, "loop_alone_us": alone_us, "floor_us": floor}  # fmt: skip


def _loop_alone_us(plant: Any, law: Any, y0: np.ndarray, options: Any, samples: int) -> float:
    """Best wall time per sample [us] of the sampled loop with stand-ins for its callees."""
    mech = plant.mechanics(0.0, y0)
    meas = plant.measure(0.0, y0, mech)
    z0 = np.asarray(law.initial_state(meas), dtype=float)
    v, dz = law.evaluate(0.0, z0, meas)
    _, _, signals = law.evaluate_recorded(0.0, z0, meas)
    dy = np.asarray(plant.state_derivative(0.0, y0, v), dtype=float) * 0.0  # the state holds
    dz = np.zeros_like(dz)
    stand_ins = {
        (plant, "mechanics"): lambda t, y: mech,
        (plant, "measure"): lambda t, y, m: meas,
        (plant, "state_derivative"): lambda t, y, u: dy,
        (law, "evaluate"): lambda t, z, m: (v, dz),
        (law, "evaluate_recorded"): lambda t, z, m: (v, dz, signals),
    }
    for (owner, name), function in stand_ins.items():
        setattr(owner, name, function)
    Y0 = np.concatenate([y0, z0])
    best = np.inf
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(REPEATS):  # the driver alone: no set-up, no result assembly
                loop = spatial_loop._SpatialLoop(plant, law, options)
                loop._plant_rate = lambda y, m, u: dy  # type: ignore[method-assign]
                progress = _Progress(options)
                start = time.perf_counter()
                spatial_loop.run_spatial_sampled(loop, Y0, options, progress)
                best = min(best, time.perf_counter() - start)
    finally:
        for owner, name in stand_ins:
            delattr(owner, name)
    return best / samples * 1e6


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="observer",
                        choices=("full", "observer", "full-filtered"))  # fmt: skip
    parser.add_argument("--horizon", type=float, default=HORIZON, help="simulated seconds [s]")
    arguments = parser.parse_args()
    main(arguments.controller, arguments.horizon)
