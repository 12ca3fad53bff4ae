"""Object-space model of the closed chain against independent references.

References: linear-algebra identities of the grasp map (and NumPy's pinv); finite
differences of M_c along the motion (skew symmetry) and of the reduced Lagrangian
(C_c xd and G_c); Pinocchio's joint-space dynamics (crba, rnea) with the rigid-grasp
constraint for the forward dynamics, the grasp wrenches and the kinetic energy; the
statics of a symmetric pose; and energy conservation / dissipation of a fixed-step RK4
simulation written here.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from poses import reachable_poses

from qbss_pin.errors import ParameterError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.motor import DCMotor
from qbss_pin.model.resources import urdf_path
from qbss_pin.model.rigid_object import RigidObject

# DESIGN section 3
OBJECT_MASS = 1.0  # [kg]
OBJECT_IZZ = 1.0 * (0.5**2 + 0.1**2) / 12.0  # [kg m^2]
GRASPS = np.array([[-0.25, 0.0], [0.25, 0.0]])  # [m], object frame
GRAVITY = 9.81  # [m/s^2]
J_REFLECTED = 2e-4 / 0.01**2  # J_m / r^2 = 2 kg m^2
B_REFLECTED = 1e-3 / 0.01**2  # B_m / r^2 = 10 N m s/rad


def _cell_with(motor: DCMotor | None) -> CooperativeCell:
    return CooperativeCell(
        arm_urdfs=(urdf_path("arm_left"), urdf_path("arm_right")),
        base_poses=((-0.7, 0.5, 0.0), (0.7, 0.5, 0.0)),
        rigid_object=RigidObject.box(1.0, (0.5, 0.1, 0.05)),
        motors=motor,
    )


@pytest.fixture(scope="module")
def cell_bare() -> CooperativeCell:
    return CooperativeCell.default(motors=False)


@pytest.fixture(scope="module")
def cell_motors() -> CooperativeCell:
    return CooperativeCell.default(motors=True)


@pytest.fixture(scope="module")
def cell_undamped_motors() -> CooperativeCell:
    return _cell_with(DCMotor(rotor_damping=0.0))


def lemniscate(n: int = 50) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * math.pi, n)
    den = 1.0 + np.sin(t) ** 2
    return np.column_stack(
        [0.5 * np.cos(t + 4.0) / den, 1.65 + 0.5 * np.sin(t) * np.cos(t) / den, np.zeros(n)]
    )


def rel_err(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))


def a_matrix(cell, x, q) -> np.ndarray:
    """A = J_e^-1 J_o (6x3)."""
    return np.linalg.solve(cell.jacobian_ee_in_world(q), cell.grasp_matrix(x))


def grasp_centripetal(x, xd) -> np.ndarray:
    """Jdot_o xd_o from the geometry: grasp point accelerations -omega^2 rho_i, no angular part."""
    phi, omega = x[2], xd[2]
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    out = np.zeros(6)
    for i in range(2):
        out[3 * i : 3 * i + 2] = -(omega**2) * (R @ GRASPS[i])
    return out


def m_c_rate(cell, x, xd, h=1e-6) -> np.ndarray:
    """d/dt M_c(x_o(t)) along x_o(t) = x_o + xd t (central difference)."""
    Mp = cell.object_space_dynamics(x + h * xd, xd).M_c
    Mm = cell.object_space_dynamics(x - h * xd, xd).M_c
    return (Mp - Mm) / (2 * h)


# ---------------------------------------------------------------- grasp map and internal forces
def test_pinv_and_internal_force_projector(cell_bare):
    rng = np.random.default_rng(20)
    for _ in range(30):
        x = np.array([rng.uniform(-1, 1), rng.uniform(0, 2), rng.uniform(-math.pi, math.pi)])
        J_o = cell_bare.grasp_matrix(x)
        P = cell_bare.grasp_matrix_transpose_pinv(x)
        N = cell_bare.internal_force_projector(x)
        assert rel_err(J_o.T @ P, np.eye(3)) < 1e-13
        assert rel_err(P, np.linalg.pinv(J_o.T)) < 1e-12
        assert rel_err(N @ N, N) < 1e-13
        assert rel_err(N, N.T) < 1e-13
        assert np.linalg.matrix_rank(N) == 3
        assert rel_err(N @ J_o, np.zeros((6, 3))) < 1e-13  # forces that move the object
        F = rng.normal(0.0, 10.0, 6)
        F_I = cell_bare.internal_force(x, F)
        assert rel_err(F_I, N @ F) < 1e-14
        assert np.abs(J_o.T @ F_I).max() < 1e-12
        w = rng.normal(0.0, 10.0, 3)
        assert np.abs(cell_bare.internal_force(x, P @ w)).max() < 1e-12


def test_internal_force_of_a_pure_squeeze(cell_bare):
    """Physics: equal and opposite pushes along the grasp line are purely internal."""
    x = np.array([0.1, 1.6, 0.0])
    squeeze = np.array([5.0, 0.0, 0.0, -5.0, 0.0, 0.0])
    assert np.abs(cell_bare.internal_force(x, squeeze) - squeeze).max() < 1e-12
    lift = np.array([0.0, 3.0, 0.0, 0.0, 3.0, 0.0])  # symmetric lift: no internal part
    assert np.abs(cell_bare.internal_force(x, lift)).max() < 1e-12


# ---------------------------------------------------------------- inertia
@pytest.mark.parametrize("motors", [False, True])
def test_mass_matrix_spd_along_lemniscate(cell_bare, cell_motors, motors):
    cell = cell_motors if motors else cell_bare
    for x in lemniscate(50):
        q = cell.ik(x)
        assert cell.jacobian_condition_numbers(q).max() < 1e3
        M_c = cell.object_space_dynamics(x, np.zeros(3), q).M_c
        assert rel_err(M_c, M_c.T) < 1e-13
        assert np.linalg.eigvalsh(0.5 * (M_c + M_c.T)).min() > 0.0
        # every object-space inertia exceeds the bare object's
        assert np.linalg.eigvalsh(M_c - np.diag([OBJECT_MASS, OBJECT_MASS, OBJECT_IZZ])).min() > 0


def test_motor_reflected_inertia_in_object_space(cell_bare, cell_motors):
    for x, q in reachable_poses(cell_bare, 10, seed=21):
        A = a_matrix(cell_bare, x, q)
        difference = (
            cell_motors.object_space_dynamics(x, np.zeros(3), q).M_c
            - cell_bare.object_space_dynamics(x, np.zeros(3), q).M_c
        )
        assert rel_err(difference, J_REFLECTED * A.T @ A) < 1e-12


# ---------------------------------------------------------------- skew symmetry
def test_mdot_minus_2c_is_skew_without_motors(cell_bare):
    rng = np.random.default_rng(22)
    for x, q in reachable_poses(cell_bare, 20, seed=23):
        xd = rng.normal(0.0, 0.5, 3)
        C_c = cell_bare.object_space_dynamics(x, xd, q).C_c
        S = m_c_rate(cell_bare, x, xd) - 2.0 * C_c
        scale = max(1.0, np.abs(C_c).max())
        assert np.abs(S + S.T).max() < 1e-7 * scale, S + S.T
        assert abs(xd @ S @ xd) < 1e-7 * scale


def test_mdot_minus_2c_with_motor_damping(cell_motors):
    """With motors C_c carries A^T B A: Mdot - 2 C_c + 2 A^T B A is skew, Mdot - 2 C_c is not."""
    rng = np.random.default_rng(24)
    for x, q in reachable_poses(cell_motors, 20, seed=25):
        xd = rng.normal(0.0, 0.5, 3)
        C_c = cell_motors.object_space_dynamics(x, xd, q).C_c
        A = a_matrix(cell_motors, x, q)
        S = m_c_rate(cell_motors, x, xd) - 2.0 * C_c
        damping = B_REFLECTED * A.T @ A
        scale = max(1.0, np.abs(C_c).max())
        S_fixed = S + 2.0 * damping
        assert np.abs(S_fixed + S_fixed.T).max() < 1e-7 * scale
        assert np.abs(S + S.T).max() > 1.0  # the damping part is really there


def test_reduced_lagrangian_gives_c_and_g(cell_bare, cell_motors):
    """C_c xd + G_c = Mdot_c xd - grad(xd^T M_c xd)/2 + grad V (+ A^T B A xd with motors).

    The object pose (x, y, phi) is a set of generalised coordinates of the closed chain
    whose rate is the object twist, so Lagrange's equations of the reduced kinetic energy
    1/2 xd^T M_c(x) xd and potential V(x) give the velocity and gravity terms.
    """
    rng = np.random.default_rng(26)
    h = 1e-6

    def potential(cell, x):
        q = cell.ik(x)
        return pin.computePotentialEnergy(cell.model, cell.data, q) + OBJECT_MASS * GRAVITY * x[1]

    for x, q in reachable_poses(cell_bare, 10, seed=27):
        xd = rng.normal(0.0, 0.5, 3)
        for cell in (cell_bare, cell_motors):
            grad_T = np.zeros(3)
            grad_V = np.zeros(3)
            for j in range(3):
                e = np.zeros(3)
                e[j] = h
                Mp = cell.object_space_dynamics(x + e, xd).M_c
                Mm = cell.object_space_dynamics(x - e, xd).M_c
                grad_T[j] = 0.5 * xd @ (Mp - Mm) @ xd / (2 * h)
                grad_V[j] = (potential(cell, x + e) - potential(cell, x - e)) / (2 * h)
            osd = cell.object_space_dynamics(x, xd, q)
            expected_C = m_c_rate(cell, x, xd) @ xd - grad_T
            if cell.motors is not None:
                A = a_matrix(cell, x, q)
                expected_C = expected_C + B_REFLECTED * A.T @ A @ xd
            assert rel_err(osd.C_c @ xd, expected_C) < 1e-6
            assert rel_err(osd.G_c, grad_V) < 1e-7


# ---------------------------------------------------------------- forward dynamics
@pytest.mark.parametrize("motors", [False, True])
def test_forward_dynamics_satisfies_all_equations(cell_bare, cell_motors, motors):
    """Object-space model, object equation and (via rnea) each arm's joint equation."""
    cell = cell_motors if motors else cell_bare
    J_r = J_REFLECTED if motors else 0.0
    B_r = B_REFLECTED if motors else 0.0
    rng = np.random.default_rng(28 + motors)
    M_o = np.diag([OBJECT_MASS, OBJECT_MASS, OBJECT_IZZ])
    G_o = np.array([0.0, OBJECT_MASS * GRAVITY, 0.0])
    for x, q in reachable_poses(cell, 25, seed=30):
        xd = rng.normal(0.0, 0.5, 3)
        tau = rng.normal(0.0, 20.0, 6)
        tau_d = rng.normal(0.0, 1.0, 6)
        xdd, F = cell.forward_dynamics(x, xd, tau, tau_d=tau_d, q=q)
        M_c, C_c, G_c = cell.object_space_dynamics(x, xd, q)
        A = a_matrix(cell, x, q)
        lhs = M_c @ xdd + C_c @ xd + G_c
        assert rel_err(lhs, A.T @ (tau - tau_d)) < 1e-9
        J_o = cell.grasp_matrix(x)
        assert rel_err(M_o @ xdd + G_o, J_o.T @ F) < 1e-9
        # joint space: rigid grasp J_e qdd + Jdot_e qd = J_o xdd + Jdot_o xd, then
        # M qdd + C qd + G (rnea) + J_r qdd + B qd + tau_d = tau - J_e^T F
        J_e = cell.jacobian_ee_in_world(q)
        qd = np.linalg.solve(J_e, J_o @ xd)
        assert rel_err(cell.joint_velocities(x, xd, q), qd) < 1e-12
        qdd = np.linalg.solve(
            J_e, J_o @ xdd + grasp_centripetal(x, xd) - cell.jacobian_ee_dot_times_qd(q, qd)
        )
        arm_lhs = pin.rnea(cell.model, cell.data, q, qd, qdd) + J_r * qdd + B_r * qd + tau_d
        assert rel_err(arm_lhs, tau - J_e.T @ F) < 1e-9
        # tau_d enters exactly like -tau
        xdd2, F2 = cell.forward_dynamics(x, xd, tau - tau_d, q=q)
        assert rel_err(xdd2, xdd) < 1e-12 and rel_err(F2, F) < 1e-12


def test_forward_dynamics_solves_ik_when_q_omitted(cell_motors):
    x, q = reachable_poses(cell_motors, 1, seed=31)[0]
    xd, tau = np.array([0.1, -0.2, 0.3]), np.linspace(-5, 5, 6)
    a1, F1 = cell_motors.forward_dynamics(x, xd, tau)
    a2, F2 = cell_motors.forward_dynamics(x, xd, tau, q=q)
    assert rel_err(a1, a2) < 1e-12 and rel_err(F1, F2) < 1e-12


# ---------------------------------------------------------------- energy bookkeeping
@pytest.mark.parametrize("motors", [False, True])
def test_kinetic_energy_matches_joint_space(cell_bare, cell_motors, motors):
    cell = cell_motors if motors else cell_bare
    J_r = J_REFLECTED if motors else 0.0
    rng = np.random.default_rng(32)
    M_o = np.diag([OBJECT_MASS, OBJECT_MASS, OBJECT_IZZ])
    h = 1e-6
    for x, q in reachable_poses(cell, 15, seed=33):
        xd = rng.normal(0.0, 0.5, 3)
        qd = cell.joint_velocities(x, xd, q)
        # qd keeps the grasps closed: EE pose rates (FD of FK) equal the grasp pose rates
        ee_rate = (cell.end_effector_poses(q + h * qd) - cell.end_effector_poses(q - h * qd)) / (
            2 * h
        )
        grasp_rate = (cell.grasp_poses(x + h * xd) - cell.grasp_poses(x - h * xd)) / (2 * h)
        assert rel_err(ee_rate, grasp_rate) < 1e-7
        M = pin.crba(cell.model, cell.data, q)
        T_joint = 0.5 * qd @ (M + J_r * np.eye(6)) @ qd + 0.5 * xd @ M_o @ xd
        M_c = cell.object_space_dynamics(x, xd, q).M_c
        assert 0.5 * xd @ M_c @ xd == pytest.approx(T_joint, rel=1e-11)
        V = pin.computePotentialEnergy(cell.model, cell.data, q) + OBJECT_MASS * GRAVITY * x[1]
        assert cell.mechanical_energy(x, xd, q) == pytest.approx(T_joint + V, rel=1e-11)


# ---------------------------------------------------------------- statics
@pytest.mark.parametrize("motors", [False, True])
def test_holding_torques_hold_with_zero_internal_force(cell_bare, cell_motors, motors):
    cell = cell_motors if motors else cell_bare
    G_o = np.array([0.0, OBJECT_MASS * GRAVITY, 0.0])
    for x, q in reachable_poses(cell, 8, seed=34):
        tau = cell.holding_torques(x, q)
        xdd, F = cell.forward_dynamics(x, np.zeros(3), tau, q=q)
        assert np.abs(xdd).max() < 1e-10
        J_o = cell.grasp_matrix(x)
        assert np.abs(J_o.T @ F - G_o).max() < 1e-10
        # zero internal force: F lies in the range of J_o (least-squares residual 0)
        y = np.linalg.lstsq(J_o, F, rcond=None)[0]
        assert np.abs(J_o @ y - F).max() < 1e-10
        assert np.abs(cell.internal_force(x, F)).max() < 1e-10


def test_symmetric_pose_shares_the_weight_equally(cell_motors):
    """At (0, 1.65, 0) the cell is mirror-symmetric: each arm lifts half the object's weight."""
    x = np.array([0.0, 1.65, 0.0])
    q = cell_motors.ik(x)
    # mirror symmetry of the joint angles: arm 2 = -arm 1 up to the pi of the EE orientation
    assert abs(q[0] + q[3] - math.pi) < 1e-12 or abs(q[0] + q[3] + math.pi) < 1e-12
    assert abs(q[1] + q[4]) < 1e-12
    xdd, F = cell_motors.forward_dynamics(x, np.zeros(3), cell_motors.holding_torques(x, q), q=q)
    half = np.array([0.0, OBJECT_MASS * GRAVITY / 2.0, 0.0])
    assert np.abs(xdd).max() < 1e-10
    assert np.abs(F[:3] - half).max() < 1e-10
    assert np.abs(F[3:] - half).max() < 1e-10


# ---------------------------------------------------------------- energy of free motion
def simulate(cell, x0, xd0, duration, dt):
    """Fixed-step RK4 of (x_o, xd_o, W) with tau = 0; W = dissipated energy int qd^T B qd dt.

    Returns the energies E(t_k) at every step and W at the end.
    """
    B = cell.reflected_damping

    def rhs(s):
        x, xd = s[:3], s[3:6]
        q = cell.ik(x)
        xdd, _ = cell.forward_dynamics(x, xd, np.zeros(6), q=q)
        qd = cell.joint_velocities(x, xd, q)
        return np.concatenate([xd, xdd, [qd @ (B * qd)]])

    s = np.concatenate([x0, xd0, [0.0]])
    energies = [cell.mechanical_energy(x0, xd0)]
    for _ in range(round(duration / dt)):
        k1 = rhs(s)
        k2 = rhs(s + 0.5 * dt * k1)
        k3 = rhs(s + 0.5 * dt * k2)
        k4 = rhs(s + dt * k3)
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        q = cell.ik(s[:3])
        assert cell.jacobian_condition_numbers(q).max() < 1e3
        energies.append(cell.mechanical_energy(s[:3], s[3:6], q))
    return np.array(energies), s[6], s[:6]


def test_energy_conserved_without_motors(cell_bare):
    # without rotor inertia the chain falls fast under gravity; an upward start keeps the
    # 0.5 s window reachable (it ends at y ~ 0.91 m, condition numbers below 16)
    E, W, final = simulate(
        cell_bare, np.array([0.1, 1.65, 0.05]), np.array([0.3, 1.5, 0.5]), 0.5, 1e-3
    )
    assert W == 0.0
    assert abs(final[1] - 1.65) > 0.5  # it really moved: potential energy was exchanged
    assert np.abs(E - E[0]).max() < 1e-8 * abs(E[0])


def test_energy_conserved_with_undamped_motors(cell_undamped_motors):
    E, W, final = simulate(
        cell_undamped_motors, np.array([0.1, 1.65, 0.05]), np.array([0.3, -0.2, 0.5]), 0.5, 2e-3
    )
    assert W == 0.0
    assert abs(final[1] - 1.65) > 0.5
    assert np.abs(E - E[0]).max() < 1e-8 * abs(E[0])


def test_motor_damping_dissipates_energy(cell_motors):
    """Same run with B_m > 0: E falls, at the rate qd^T B qd = xd^T A^T B A xd."""
    x0, xd0 = np.array([0.1, 1.65, 0.05]), np.array([0.3, -0.2, 0.5])
    E, W, _ = simulate(cell_motors, x0, xd0, 0.5, 2e-3)
    assert E[-1] < E[0] - 5.0  # about 22 J of 180 J are lost
    assert abs(E[-1] + W - E[0]) < 1e-8 * abs(E[0])
    # the instantaneous rate at t = 0 through the object-space damping A^T B A
    q = cell_motors.ik(x0)
    A = a_matrix(cell_motors, x0, q)
    rate = -B_REFLECTED * xd0 @ A.T @ A @ xd0
    assert (E[1] - E[0]) / 2e-3 == pytest.approx(rate, rel=2e-2)


# ---------------------------------------------------------------- motor parameters
def test_dc_motor_defaults_and_derived_quantities():
    m = DCMotor()
    assert (m.resistance, m.inductance, m.back_emf_constant, m.torque_constant) == (
        1.6,
        4.8e-3,
        0.26,
        0.26,
    )
    assert (m.rotor_inertia, m.rotor_damping, m.gear_ratio) == (2e-4, 1e-3, 0.01)
    assert m.reflected_inertia == pytest.approx(2.0, rel=1e-14)
    assert m.reflected_damping == pytest.approx(10.0, rel=1e-14)
    assert m.joint_torque_per_ampere == pytest.approx(26.0, rel=1e-14)
    assert m.joint_back_emf_constant == pytest.approx(26.0, rel=1e-14)
    other = DCMotor(rotor_inertia=1e-3, rotor_damping=4e-3, gear_ratio=0.05)
    assert other.reflected_inertia == pytest.approx(1e-3 / 0.05**2, rel=1e-14)
    assert other.reflected_damping == pytest.approx(4e-3 / 0.05**2, rel=1e-14)
    # zero inertia and damping are allowed
    assert DCMotor(rotor_inertia=0.0, rotor_damping=0.0).reflected_damping == 0.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("resistance", -1.0),
        ("resistance", 0.0),
        ("inductance", 0.0),
        ("back_emf_constant", float("nan")),
        ("torque_constant", float("inf")),
        ("rotor_inertia", -1e-6),
        ("rotor_damping", -1e-6),
        ("gear_ratio", 0.0),
        ("gear_ratio", True),
        ("resistance", "1.6"),
        ("rotor_damping", None),
    ],
)
def test_dc_motor_rejects_bad_fields(field, value):
    with pytest.raises(ParameterError, match=field):
        DCMotor(**{field: value})


def test_cell_rejects_wrong_number_of_motors():
    with pytest.raises(ParameterError, match="motors"):
        _cell_with((DCMotor(),) * 5)  # type: ignore[arg-type]


def test_cell_uses_per_joint_motors():
    motors = tuple(DCMotor(rotor_inertia=1e-4 * (k + 1)) for k in range(6))
    cell = _cell_with(motors)  # type: ignore[arg-type]
    assert np.allclose(cell.reflected_inertia, [1e-4 * (k + 1) / 1e-4 for k in range(6)])
    assert np.allclose(cell.reflected_damping, 10.0)
