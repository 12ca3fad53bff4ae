"""A controller reads only its measurements and the cell's kinematics, never the dynamics.

Every controller is built on a proxy of the cooperative cell that lets through only the
kinematic attributes a real controller may compute from its encoders (Jacobians, grasp
geometry, the voltage map, the motor list) and fails the test on anything else, in particular
the plant's dynamics (``object_space_dynamics``, ``forward_dynamics``,
``closed_chain_dynamics``) and the Pinocchio ``model`` / ``data``. The observer-based
controller must not read the object twist (nor joint rates or currents): its outputs are
the same when they are NaN. The full-state controllers do read the twist.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.plant.measurements import Measurements
from qbss_pin.studies.builders import build_cell, build_controller, build_plant
from qbss_pin.studies.scenario import Scenario, load_scenario, with_horizon
from qbss_pin.studies.study import run_controller

CONTROLLERS = ("full", "observer", "full-filtered")
KINEMATIC_ATTRIBUTES = frozenset(
    {
        "task_space_voltages_from_jacobians",
        "grasp_offsets",
        "motors",
        "grasp_matrix",
        "planar_jacobians",
    }
)


class KinematicsOnlyCell:
    """Wraps a :class:`CooperativeCell`; any non-kinematic attribute fails the test."""

    def __init__(self, cell: CooperativeCell) -> None:
        object.__setattr__(self, "_cell", cell)
        object.__setattr__(self, "accessed", set())

    def __getattr__(self, name: str):
        if name in KINEMATIC_ATTRIBUTES:
            self.accessed.add(name)
            return getattr(self._cell, name)
        raise AssertionError(f"a controller accessed cell.{name}: not a kinematic quantity")

    def __setattr__(self, name: str, value) -> None:
        raise AssertionError(f"a controller tried to set cell.{name}")


@cache
def scenario() -> Scenario:
    return load_scenario("paper")


@cache
def real_cell() -> CooperativeCell:
    return build_cell(scenario())


def measurements(t: float = 2.9, seed: int = 0) -> Measurements:
    """Realistic readings near the desired path at ``t``."""
    cell = real_cell()
    rng = np.random.default_rng(seed)
    x_d, xd_d, _ = build_controller("full", scenario(), cell).trajectory.evaluate(t)
    x_o = x_d + rng.normal(scale=[5e-3, 5e-3, 3e-3])
    xd_o = xd_d + rng.normal(scale=[3e-2, 3e-2, 1e-2])
    q = cell.ik(x_o)
    qd = cell.joint_velocities(x_o, xd_o, q)
    F_I = cell.internal_force(x_o, rng.normal(scale=0.5, size=6))
    currents = build_plant(scenario(), cell).holding_currents(x_o) + rng.normal(0, 0.05, 6)
    return Measurements(t, x_o, xd_o, q, qd, F_I, currents, cell.planar_jacobians(q))


def outputs(ctrl, meas: Measurements, z: np.ndarray) -> dict[str, np.ndarray]:
    """Everything a controller computes from ``meas`` at state ``z``, as arrays."""
    v, dz = ctrl.evaluate(meas.t, z, meas)
    out = {"v": v, "dz": dz, "z0": ctrl.initial_state(meas)}
    for key, value in ctrl.signals(meas.t, z, meas).items():
        out[f"signal:{key}"] = np.asarray(value)
    jac = ctrl.state_jacobian(meas.t, z, meas)
    if jac is not None:
        out["dv_dz"], out["dzdot_dz"] = jac
    return out


def state(ctrl, meas: Measurements, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z = ctrl.initial_state(meas) + rng.normal(scale=0.3, size=ctrl.n_states)
    return z


def test_the_proxy_refuses_the_dynamics() -> None:
    proxy = KinematicsOnlyCell(real_cell())
    for name in ("object_space_dynamics", "forward_dynamics", "closed_chain_dynamics",
                 "model", "data", "holding_torques", "M_o"):  # fmt: skip
        with pytest.raises(AssertionError, match=name):
            getattr(proxy, name)
    assert proxy.grasp_offsets is real_cell().grasp_offsets


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_uses_only_kinematics(name: str) -> None:
    proxy = KinematicsOnlyCell(real_cell())
    ctrl = build_controller(name, scenario(), proxy)  # type: ignore[arg-type]
    reference = build_controller(name, scenario(), real_cell())
    for t, seed in ((0.0, 0), (2.9, 1), (13.4, 2)):
        meas = measurements(t, seed)
        z = state(reference, meas, seed)
        got = outputs(ctrl, meas, z)
        want = outputs(reference, meas, z)
        assert got.keys() == want.keys()
        for key in want:
            assert np.all(np.isfinite(got[key])), (name, key)
            np.testing.assert_array_equal(got[key], want[key], err_msg=f"{name}: {key}")
    ctrl.sampled_data_warnings(1000.0)  # reads the motors only
    assert "task_space_voltages_from_jacobians" in proxy.accessed


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_on_the_proxy_runs_a_short_simulation(name: str) -> None:
    """The same in a real closed loop (the plant keeps its own, real cell)."""
    short = with_horizon(scenario(), 0.05)
    ctrl = build_controller(name, short, KinematicsOnlyCell(build_cell(short)))  # type: ignore[arg-type]
    result = run_controller(short, name, controller=ctrl, progress=False)
    assert result.completed, result.failure
    assert result.t[-1] == pytest.approx(0.05)


def _with(meas: Measurements, **nan_fields: bool) -> Measurements:
    return meas._replace(**{k: np.full_like(getattr(meas, k), np.nan) for k in nan_fields})


@pytest.mark.parametrize("basis_input", ["time", "error"])
def test_observer_does_not_read_the_twist(basis_input: str) -> None:
    """Also with the error basis input, whose ``Z_dot`` needs an error rate: the observer's."""
    s = load_scenario("paper", [f"approximator.basis_input={basis_input}"])
    ctrl = build_controller("observer", s, real_cell())
    for t, seed in ((0.0, 0), (5.5, 1)):
        meas = measurements(t, seed)
        z = state(ctrl, meas, seed)
        want = outputs(ctrl, meas, z)
        got = outputs(ctrl, _with(meas, xd_o=True), z)
        for key in want:
            assert np.all(np.isfinite(got[key])), key
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def test_observer_needs_no_velocity_at_all() -> None:
    """Neither joint rates nor currents (which would carry the velocity through the
    back-EMF) are read either: the observer's only velocity information is its estimate."""
    ctrl = build_controller("observer", scenario(), real_cell())
    meas = measurements(7.1, 3)
    z = state(ctrl, meas, 3)
    want = outputs(ctrl, meas, z)
    got = outputs(ctrl, _with(meas, xd_o=True, qd=True, currents=True), z)
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


@pytest.mark.parametrize("name", ["full", "full-filtered"])
def test_full_state_controllers_read_the_twist(name: str) -> None:
    ctrl = build_controller(name, scenario(), real_cell())
    meas = measurements(3.3, 4)
    z = state(ctrl, meas, 4)
    v, dz = ctrl.evaluate(meas.t, z, meas)
    moved = meas._replace(xd_o=meas.xd_o + np.array([0.01, -0.02, 0.005]))
    v2, dz2 = ctrl.evaluate(moved.t, z, moved)
    assert np.max(np.abs(v2 - v)) > 1e-3, name  # K_v e_dot in u
    assert np.max(np.abs(dz2 - dz)) > 1e-3, name  # e_dot in the adaptation law
    v_nan, _ = ctrl.evaluate(meas.t, z, _with(meas, xd_o=True))
    assert not np.all(np.isfinite(v_nan)), name
    # but not the joint rates or the currents
    got = outputs(ctrl, _with(meas, qd=True, currents=True), z)
    for key, value in outputs(ctrl, meas, z).items():
        np.testing.assert_array_equal(got[key], value, err_msg=f"{name}: {key}")
