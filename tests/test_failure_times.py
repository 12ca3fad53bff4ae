"""Failure times: plain floats, and never later than where the solver stopped.

A failed run reports when it failed in three places: ``SimulationError.time``, the
result's ``metadata["failure"]["time_s"]`` and the error message. All are plain Python
floats (JSON and ``repr`` show them as numbers, not ``np.float64(...)``), and a non-finite
derivative met at a trial state of a step the solver rejected is reported at the solver's
stop time, the last time the run reached.
"""

from __future__ import annotations

import re
from types import SimpleNamespace

import pytest

import qbss_pin as qp
from qbss_pin.simulation.continuous import _raise_solver_failure


def test_a_divergence_time_is_a_plain_float_everywhere(tmp_path) -> None:
    scenario = qp.load_scenario("paper")
    cell = qp.build_cell(scenario)
    plant = qp.build_plant(scenario, cell)
    controller = qp.build_controller("observer", scenario, cell)
    y0 = qp.initial_plant_state(scenario, plant)
    options = qp.SimulationOptions(t_final=0.2, limits=qp.DivergenceLimits(max_object_speed=0.05))
    with pytest.raises(qp.DivergenceError) as info:
        qp.simulate(plant, controller, y0, options)
    error = info.value
    assert type(error.time) is float and 0.0 < error.time < 0.2
    failure = error.result.failure
    assert type(failure["time_s"]) is float and failure["time_s"] == error.time
    again = qp.load_result(error.result.save(tmp_path / "failed")).failure
    assert again["time_s"] == error.time


def _loop(t_nan: float) -> SimpleNamespace:
    options = SimpleNamespace(max_step=1e-3, method="BDF")
    return SimpleNamespace(options=options, last_failure=None, last_nonfinite=(t_nan, "currents"))


def _times(message: str) -> list[float]:
    return [float(v) for v in re.findall(r"t = ([0-9.eE+-]+) s", message)]


def test_a_non_finite_trial_state_ahead_of_the_solver_is_reported_at_the_solver_time() -> None:
    t_stop = 0.0125
    with pytest.raises(qp.NonFiniteStateError) as info:
        _raise_solver_failure(_loop(t_stop + 4e-4), t_stop, "step size too small")
    error = info.value
    assert type(error.time) is float and error.time == t_stop
    message = str(error)
    assert message.startswith(f"the currents became non-finite after t = {t_stop:.6g} s")
    assert "trial step" in message and "did not accept" in message
    assert _times(message)[0] == t_stop  # the first time given is the run's, not the trial's


def test_a_non_finite_state_behind_the_solver_keeps_its_own_time() -> None:
    with pytest.raises(qp.NonFiniteStateError) as info:
        _raise_solver_failure(_loop(0.0120), 0.0125, "step size too small")
    assert info.value.time == 0.0120
    assert str(info.value).startswith("the currents became non-finite at t = 0.012 s")
