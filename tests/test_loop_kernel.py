"""The compiled closed-loop right-hand side (loop_kernel) against the general path.

The general path (the plant's mechanics and measurements, the controller's ``evaluate``, the
voltage limit, the assembly) is the reference: the compiled law must give the same numbers bit
for bit, for every shipped controller and setting, and must stand aside whenever it would not
reproduce that path (noisy sensors, state-dependent regressors, subclasses).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.pd_controller import TaskSpacePID
from qbss_pin.control.trajectories import ConstantPose, Lemniscate, PaperPrintedPath
from qbss_pin.errors import NonFiniteStateError
from qbss_pin.plant.cooperative_plant import CURRENT, N_STATES, POSE, TWIST, CooperativePlant
from qbss_pin.plant.disturbance import NoDisturbance, PaperDisturbance
from qbss_pin.plant.measurements import SensorNoise
from qbss_pin.simulation.engine import simulate
from qbss_pin.simulation.loop import _Loop
from qbss_pin.simulation.options import CompiledLawWarning, SimulationOptions
from qbss_pin.simulation.result import ARRAY_FIELDS
from qbss_pin.studies.builders import (
    build_cell,
    build_controller,
    build_plant,
    initial_plant_state,
    simulation_options,
)
from qbss_pin.studies.scenario import load_scenario

CONTROLLERS = ("pid", "full", "observer", "full-filtered")


def setup(name, voltage_limit=None, **changes):
    """Plant and controller of the paper scenario; ``changes`` go to the adaptation section."""
    scenario = load_scenario("paper")
    basis_input = changes.pop("basis_input", None)
    if changes:
        scenario = dataclasses.replace(
            scenario, adaptation=dataclasses.replace(scenario.adaptation, **changes)
        )
    if basis_input is not None:
        scenario = dataclasses.replace(
            scenario,
            approximator=dataclasses.replace(scenario.approximator, basis_input=basis_input),
        )
    cell = build_cell(scenario)
    plant = build_plant(scenario, cell)
    if voltage_limit is not None:
        plant = CooperativePlant(cell, plant.disturbance, voltage_limit=voltage_limit)
    if name == "pid":
        F_Id = [1, -2, 0.1, -1, 2, -1.1]  # internal: J_o^T F_Id = 0 at phi = 0
        controller = TaskSpacePID(cell, Lemniscate(), k_internal=100.0, F_Id=F_Id)
    else:
        controller = build_controller(name, scenario, cell)
    return scenario, plant, controller


def states(scenario, plant, controller, count, seed):
    """Loop states around the start: moving object, perturbed currents and controller."""
    rng = np.random.default_rng(seed)
    y0 = initial_plant_state(scenario, plant)
    z0 = controller.initial_state(plant.measure(0.0, y0, plant.mechanics(0.0, y0)))
    for _ in range(count):
        Y = np.concatenate([y0, z0])
        Y[POSE] += rng.normal(scale=[0.01, 0.01, 0.02])
        Y[TWIST] = rng.normal(scale=[0.2, 0.2, 0.3])
        Y[CURRENT] += rng.normal(scale=0.5, size=6)
        Y[N_STATES:] += rng.normal(scale=0.05, size=len(z0))
        yield Y


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"voltage_limit": 2.0},
        {"kappa": 0.4},
        {"basis_input": "phase"},
        {"enabled": False},
    ],
    ids=["default", "saturated", "kappa", "phase", "no-adaptation"],
)
@pytest.mark.parametrize("name", CONTROLLERS)
def test_compiled_rhs_equals_the_general_path_bitwise(name, settings):
    scenario, plant, controller = setup(name, **dict(settings))
    loop = _Loop(plant, controller, SimulationOptions())
    assert loop._law is not None
    saturated = 0
    for k, Y in enumerate(states(scenario, plant, controller, 12, seed=len(settings))):
        t = 0.37 * k if k % 3 else 0.37 * (k - 1)  # new times and repeated ones
        compiled = loop.rhs(t, Y)
        general = loop._evaluated_rate(t, Y)
        np.testing.assert_array_equal(compiled, general)
        v = loop.evaluate(t, Y[:N_STATES], Y[N_STATES:])[3]  # applied (limited) voltages
        k1, v_held, dz = loop.compiled_sample(t, Y)  # what the sampled-data loop takes
        np.testing.assert_array_equal(v_held, v)
        np.testing.assert_array_equal(np.concatenate([k1, dz]), general)
        saturated += int(np.any(np.abs(v) >= 2.0))
    assert loop._rate is loop._law_rate  # the first-call check passed
    if "voltage_limit" in settings:
        assert saturated > 0  # the limit was active in some states


@pytest.mark.parametrize(
    "settings",
    [{}, {"voltage_limit": 2.0}, {"kappa": 0.4}, {"basis_input": "phase"}],
    ids=["default", "saturated", "kappa", "phase"],
)
@pytest.mark.parametrize("name", CONTROLLERS)
def test_a_compiled_record_equals_the_general_record_bitwise(name, settings):
    """Every recorded field and signal, through the compiled law and through the methods."""
    scenario, plant, controller = setup(name, **dict(settings))
    compiled = _Loop(plant, controller, SimulationOptions())
    general = _Loop(plant, controller, SimulationOptions())
    assert compiled._record_signals is not None
    general._record_signals = None  # the methods: plant._mechanics, evaluate_recorded, ...
    compiled._evaluated_record = lambda t, Y: pytest.fail(f"general record at t = {t}")
    for k, Y in enumerate(states(scenario, plant, controller, 10, seed=7 + len(settings))):
        t = 0.29 * k if k % 4 else 0.29 * (k - 1)  # new times and repeated ones
        compiled.rhs(t + 0.001, Y)  # the workspaces hold another evaluation before the record
        compiled.record(t, Y)
        general.record(t, Y)
    assert compiled._rate is compiled._law_rate  # no fallback on the way
    a, b = compiled.result({}), general.result({})
    assert len(a) == len(b) == 10
    for key in ("t", *ARRAY_FIELDS, "controller_states"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert list(a.signals) == list(b.signals) and (name == "pid") == (not a.signals)
    for key in a.signals:
        np.testing.assert_array_equal(a.signals[key], b.signals[key], err_msg=key)


def test_a_recorded_sample_lends_its_evaluation_to_the_sample_that_follows():
    """The sampled-data loop records, then runs the controller at the same (t, Y): one call."""
    scenario, plant, controller = setup("full", voltage_limit=3.0)
    loop = _Loop(plant, controller, simulation_options(load_scenario("paper-sampled-1khz")))
    Y = next(states(scenario, plant, controller, 1, seed=3))
    fresh = loop.compiled_sample(0.2, Y)
    loop.record(0.2, Y)
    recorded = loop._recorded_sample[2]
    shared = loop.compiled_sample(0.2, Y)
    assert np.shares_memory(shared[0], recorded)  # the record's dY/dt
    for a, b in zip(fresh, shared, strict=True):
        np.testing.assert_array_equal(a, b)
    again = loop.compiled_sample(0.2, Y)  # taken once: the next call evaluates
    assert not np.shares_memory(again[0], shared[0])
    other = loop.compiled_sample(0.2, Y.copy())  # another array: evaluated, not lent
    for a, b in zip(fresh, other, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_a_whole_run_is_bitwise_the_same_with_and_without_the_compiled_law(name, monkeypatch):
    scenario, plant, controller = setup(name, voltage_limit=20.0)
    y0 = initial_plant_state(scenario, plant)
    options = SimulationOptions(t_final=0.3)
    compiled = simulate(plant, controller, y0, options)
    monkeypatch.setattr(_Loop, "_compiled_law", staticmethod(lambda plant, controller: None))
    general = simulate(plant, controller, y0, options)
    assert compiled.metadata["rhs_evaluations"] == general.metadata["rhs_evaluations"]
    assert_same_results(compiled, general)


def assert_same_results(a, b):
    """Every recorded array of two results, bit for bit."""
    assert len(a) == len(b)
    for key in ("t", *ARRAY_FIELDS, "controller_states"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert list(a.signals) == list(b.signals)
    for key in a.signals:
        np.testing.assert_array_equal(a.signals[key], b.signals[key], err_msg=key)


@pytest.mark.parametrize("name", ["full", "observer", "full-filtered"])
def test_a_sampled_run_is_bitwise_the_same_with_and_without_the_compiled_law(name, monkeypatch):
    """The 1 kHz study's sample map takes the controller's law from the compiled call."""
    scenario = load_scenario("paper-sampled-1khz")
    cell = build_cell(scenario)
    plant = CooperativePlant(cell, build_plant(scenario, cell).disturbance, voltage_limit=20.0)
    controller = build_controller(name, scenario, cell)
    y0 = initial_plant_state(scenario, plant)
    options = dataclasses.replace(simulation_options(scenario), t_final=0.2)
    calls = []
    original = _Loop.compiled_sample
    monkeypatch.setattr(
        _Loop, "compiled_sample", lambda self, t, Y: calls.append(t) or original(self, t, Y)
    )
    compiled = simulate(plant, controller, y0, options)
    assert compiled.completed
    # every sample's controller evaluation (and the start's stability check) was compiled
    assert sorted(set(calls)) == [k * (1.0 / 1000.0) for k in range(200)]
    monkeypatch.setattr(_Loop, "_compiled_law", staticmethod(lambda plant, controller: None))
    general = simulate(plant, controller, y0, options)
    assert compiled.metadata["rhs_evaluations"] == general.metadata["rhs_evaluations"] == 600
    assert_same_results(compiled, general)


class DoubledRegressor(Regressor):
    """A regressor subclass: the compiled law must take it through its ``evaluate``."""

    def evaluate(self, t, e, e_dot):
        Z, Z_dot = super().evaluate(t, e, e_dot)
        return 2.0 * Z, 2.0 * Z_dot


@pytest.mark.parametrize("name", CONTROLLERS)
def test_the_time_inputs_without_a_writer_go_through_their_own_methods(name):
    """A trajectory and a disturbance without ``write_into``, a regressor subclass."""
    scenario, plant, controller = setup(name)
    plant = CooperativePlant(plant.cell, lambda t: np.full(6, 0.3 * math.sin(3.0 * t)))
    controller.trajectory = ConstantPose((0.02, 1.6, 0.05))
    if name != "pid":
        r = controller.regressor
        controller.regressor = DoubledRegressor(r.basis, r.basis_input, r.time_scale)
    compiled = _Loop(plant, controller, SimulationOptions())
    general = _Loop(plant, controller, SimulationOptions())
    general._rate = general._record_signals = None
    for k, Y in enumerate(states(scenario, plant, controller, 6, seed=11)):
        t = 0.41 * k
        np.testing.assert_array_equal(compiled.rhs(t, Y), general.rhs(t, Y))
        compiled.record(t, Y)
        general.record(t, Y)
    assert compiled._rate is compiled._law_rate
    assert_same_results(compiled.result({}), general.result({}))


@pytest.mark.parametrize(
    "source",
    [
        PaperDisturbance(),
        PaperDisturbance(scale=-2.5),
        NoDisturbance(),
        Lemniscate(),
        PaperPrintedPath(center=(0.1, 1.5), amplitude=(0.3, 0.2), phase=1.0),
    ],
    ids=["paper", "scaled", "none", "lemniscate", "printed"],
)
def test_write_into_writes_what_a_call_returns(source):
    for t in (0.0, 0.37, 2.0, 19.99):
        if hasattr(source, "evaluate"):
            expected, out = np.stack(source.evaluate(t)), np.full((3, 3), np.nan)
        else:
            expected, out = source(t), np.full(6, np.nan)
        source.write_into(t, out)
        np.testing.assert_array_equal(out, expected)


@pytest.mark.filterwarnings("ignore::qbss_pin.approximation.regressor.TimeScaleWarning")
@pytest.mark.parametrize("basis_input", ["time", "phase"])
def test_a_regressor_writes_what_it_evaluates(basis_input):
    _, _, controller = setup("observer", basis_input=basis_input)
    regressor = controller.regressor
    Z, Z_dot = np.full(regressor.size, np.nan), np.full(regressor.size, np.nan)
    for t in (0.0, 0.37, 7.5, 20.0, 25.0):
        regressor.write_into(t, Z, Z_dot)
        expected = regressor.evaluate(t, np.zeros(3), np.zeros(3))
        np.testing.assert_array_equal(Z, expected[0])
        np.testing.assert_array_equal(Z_dot, expected[1])


class Offset(TaskSpacePID):
    """A subclass that changes the law: the compiled PID must not be used for it."""

    def evaluate(self, t, z, meas):
        v, dz = super().evaluate(t, z, meas)
        return v + 0.5, dz


class ShiftedReference(TaskSpacePID):
    def reference(self, t):
        x, xd, xdd = super().reference(t)
        return x + 0.001, xd, xdd


class BiasedSensors(CooperativePlant):
    def _measure(self, t, y, mech, F_I):
        return super()._measure(t, y, mech, F_I + 1.0)


def test_the_compiled_law_stands_aside_where_it_would_not_reproduce_the_general_path():
    scenario, plant, pid = setup("pid")
    cell = plant.cell
    # noisy sensors: the measurements are not the true state
    noisy = CooperativePlant(cell, PaperDisturbance(), sensor_noise=SensorNoise(force_std=0.1))
    assert _Loop(noisy, pid, SimulationOptions())._law is None
    # controllers and plants whose subclasses override what the law reproduces
    for controller in (Offset(cell, Lemniscate()), ShiftedReference(cell, Lemniscate())):
        assert _Loop(plant, controller, SimulationOptions())._law is None
    assert _Loop(BiasedSensors(cell, PaperDisturbance()), pid, SimulationOptions())._law is None
    # a regressor of the tracking error depends on the state, not on time alone
    for name in ("full", "observer", "full-filtered"):
        _, plant_e, controller = setup(name, basis_input="error")
        assert _Loop(plant_e, controller, SimulationOptions())._law is None
    # and the general path still runs those: the offset shows in the voltages
    y = initial_plant_state(scenario, plant)
    Y = np.concatenate([y, np.zeros(3)])
    a = _Loop(plant, Offset(cell, Lemniscate()), SimulationOptions()).rhs(0.0, Y)
    b = _Loop(plant, TaskSpacePID(cell, Lemniscate()), SimulationOptions()).rhs(0.0, Y)
    np.testing.assert_allclose(a[CURRENT] - b[CURRENT], 0.5 / plant.inductance, rtol=1e-9)


def test_an_unreachable_pose_gives_nan_and_the_failure():
    scenario, plant, controller = setup("full")
    loop = _Loop(plant, controller, SimulationOptions())
    Y = next(states(scenario, plant, controller, 1, seed=1))
    Y[0] += 5.0  # far outside both workspaces
    out = loop.rhs(0.1, Y)
    assert out.shape == (loop.n,) and np.all(np.isnan(out))
    assert loop.last_failure is not None and loop.last_failure[0] == 0.1
    assert "arm" in str(loop.last_failure[1])
    # as the general path: the same failure, and the NaN kept for the Jacobian's reuse
    general = _Loop(plant, controller, SimulationOptions())
    general._rate = None
    np.testing.assert_array_equal(general.rhs(0.1, Y), out)
    assert str(general.last_failure[1]) == str(loop.last_failure[1])
    assert [t for t, _, _ in general._recent_rhs] == [t for t, _, _ in loop._recent_rhs]


def test_a_non_finite_rate_is_named_by_the_general_path():
    scenario, plant, _ = setup("pid")
    controller = TaskSpacePID(plant.cell, Lemniscate())
    controller.F_Id = np.array([np.nan, 0, 0, 0, 0, 0])  # past the constructor's check
    loop = _Loop(plant, controller, SimulationOptions())
    Y = np.concatenate([initial_plant_state(scenario, plant), np.zeros(3)])
    out = loop.rhs(0.0, Y)
    assert np.isnan(out[CURRENT]).any()
    assert loop.last_nonfinite == (0.0, "voltages (controller output)")
    with pytest.raises(NonFiniteStateError):
        simulate(plant, controller, Y[:N_STATES], SimulationOptions(t_final=0.01))


def test_a_compiled_law_that_disagrees_is_dropped_with_a_warning():
    """What a stale Numba cache (old physics in a cached kernel) would look like."""
    scenario, plant, controller = setup("full")
    loop = _Loop(plant, controller, SimulationOptions())
    good = loop._law_rate

    def stale(*args):
        total = good(*args)
        args[-1][3] += 1e-9  # one object acceleration off
        return total + 1e-9

    loop._law_rate = stale
    Y = next(states(scenario, plant, controller, 1, seed=2))
    with pytest.warns(CompiledLawWarning, match=r"controller 'full' differs .*__pycache__"):
        out = loop.rhs(0.2, Y)
    np.testing.assert_array_equal(out, loop._evaluated_rate(0.2, Y))
    assert loop._rate is None  # the rest of the run takes the general path
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(loop.rhs(0.3, Y), loop._evaluated_rate(0.3, Y))
