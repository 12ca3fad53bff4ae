"""The reduced object-space model against the full 9-coordinate model with two welds.

:meth:`CooperativeCell.forward_dynamics` eliminates the joint accelerations and grasp wrenches
by hand; :func:`qbss_pin.model.full_model.constrained_forward_dynamics` lets Pinocchio's
``constraintDynamics`` solve the whole closed chain. The two must agree (DESIGN section 7).
The sign and frame conventions of the full model (``lambda_c``, the planar joint's local
velocity) are pinned by tests that use only Pinocchio and physics, not the reduced model.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import pytest

from qbss_pin.errors import ParameterError, UnreachablePoseError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.full_model import (
    FullModel,
    build_full_model,
    constrained_forward_dynamics,
    constraint_residuals,
    full_configuration,
    full_velocity,
    object_state,
)

N_STATES = 50
REL_TOL = 1e-8
ACC_FLOOR = 1e-3  # [m/s^2, rad/s^2]: absolute floor of the relative error's denominator
WRENCH_FLOOR = 1e-3  # [N, N m]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class State(NamedTuple):
    """One random, reachable, well-conditioned state with its inputs."""

    x_o: np.ndarray
    xd_o: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    tau_d: np.ndarray


def random_states(cell: CooperativeCell, seed: int, n: int = N_STATES) -> list[State]:
    """``n`` random states: pose in the study's box, |v| ~ 0.5 m/s, |omega| ~ 1 rad/s."""
    rng = np.random.default_rng(seed)
    states: list[State] = []
    for _ in range(50 * n):
        x_o = np.array([rng.uniform(-0.5, 0.5), rng.uniform(1.45, 1.85), rng.uniform(-0.3, 0.3)])
        try:
            q = cell.ik(x_o)
        except UnreachablePoseError:
            continue
        if cell.jacobian_condition_numbers(q).max() > 1e3:
            continue
        direction = rng.normal(size=2)
        v = 0.5 * rng.uniform(0.5, 1.5) * direction / np.linalg.norm(direction)
        omega = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.5)
        tau = cell.holding_torques(x_o, q) + rng.uniform(-20.0, 20.0, 6)
        tau_d = rng.uniform(-1.5, 1.5, 6)
        states.append(State(x_o, np.array([v[0], v[1], omega]), q, tau, tau_d))
        if len(states) == n:
            return states
    raise AssertionError(f"only {len(states)} of {n} random states were reachable")


@pytest.fixture(scope="module", params=[True, False], ids=["motors", "no-motors"])
def cell_and_full(request: pytest.FixtureRequest) -> tuple[CooperativeCell, FullModel]:
    """The default cell (with and without motors) and its full model."""
    cell = CooperativeCell.default(motors=request.param)
    return cell, build_full_model(cell)


def relative_error(a: np.ndarray, b: np.ndarray, floor: float) -> float:
    """``|a - b| / max(|b|, floor)``."""
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), floor))


# --------------------------------------------------------------------------- structure
def test_full_model_structure() -> None:
    """9 velocity coordinates, armature = J_m / r^2 on the arm joints, gravity along -y."""
    cell = CooperativeCell.default()
    full = build_full_model(cell)
    model = full.model
    assert (model.nq, model.nv) == (10, 9)
    assert isinstance(model.joints[full.object_joint_id].extract(), pin.JointModelPlanar)
    assert (full.object_idx_q, full.object_idx_v) == (6, 6)
    np.testing.assert_allclose(model.armature[:6], cell.reflected_inertia)
    np.testing.assert_allclose(model.armature[6:], 0.0)
    np.testing.assert_allclose(model.gravity.linear, [0.0, -9.81, 0.0])
    body = model.inertias[full.object_joint_id]
    assert body.mass == pytest.approx(cell.rigid_object.mass)
    assert body.inertia[2, 2] == pytest.approx(cell.rigid_object.inertia)
    assert np.all(np.diag(body.inertia) > 0)
    assert [w.type for w in full.constraint_models] == [pin.ContactType.CONTACT_6D] * 2
    assert len(full.constraint_datas) == 2


def test_full_model_rejects_bad_solver_settings() -> None:
    """mu = 0 makes the out-of-plane rows singular (NaN): it is refused up front."""
    cell = CooperativeCell.default(motors=False)
    for kwargs in ({"mu": 0.0}, {"mu": -1e-8}, {"accuracy": 0.0}, {"max_iter": 0}):
        with pytest.raises(ParameterError):
            build_full_model(cell, **kwargs)


# --------------------------------------------------------------------------- conventions
def test_planar_joint_velocity_is_local() -> None:
    """The packed velocity makes the object frame move with the world-aligned twist."""
    cell = CooperativeCell.default()
    full = build_full_model(cell)
    model, data = full.model, full.data
    x_o, xd_o = np.array([0.1, 1.6, 0.9]), np.array([0.4, -0.3, 1.2])
    q_full, _ = full_configuration(cell, x_o)
    v_full = full_velocity(x_o, xd_o, np.zeros(6))
    pin.forwardKinematics(model, data, q_full, v_full)
    twist = pin.getFrameVelocity(model, data, full.object_frame_id, LWA)
    np.testing.assert_allclose(twist.linear, [xd_o[0], xd_o[1], 0.0], atol=1e-15)
    np.testing.assert_allclose(twist.angular, [0.0, 0.0, xd_o[2]], atol=1e-15)
    x_back, xd_back = object_state(full, q_full, v_full)
    np.testing.assert_allclose(x_back, x_o, atol=1e-15)
    np.testing.assert_allclose(xd_back, xd_o, atol=1e-15)


@pytest.mark.parametrize(
    ("x_o", "squeeze", "twist"),
    [
        ((0.0, 1.65, 0.0), 0.0, 0.0),  # symmetric: each arm carries m g / 2
        ((0.0, 1.65, 0.0), 7.0, 0.0),  # plus an internal squeeze along the object's x
        ((0.2, 1.7, 0.25), 5.0, -0.8),  # tilted (rotated contact frames), squeeze and twist
    ],
)
def test_static_grasp_wrench_sign(
    x_o: tuple[float, float, float], squeeze: float, twist: float
) -> None:
    """Full model alone, at rest: torques that hold the object with known grasp wrenches.

    The arms apply ``F_i`` on the object and receive ``-F_i`` (Newton), so
    ``tau = G + J_e^T F`` holds everything at rest when ``sum_i J_oi^T F_i = G_o``. With
    ``F_i = (0, m g / 2, 0) +- (s u, t)`` (``u`` the object's x axis; the ``+-`` parts are
    internal), the unique solution is zero acceleration and exactly these wrenches. Only
    Pinocchio (Jacobians, gravity) builds the torques, not the reduced model.
    """
    cell = CooperativeCell.default()
    full = build_full_model(cell)
    model, data = full.model, full.data
    x_o = np.asarray(x_o, dtype=float)
    q_full, q = full_configuration(cell, x_o)
    m_g = cell.rigid_object.mass * 9.81
    u = np.array([math.cos(x_o[2]), math.sin(x_o[2])])
    F_target = np.concatenate(
        [
            [squeeze * u[0], m_g / 2 + squeeze * u[1], twist],
            [-squeeze * u[0], m_g / 2 - squeeze * u[1], -twist],
        ]
    )
    G = pin.computeGeneralizedGravity(model, data, q_full)[:6]
    pin.computeJointJacobians(model, data, q_full)
    pin.updateFramePlacements(model, data)
    tau = G.copy()
    for i, fid in enumerate(cell.ee_frame_ids):
        J = pin.getFrameJacobian(model, data, fid, LWA)[[0, 1, 5], :6]
        tau += J.T @ F_target[3 * i : 3 * i + 3]
    xdd, F = constrained_forward_dynamics(full, cell, x_o, np.zeros(3), tau, q=q)
    np.testing.assert_allclose(xdd, 0.0, atol=1e-10)
    np.testing.assert_allclose(F, F_target, atol=1e-10)
    if squeeze == 0.0 and x_o[0] == 0.0:
        assert F[1] == pytest.approx(m_g / 2, abs=1e-12)
        assert F[4] == pytest.approx(m_g / 2, abs=1e-12)


# --------------------------------------------------------------------------- closure
def test_closure_of_the_packed_state(cell_and_full: tuple[CooperativeCell, FullModel]) -> None:
    """Welds closed at position (1e-10), velocity and, after the solve, acceleration level."""
    cell, full = cell_and_full
    model, data = full.model, full.data
    for s in random_states(cell, seed=11, n=20):
        q_full, _ = full_configuration(cell, s.x_o, s.q)
        assert constraint_residuals(full, q_full).max() < 1e-10
        v_full = full_velocity(s.x_o, s.xd_o, cell.joint_velocities(s.x_o, s.xd_o, s.q))
        xdd, _ = constrained_forward_dynamics(full, cell, s.x_o, s.xd_o, s.tau, s.tau_d, s.q)
        ddq = data.ddq.copy()
        pin.forwardKinematics(model, data, q_full, v_full, ddq)
        for weld in full.constraint_models:
            c1 = data.oMi[weld.joint1_id] * weld.joint1_placement
            c2 = data.oMi[weld.joint2_id] * weld.joint2_placement
            c1Mc2 = c1.actInv(c2)
            v1 = weld.joint1_placement.actInv(data.v[weld.joint1_id])
            v2 = weld.joint2_placement.actInv(data.v[weld.joint2_id])
            a1 = weld.joint1_placement.actInv(data.a[weld.joint1_id])
            a2 = weld.joint2_placement.actInv(data.a[weld.joint2_id])
            np.testing.assert_allclose(v1.vector, c1Mc2.act(v2).vector, atol=1e-12)
            np.testing.assert_allclose(a1.vector, c1Mc2.act(a2).vector, atol=1e-10)
        # the returned world-aligned acceleration is the object frame's classical acceleration
        acc = pin.getFrameClassicalAcceleration(model, data, full.object_frame_id, LWA)
        np.testing.assert_allclose(
            [acc.linear[0], acc.linear[1], acc.angular[2]], xdd, rtol=0, atol=1e-12
        )


# --------------------------------------------------------------------------- agreement
def test_reduced_and_full_models_agree(
    cell_and_full: tuple[CooperativeCell, FullModel],
) -> None:
    """Same object accelerations and grasp wrenches to 1e-8 relative at 50 random states."""
    cell, full = cell_and_full
    worst_acc = worst_wrench = 0.0
    for s in random_states(cell, seed=2026):
        xdd_r, F_r = cell.forward_dynamics(s.x_o, s.xd_o, s.tau, s.tau_d, s.q)
        xdd_f, F_f = constrained_forward_dynamics(full, cell, s.x_o, s.xd_o, s.tau, s.tau_d, s.q)
        assert full.settings.iter < full.settings.max_iter
        e_acc = relative_error(xdd_f, xdd_r, ACC_FLOOR)
        e_wrench = relative_error(F_f, F_r, WRENCH_FLOOR)
        assert e_acc < REL_TOL, f"accelerations differ at {s}: {xdd_f} vs {xdd_r}"
        assert e_wrench < REL_TOL, f"grasp wrenches differ at {s}: {F_f} vs {F_r}"
        worst_acc, worst_wrench = max(worst_acc, e_acc), max(worst_wrench, e_wrench)
    print(f"max relative error: accelerations {worst_acc:.2e}, wrenches {worst_wrench:.2e}")
