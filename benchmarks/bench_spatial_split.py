"""Benchmark: where one sample of the spatial sampled-data loop spends its time (issue 27).

``bench_spatial.py`` times the whole ``ur5-pair-spatial`` run and two parts in a tight loop
(the plant's ``derivatives`` at a state whose IK converges at once, the controller's
``evaluate``). This one runs the study's own plant and controller (the scenario, cut to
``--horizon``) with each call the loop makes timed where it happens, so that the IK's
iterations at the RK4 stages are counted where they belong (the plant's calls), and reports
per sample:

- the plant's calls: ``mechanics`` (once per sample: the measurements, the controller and
  the first RK4 stage share it), ``state_derivative`` (the three other stages), ``measure``;
- the first stage's rate from those mechanics (the tail of ``derivatives``: pose rate,
  ``dI/dt``);
- the controller: ``evaluate`` and, at a recorded sample, ``evaluate_recorded``;
- the loop's own work: everything else (the bound checks at every sample, the RK4 and Euler
  arithmetic, the voltage queue and, at recorded samples, the closure residual, the
  condition numbers, the pose error and the row), with ``store`` and ``check_state``
  beside it.

The timers add about a microsecond per timed call, which goes to the loop's share. Run:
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

import qbss_pin as qp
from qbss_pin.simulation import spatial_loop
from qbss_pin.studies.builders import build_cell, build_controller, build_plant, offset_pose
from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import simulation_options

CELL = "ur5-pair-spatial"
#: Simulated seconds [s].
HORIZON = 0.5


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
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[name] += time.perf_counter() - start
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
            start = time.perf_counter()
            qp.simulate(plant, law, y0, options)
            wall = time.perf_counter() - start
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
    return {"sample_us": total_us, "plant_us": plant_us, "controller_us": controller_us,
            "loop_us": own_us}  # fmt: skip


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="observer",
                        choices=("full", "observer", "full-filtered"))  # fmt: skip
    parser.add_argument("--horizon", type=float, default=HORIZON, help="simulated seconds [s]")
    arguments = parser.parse_args()
    main(arguments.controller, arguments.horizon)
