"""The spatial controllers' compiled law and the spatial sampled loop (issue 27, "Speed").

- the SE(3) pieces of :mod:`qbss_pin.control.spatial_kernels` against Pinocchio: ``log3``
  (near the identity, generic, near and at a half turn), the quaternion conversions both ways;
- the compiled path of ``SpatialLemniscate`` against its NumPy/Pinocchio terms;
- the law kernels' grasp-matrix pseudo-inverse against ``numpy.linalg.pinv`` (1e-12);
- each shipped law's compiled ``law``/``evaluate``/``evaluate_recorded`` against the
  straightforward NumPy formulation (``_general_law``, the controller's methods) at random
  states: (18) and the digital law (anti-windup on and off), ``kappa > 0``, the error input of
  the regressor, the posture term of the redundant Panda pair; to 1e-10 relative;
- a subclass that overrides a piece is run through its methods;
- the sampled loop's compiled checks (condition numbers, closure residual, bounds) are the
  NumPy ones; its first RK4 stage from the sample's own mechanics is the plant's
  ``derivatives`` bit for bit, and 0.1 s sampled runs of the ``ur5-pair-spatial`` study end at
  the object poses that the straightforward code (before the fast paths) gave, to 1e-9.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

import qbss_pin as qp
from qbss_pin.control.internal_force import DigitalInternalWrenchLaw
from qbss_pin.control.spatial_adaptive_controller import (
    SpatialFilteredErrorController,
    SpatialFullStateController,
    SpatialObserverController,
)
from qbss_pin.control.spatial_kernels import (
    _right_pseudo_inverse,
    log3_into,
    quaternion_rotation_into,
    rotation_quaternion_into,
)
from qbss_pin.control.spatial_trajectories import SpatialLemniscate
from qbss_pin.model.spatial_arm import placement_pose, pose_placement
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.simulation.kernels.spatial import condition_numbers_into
from qbss_pin.simulation.options import SimulationOptions
from qbss_pin.simulation.spatial_loop import _SpatialLoop
from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import simulate_scenario

_LAWS = (SpatialFullStateController, SpatialObserverController, SpatialFilteredErrorController)


def _rotations(rng: np.random.Generator) -> list[np.ndarray]:
    """Rotations at every regime of ``log3``: identity, tiny, generic, near and at pi."""
    out = [np.eye(3)]
    for angle in (1e-9, 3e-6, 1e-4, 0.3, 1.0, 2.5, np.pi - 1e-3, np.pi - 1e-7, np.pi):
        for _ in range(4):
            axis = rng.normal(size=3)
            out.append(pin.exp3(angle * axis / np.linalg.norm(axis)))
    out += [pin.exp3(rng.normal(size=3)) for _ in range(40)]
    return out


def test_log3_and_the_quaternion_maps_are_pinocchios():
    rng = np.random.default_rng(3)
    for R in _rotations(rng):
        out = np.empty(3)
        log3_into(np.ascontiguousarray(R), out)
        expected = pin.log3(R)
        if np.linalg.norm(expected) > np.pi - 1e-6:  # at a half turn: +-axis are the same
            assert np.allclose(pin.exp3(out), R, atol=1e-12)
        else:
            assert np.allclose(out, expected, rtol=1e-12, atol=1e-15)
        quat = np.empty(4)
        rotation_quaternion_into(np.ascontiguousarray(R), quat)
        assert np.allclose(quat, pin.Quaternion(R).coeffs(), atol=1e-15)
        pose = placement_pose(pin.SE3(R, rng.normal(size=3)))
        pose[3:] *= rng.uniform(0.5, 2.0)  # not unit: both normalise
        back = np.empty((3, 3))
        quaternion_rotation_into(pose, back)
        assert np.allclose(back, pose_placement(pose).rotation, atol=1e-15)


def test_the_grasp_matrix_pseudo_inverse_is_numpys():
    rng = np.random.default_rng(12)
    for _ in range(50):
        G = np.zeros((6, 12))
        for i in range(2):  # [[I, 0], [[rho_i]x, I]] per grasp, as the law kernels build it
            rho = rng.uniform(-0.5, 0.5, 3)
            G[:, 6 * i : 6 * i + 6] = np.eye(6)
            G[3:, 6 * i : 6 * i + 3] = pin.skew(rho)
        reference = np.linalg.pinv(G)
        assert np.abs(_right_pseudo_inverse(G) - reference).max() <= 1e-12 * np.abs(reference).max()
    G[0, 0] = np.nan  # not a grasp matrix: NaN, which the loop reports as non-finite voltages
    assert np.isnan(_right_pseudo_inverse(G)).all()


def test_the_compiled_lemniscate_is_its_numpy_formulation():
    path = SpatialLemniscate(center=(0.1, -0.2, 0.45), amplitude=(0.15, 0.12),
                             plane_rotation=(0.5, 0.2, -0.3), rotation=(0.3, -1.2, 2.0),
                             angles=(0.26, 0.3))  # fmt: skip
    for t in np.random.default_rng(0).uniform(0.0, 20.0, 50):
        pose, twist, twist_dot = path.evaluate(t)
        R, p, v, a, w, wdot = path._terms(t)
        assert np.allclose(pose, np.concatenate([p, pin.Quaternion(R).coeffs()]), atol=1e-14)
        assert np.allclose(twist, np.concatenate([v, w]), atol=1e-14)
        assert np.allclose(twist_dot, np.concatenate([a, wdot]), atol=1e-14)


def _cell_and_plant(name: str):
    described = load_spatial_cell_description(name)
    cell = described.build()
    return described, cell, SpatialPlant(cell, voltage_limit=48.0)


def _random_measurements(described, plant, rng, n: int):
    """``n`` measurements at random poses near the nominal one, moving, with random currents."""
    out = []
    for _ in range(n):
        offset = pin.SE3(pin.exp3(rng.normal(0, 0.05, 3)), rng.normal(0, 0.02, 3))
        y = plant.initial_state(described.nominal_pose * offset)
        y[plant.TWIST] = rng.normal(0, 0.1, 6)
        y[plant.CURRENT] += rng.normal(0, 0.5, plant.cell.nq)
        t = float(rng.uniform(0.0, 20.0))
        out.append((t, plant.measure(t, y, plant.mechanics(t, y))))
    return out


_SETTINGS = {
    "paper's (18)": {"kappa": 0.0},
    "digital law": {"kappa": 0.0, "digital": 1e6},
    "digital law, saturated": {"kappa": 0.0, "digital": 0.5},
    "kappa, error input": {"kappa": 0.3, "error_input": True},
}


@pytest.mark.parametrize("setting", sorted(_SETTINGS))
@pytest.mark.parametrize("cls", _LAWS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("cell_name", ["ur5-pair-spatial", "panda-pair-spatial"])
def test_the_compiled_law_is_the_numpy_formulation(cell_name, cls, setting):
    options = _SETTINGS[setting]
    rng = np.random.default_rng(11)
    described, cell, plant = _cell_and_plant(cell_name)
    path = SpatialLemniscate(center=tuple(described.nominal_pose.translation),
                             amplitude=(0.1, 0.1), plane_rotation=(0.4, 0.0, 0.0))  # fmt: skip
    regressor = (
        qp.Regressor(qp.QBSSBasis(N=10), basis_input="error")
        if options.get("error_input")
        else qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)
    )
    law = None
    if "digital" in options:
        pose0 = pose_placement(path.evaluate(0.0)[0])
        law = DigitalInternalWrenchLaw.design(cell, 1000.0, delay=1, pose=pose0,
                                              voltage_limit=options["digital"])  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        gains = qp.ControlGains(k_v=15.0, mu=30.0, l_v=45.0, k_internal=0.7)
        rotation_gains = qp.ControlGains(k_v=12.0, mu=20.0, l_v=50.0, k_internal=0.4)
    controller = cls(
        cell, path, regressor, gains=gains, rotation_gains=rotation_gains,
        adaptation_gain=rng.uniform(1e2, 1e3, 2 * regressor.size), kappa=options["kappa"],
        posture_gain=2.0, posture_damping=0.3, internal_force_law=law,
    )  # fmt: skip
    assert controller._runs_compiled()
    held = 0
    for t, meas in _random_measurements(described, plant, rng, 6):
        z = rng.normal(0.0, 0.05, controller.n_states)
        fast = controller.law(t, z, meas)
        general = controller._general_law(t, z, meas)
        assert fast.keys() == general.keys()
        for key, expected in general.items():
            scale = max(1.0, float(np.abs(expected).max()))
            assert np.abs(fast[key] - expected).max() <= 1e-10 * scale, key
        v, dz = controller.evaluate(t, z, meas)
        v_r, dz_r, signals = controller.evaluate_recorded(t, z, meas)
        assert np.array_equal(v, v_r) and np.array_equal(dz, dz_r)
        for key in ("u", "sigma_hat", "F_Ic"):
            assert np.array_equal(signals[key], fast[key])
        if law is not None:
            held += not np.any(dz[-12:])
    if law is not None:  # the anti-windup: held at 0.5 V, never at 1 MV
        assert held == (6 if options["digital"] < 1.0 else 0)


class _DoubledVoltages(SpatialObserverController):
    """A subclass with its own voltage map: it must run through its methods."""

    def voltages(self, meas, u, F_Ic):
        return 2.0 * super().voltages(meas, u, F_Ic)


def test_a_subclass_that_overrides_a_piece_runs_through_its_methods():
    described, cell, plant = _cell_and_plant("ur5-pair-spatial")
    path = SpatialLemniscate(center=tuple(described.nominal_pose.translation))
    regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)
    shipped = SpatialObserverController(cell, path, regressor)
    doubled = _DoubledVoltages(cell, path, regressor)
    assert shipped._runs_compiled() and not doubled._runs_compiled()
    t, meas = _random_measurements(described, plant, np.random.default_rng(5), 1)[0]
    z = shipped.initial_state(meas)
    v, dz = shipped.evaluate(t, z, meas)
    v2, dz2 = doubled.evaluate(t, z, meas)
    assert np.allclose(v2, 2.0 * v, rtol=1e-12) and np.allclose(dz2, dz, rtol=1e-12)


def test_the_loops_first_rk4_stage_is_the_plants_derivatives_bit_for_bit():
    described, cell, plant = _cell_and_plant("panda-pair-spatial")
    options = SimulationOptions(t_final=0.01, mode="sampled", rate=1000.0, progress=False)
    regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)
    loop = _SpatialLoop(plant, SpatialFullStateController(
        cell, SpatialLemniscate(center=tuple(described.nominal_pose.translation)), regressor),
        options)  # fmt: skip
    rng = np.random.default_rng(2)
    for t, _ in _random_measurements(described, plant, rng, 3):
        y = plant.initial_state(
            described.nominal_pose
            * pin.SE3(pin.exp3(rng.normal(0, 0.03, 3)), rng.normal(0, 0.01, 3))
        )
        y[plant.TWIST] = rng.normal(0, 0.1, 6)
        v = rng.normal(0.0, 20.0, cell.nq)
        mech = plant.mechanics(t, y)
        stage = loop._plant_rate(y, mech, plant.drive_voltages(v, mech.qd))
        assert np.array_equal(stage, plant.derivatives(t, y, v)[0])


#: The object pose ``x_o`` [m, quaternion] at t = 0.1 s of ``ur5-pair-spatial`` (sampled
#: 1 kHz, one sample of delay, the digital law), computed once with the straightforward
#: code, before the compiled law and the loop's shared evaluations (main at dcbe2ef), with
#: the scenario's settings of then (``_SETTINGS_BEFORE``: one gain set on both blocks, the
#: planar pair's learning rates).
_POSES_BEFORE = {
    "full": [-0.0795693238817573, -0.001952905783368194, 0.4638521013181378,
             0.007946417261549878, 0.043972196598451044, 0.013206460925698353,
             0.9989138550289662],
    "observer": [-0.08770789036847562, 0.00811214206218914, 0.454257979478374,
                 0.010921917014325343, 0.027980845022745796, -0.00029187610362944096,
                 0.9995487476100829],
    "full-filtered": [-0.08754257039979847, 0.014435798510945466, 0.45437577167981597,
                      0.012622415358504845, 0.029833860926956696, 0.0005758474054464818,
                      0.9994750040758769],
}  # fmt: skip


_SETTINGS_BEFORE = [
    "gains.k_v=15", "gains.mu=30", "gains.l_v=45", "gains.rotation_k_v=none",
    "gains.rotation_mu=none", "gains.rotation_l_v=none", "adaptation.learning_rate.full=1.6e-6",
    "adaptation.learning_rate.observer=6.5e-4", "adaptation.learning_rate.full-filtered=6.5e-4",
]  # fmt: skip


@pytest.mark.parametrize("name", sorted(_POSES_BEFORE))
def test_a_sampled_study_run_ends_where_the_straightforward_code_did(name):
    scenario = with_horizon(load_scenario("ur5-pair-spatial", _SETTINGS_BEFORE), 0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = simulate_scenario(scenario, name, progress=False)
    assert result.completed and result.t[-1] == pytest.approx(0.1)
    assert np.abs(result.x_o[-1] - _POSES_BEFORE[name]).max() <= 1e-9


def test_the_loops_compiled_checks_are_the_numpy_ones():
    described, cell, plant = _cell_and_plant("panda-pair-spatial")
    options = SimulationOptions(t_final=0.01, mode="sampled", rate=1000.0, progress=False)
    regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)
    controller = SpatialFullStateController(
        cell, SpatialLemniscate(center=tuple(described.nominal_pose.translation)), regressor
    )
    loop = _SpatialLoop(plant, controller, options)
    rng = np.random.default_rng(4)
    # the condition numbers: numpy.linalg.cond, also near a singularity and of 6 x 6 and 6 x 7
    for decade in range(0, 8):
        Js = []
        for n in (6, 7):
            U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
            V, _ = np.linalg.qr(rng.normal(size=(n, n)))
            S = np.zeros((6, n))
            S[:, :6] = np.diag(np.logspace(0, -decade, 6))
            Js.append(U @ S @ V.T)
        out = np.empty(2)
        condition_numbers_into(Js[0], Js[1], out)
        assert np.allclose(out, [np.linalg.cond(J) for J in Js], rtol=1e-7)
    # the closure residual: SpatialCell.closure_residual, closed and opened by a joint offset
    q = cell.ik(described.nominal_pose)
    for scale in (0.0, 1e-6, 1e-2):
        q_off = q + rng.normal(0.0, scale, cell.nq)
        pose = described.nominal_pose
        assert loop._closure_residual(q_off, pose) == pytest.approx(
            cell.closure_residual(q_off, pose), rel=1e-9, abs=1e-15
        )
    # the bounds: a state past each one fails as the NumPy check says
    y = plant.initial_state(described.nominal_pose)
    Y = np.concatenate([y, np.zeros(controller.n_states)])
    loop.check_state(0.0, Y)
    cases = ((plant.TWIST.start, "object speed"), (plant.TWIST.start + 4, "object angular rate"),
             (plant.CURRENT.start + 3, "currents"), (loop.ny + 7, "controller state"),
             (2, "object pose"))  # fmt: skip
    for index, quantity in cases:
        bad = Y.copy()
        bad[index] = np.nan if quantity == "object pose" else 1e12
        with pytest.raises(qp.SimulationError) as caught:
            loop.check_state(0.5, bad)
        assert caught.value.quantity == quantity and caught.value.time == 0.5


class _NotAPose:
    """A path whose pose has a zero quaternion."""

    def evaluate(self, t):
        return np.zeros(7), np.zeros(6), np.zeros(6)


def test_a_reference_that_is_not_a_pose_is_refused_as_by_the_numpy_path():
    described, cell, plant = _cell_and_plant("ur5-pair-spatial")
    regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)
    t, meas = _random_measurements(described, plant, np.random.default_rng(8), 1)[0]
    for cls in _LAWS:
        controller = cls(cell, _NotAPose(), regressor)
        z = np.zeros(controller.n_states)
        for call in (controller.evaluate, controller._general_law):
            with pytest.raises(qp.ParameterError, match="quaternion must not be zero"):
                call(t, z, meas)
