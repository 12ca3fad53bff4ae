"""The sampled loop's plant RK4 in one compiled call per stage (``sampled._PlantRK4``).

Its reference is the plain RK4 of the plant's own right-hand side (``sampled._rk4_plant`` on
``CooperativePlant.state_derivative``): the same states bit for bit, one step or several,
with the first stage given, with the delayed loop's held voltages, with the controller's
Euler update fused in, and the same error at an unreachable stage state. A whole delayed
run with the stepper equals the run without it, every recorded array.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbss_pin.errors import UnreachablePoseError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.resources import urdf_path
from qbss_pin.model.rigid_object import RigidObject
from qbss_pin.plant.cooperative_plant import CURRENT, N_STATES, TWIST, CooperativePlant
from qbss_pin.plant.disturbance import PaperDisturbance
from qbss_pin.simulation import sampled
from qbss_pin.simulation.kernels.loop import loop_rate_into
from qbss_pin.simulation.loop import _NO_STATES
from qbss_pin.simulation.sampled import _PlantRK4, _rk4_plant
from qbss_pin.studies.builders import build_cell, build_plant, initial_plant_state
from qbss_pin.studies.scenario import load_scenario, with_horizon, with_values
from qbss_pin.studies.study import simulate_scenario

RNG = np.random.default_rng(26)


def _plant_and_state(disturbance=None):
    scenario = load_scenario("paper-sampled-1khz")
    cell = build_cell(scenario)
    plant = CooperativePlant(cell, disturbance or PaperDisturbance())
    y = initial_plant_state(scenario, plant)
    y[TWIST] = RNG.normal(scale=[0.2, 0.2, 0.3])
    y[CURRENT] += RNG.normal(scale=0.3, size=6)
    return plant, y, plant.resistance * y[CURRENT] + RNG.normal(scale=2.0, size=6)


@pytest.mark.parametrize("steps", [1, 2, 4])
@pytest.mark.parametrize("held", [False, True])
@pytest.mark.parametrize("disturbance", [PaperDisturbance(), lambda t: np.full(6, np.sin(t))])
def test_the_stepper_equals_rk4_on_state_derivative_bitwise(steps, held, disturbance):
    """Also for a disturbance without ``write_into`` (read through ``disturbance_at``)."""
    plant, y, v = _plant_and_state(disturbance)
    t, period = 0.4137, 1e-3
    h = period / steps
    k1 = plant.state_derivative(t, y, v)
    qd = _NO_STATES
    if held:  # the delayed loop: k1 of the commanded voltages, the plant driven by held ones
        commanded = v + 3.0
        k1 = plant.state_derivative(t, y, commanded)
        qd = plant.mechanics(t, y).qd
    reference = _rk4_plant(plant, t, y.copy(), v, h, steps)  # every stage evaluated itself
    stepper = _PlantRK4(plant)
    np.testing.assert_array_equal(stepper.integrate(t, y, v, h, steps, k1, qd), reference)
    # the controller's Euler update in the last stage's call
    z, dz = RNG.normal(size=7), RNG.normal(size=7)
    Y_next = stepper.integrate(t, y, v, h, steps, k1, qd, (z, period, dz))
    np.testing.assert_array_equal(Y_next[:N_STATES], reference)
    np.testing.assert_array_equal(Y_next[N_STATES:], z + period * dz)


def test_the_first_stage_with_held_voltages_is_the_loops_current_rate():
    """``qd`` given: k1's current rates are recomputed for the held voltages, as
    ``loop_rate_into`` gives them (and k1's other entries are kept)."""
    plant, y, v = _plant_and_state()
    k1 = plant.state_derivative(0.1, y, v + 5.0)
    qd = plant.mechanics(0.1, y).qd
    expected = k1.copy()
    loop_rate_into(y, k1[3:6].copy(), qd, v, _NO_STATES, plant._motor_table, expected)
    np.testing.assert_array_equal(expected, plant.state_derivative(0.1, y, v))
    a = _PlantRK4(plant).integrate(0.1, y, v, 1e-3, 1, k1, qd).copy()
    np.testing.assert_array_equal(a, _PlantRK4(plant).integrate(0.1, y, v, 1e-3, 1, expected))


def test_an_unreachable_stage_state_raises_the_plants_error():
    plant, y, v = _plant_and_state()
    k1 = plant.state_derivative(0.0, y, v)
    k1[3] = 1e9  # the object flies out of reach within the step
    with pytest.raises(UnreachablePoseError) as general:
        _rk4_plant(plant, 0.0, y, v, 1e-3, 1, k1)
    with pytest.raises(UnreachablePoseError) as fused:
        _PlantRK4(plant).integrate(0.0, y, v, 1e-3, 1, k1)
    assert str(fused.value) == str(general.value)


def test_plants_the_stepper_does_not_reproduce_keep_the_plain_rk4():
    scenario = load_scenario("paper-sampled-1khz")
    cell = build_cell(scenario)
    plant = build_plant(scenario, cell)
    assert _PlantRK4.usable(plant)

    class Stiffer(CooperativePlant):
        def state_derivative(self, t, y, v):
            return 2.0 * super().state_derivative(t, y, v)

    assert not _PlantRK4.usable(Stiffer(cell, PaperDisturbance()))
    patched = build_plant(scenario, cell)
    patched.state_derivative = lambda t, y, v: np.zeros(12)  # an instance's own method
    assert not _PlantRK4.usable(patched)
    # current limits clip the voltages at each stage's joint rates: the plain RK4 does that
    limited = CooperativeCell(
        arm_urdfs=(urdf_path("arm_left"), urdf_path("arm_right")),
        base_poses=((-0.7, 0.5, 0.0), (0.7, 0.5, 0.0)),
        rigid_object=RigidObject.box(1.0, (0.5, 0.1, 0.05)),
        grasp_offsets=((-0.25, 0.0), (0.25, 0.0)),
        grasp_angles=(0.0, math.pi),
        elbows=(-1, 1),
        motors=DCMotor(current_limit=5.0),
    )
    assert not _PlantRK4.usable(CooperativePlant(limited, PaperDisturbance()))


@pytest.mark.parametrize("substep", [1e-3, 4e-4])
def test_a_delayed_run_is_bitwise_the_same_without_the_stepper(monkeypatch, substep):
    """``paper-sampled-1khz`` (one sample of delay, the digital law), 0.1 s, each
    controller: every recorded array equal with the stepper and with the plain RK4."""
    scenario = with_values(
        with_horizon(load_scenario("paper-sampled-1khz"), 0.1), {"simulation.substep": substep}
    )
    for name in ("full", "observer"):
        fused = simulate_scenario(scenario, name, progress=False)
        with monkeypatch.context() as m:
            m.setattr(sampled._PlantRK4, "usable", staticmethod(lambda plant: False))
            plain = simulate_scenario(scenario, name, progress=False)
        assert fused.metadata["rhs_evaluations"] == plain.metadata["rhs_evaluations"]
        for field in ("t", "x_o", "xd_o", "xdd_o", "q", "qd", "currents", "voltages",
                      "voltage_commands", "tau", "tau_d", "F", "F_I", "closure_residual",
                      "controller_states"):  # fmt: skip
            np.testing.assert_array_equal(getattr(fused, field), getattr(plain, field), field)
        for key, value in plain.signals.items():
            np.testing.assert_array_equal(fused.signals[key], value, key)
