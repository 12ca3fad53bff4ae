"""Arm-level kinematics and dynamics of the default cell against independent references.

References used here (none of them is the code under test restated):

- closed-form planar 3R dynamics of uniform rods, written below from the link lengths,
  masses and inertias of DESIGN section 3: the inertia matrix both from COM Jacobians and
  in closed form (cosines of the relative angles), Coriolis/centrifugal terms from
  Christoffel symbols of ANALYTIC derivatives of that closed form, gravity from the
  potential energy with gravity along world -y and the 0.5 m base offset;
- closed-form forward kinematics (sum of link vectors);
- central finite differences of the forward kinematics for every Jacobian-type quantity;
- the geometry of the reachable annulus for the inverse-kinematics error.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from poses import reachable_poses

from qbss_pin.errors import UnreachablePoseError
from qbss_pin.model.cooperative_cell import CooperativeCell

# ---------------------------------------------------------------- DESIGN section 3 values
LENGTHS = np.array([1.4, 1.2, 0.4])  # [m]
MASSES = np.array([3.0, 2.5, 1.0])  # [kg]
COM = LENGTHS / 2.0  # uniform rods: COM at mid-link [m]
IZZ = MASSES * LENGTHS**2 / 12.0  # about the COM [kg m^2]
BASES = np.array([[-0.7, 0.5], [0.7, 0.5]])  # [m]
GRAVITY = 9.81  # along world -y [m/s^2]
GRASPS = np.array([[-0.25, 0.0], [0.25, 0.0]])  # grasp points in the object frame [m]
PSI = (0.0, math.pi)  # end-effector orientation relative to the object [rad]
T_LOWER = np.tril(np.ones((3, 3)))  # absolute link angles theta = T q


@pytest.fixture(scope="module")
def cell() -> CooperativeCell:
    return CooperativeCell.default(motors=False)


def wrap(a):
    """Wrap angles to (-pi, pi] (elementwise)."""
    return np.angle(np.exp(1j * np.asarray(a, dtype=float)))


def assert_close(actual, expected, rtol, what=""):
    """max |actual - expected| <= rtol * max(1, max |expected|)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    err = np.abs(actual - expected).max()
    scale = max(1.0, np.abs(expected).max())
    assert err <= rtol * scale, f"{what}: error {err:.3e} > {rtol:g} * {scale:.3g}"


# ---------------------------------------------------------------- closed-form references
def coefficient_matrix() -> np.ndarray:
    """a[k, j]: lever of link angle j in the COM position of link k (j <= k)."""
    a = np.zeros((3, 3))
    for k in range(3):
        a[k, :k] = LENGTHS[:k]
        a[k, k] = COM[k]
    return a


def mass_matrix_com_jacobians(q: np.ndarray) -> np.ndarray:
    """M(q) = sum_k m_k Jv_k^T Jv_k + Izz_k Jw_k^T Jw_k with the COM Jacobians of each rod."""
    theta = T_LOWER @ q
    a = coefficient_matrix()
    M = np.zeros((3, 3))
    for k in range(3):
        Jv = np.zeros((2, 3))
        Jw = np.zeros((1, 3))
        for i in range(k + 1):  # joint i moves every link angle j >= i
            for j in range(i, k + 1):
                Jv[:, i] += a[k, j] * np.array([-math.sin(theta[j]), math.cos(theta[j])])
            Jw[0, i] = 1.0
        M += MASSES[k] * Jv.T @ Jv + IZZ[k] * Jw.T @ Jw
    return M


def _abs_angle_coefficients():
    m1, m2, m3 = MASSES
    l1, l2, _ = LENGTHS
    c1, c2, c3 = COM
    d = np.array(
        [
            m1 * c1**2 + (m2 + m3) * l1**2 + IZZ[0],
            m2 * c2**2 + m3 * l2**2 + IZZ[1],
            m3 * c3**2 + IZZ[2],
        ]
    )
    alpha12 = m2 * l1 * c2 + m3 * l1 * l2  # multiplies cos(theta1 - theta2) = cos q2
    alpha23 = m3 * l2 * c3  # cos(theta2 - theta3) = cos q3
    alpha13 = m3 * l1 * c3  # cos(theta1 - theta3) = cos(q2 + q3)
    return d, alpha12, alpha23, alpha13


def mass_matrix_closed_form(q: np.ndarray) -> np.ndarray:
    """M(q) = T^T D(q2, q3) T, D the inertia in absolute link angles (closed form)."""
    d, a12, a23, a13 = _abs_angle_coefficients()
    c2, c3, c23 = math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2])
    D = np.array(
        [
            [d[0], a12 * c2, a13 * c23],
            [a12 * c2, d[1], a23 * c3],
            [a13 * c23, a23 * c3, d[2]],
        ]
    )
    return T_LOWER.T @ D @ T_LOWER


def mass_matrix_derivatives(q: np.ndarray) -> np.ndarray:
    """dM/dq_j (3, 3, 3), index [j]: analytic; dM/dq_1 = 0."""
    _, a12, a23, a13 = _abs_angle_coefficients()
    s2, s3, s23 = math.sin(q[1]), math.sin(q[2]), math.sin(q[1] + q[2])
    dD2 = np.array([[0.0, -a12 * s2, -a13 * s23], [-a12 * s2, 0.0, 0.0], [-a13 * s23, 0.0, 0.0]])
    dD3 = np.array([[0.0, 0.0, -a13 * s23], [0.0, 0.0, -a23 * s3], [-a13 * s23, -a23 * s3, 0.0]])
    out = np.zeros((3, 3, 3))
    out[1] = T_LOWER.T @ dD2 @ T_LOWER
    out[2] = T_LOWER.T @ dD3 @ T_LOWER
    return out


def christoffel_coriolis(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, qd) with C_ij = sum_k c_ijk qd_k, c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i)/2."""
    dM = mass_matrix_derivatives(q)  # dM[k, i, j] = dM_ij / dq_k
    D = np.transpose(dM, (1, 2, 0))  # D[i, j, k] = dM_ij / dq_k
    # c[i, j, k] = (D[i, j, k] + D[i, k, j] - D[j, k, i]) / 2, and D[j, k, i] = D[k, j, i]
    c = 0.5 * (D + np.transpose(D, (0, 2, 1)) - np.transpose(D, (2, 1, 0)))
    return np.einsum("ijk,k->ij", c, qd)


def gravity_closed_form(q: np.ndarray) -> np.ndarray:
    """G(q) = dV/dq, V = sum_k m_k g y_ck (gravity along -y)."""
    theta = T_LOWER @ q
    a = coefficient_matrix()
    dV_dtheta = GRAVITY * np.cos(theta) * (MASSES @ a)  # sum_k m_k a[k, j]
    return T_LOWER.T @ dV_dtheta


def potential_closed_form(q: np.ndarray, base_y: float) -> float:
    theta = T_LOWER @ q
    a = coefficient_matrix()
    y_com = base_y + a @ np.sin(theta)
    return float(GRAVITY * MASSES @ y_com)


def forward_kinematics_closed_form(q: np.ndarray, base: np.ndarray) -> np.ndarray:
    """End-effector pose (x, y, phi) of one arm: base + sum_j l_j e(theta_j)."""
    theta = T_LOWER @ q
    p = base + LENGTHS @ np.column_stack([np.cos(theta), np.sin(theta)])
    return np.array([p[0], p[1], wrap(theta[2])])


def random_states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield rng.uniform(-math.pi, math.pi, 6), rng.normal(0.0, 2.0, 6)


# ---------------------------------------------------------------- checks of the references
def test_closed_form_reference_is_self_consistent():
    """The closed-form M equals the COM-Jacobian M, and its analytic dM/dq matches FD."""
    h = 1e-6
    for q, _ in random_states(10, seed=1):
        q = q[:3]
        assert_close(mass_matrix_closed_form(q), mass_matrix_com_jacobians(q), 1e-13, "M forms")
        dM = mass_matrix_derivatives(q)
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            fd = (mass_matrix_closed_form(q + e) - mass_matrix_closed_form(q - e)) / (2 * h)
            assert_close(dM[j], fd, 1e-8, f"dM/dq{j + 1}")
        # G is the gradient of the potential
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            fd = (potential_closed_form(q + e, 0.5) - potential_closed_form(q - e, 0.5)) / (2 * h)
            assert abs(gravity_closed_form(q)[j] - fd) < 1e-6


# ---------------------------------------------------------------- Pinocchio vs closed form
def test_combined_model_mass_matrix_is_closed_form_blocks(cell):
    for q, _ in random_states(40, seed=2):
        M = pin.crba(cell.model, cell.data, q)
        assert_close(M[:3, :3], mass_matrix_closed_form(q[:3]), 1e-10, "M_1")
        assert_close(M[3:, 3:], mass_matrix_closed_form(q[3:]), 1e-10, "M_2")
        # the two arms are not coupled dynamically
        assert np.abs(M[:3, 3:]).max() < 1e-14
        assert np.abs(M[3:, :3]).max() < 1e-14


def test_combined_model_coriolis_is_christoffel(cell):
    for q, qd in random_states(40, seed=3):
        G = pin.computeGeneralizedGravity(cell.model, cell.data, q)
        nle = pin.nonLinearEffects(cell.model, cell.data, q, qd)
        rnea = pin.rnea(cell.model, cell.data, q, qd, np.zeros(6))
        expected = np.concatenate(
            [
                christoffel_coriolis(q[:3], qd[:3]) @ qd[:3],
                christoffel_coriolis(q[3:], qd[3:]) @ qd[3:],
            ]
        )
        assert_close(nle - G, expected, 1e-10, "C qd from nonLinearEffects")
        assert_close(rnea - G, expected, 1e-10, "C qd from rnea")
        # Pinocchio's Coriolis matrix (used by the object-space model): same C qd, and
        # Mdot - 2 C skew with the analytic Mdot = sum_k dM/dq_k qd_k.
        C = pin.computeCoriolisMatrix(cell.model, cell.data, q, qd)
        assert_close(C @ qd, expected, 1e-10, "computeCoriolisMatrix @ qd")
        assert np.abs(C[:3, 3:]).max() < 1e-14 and np.abs(C[3:, :3]).max() < 1e-14
        for i in range(2):
            sl = slice(3 * i, 3 * i + 3)
            Mdot = np.einsum("kij,k->ij", mass_matrix_derivatives(q[sl]), qd[sl])
            S = Mdot - 2.0 * C[sl, sl]
            assert_close(S + S.T, np.zeros((3, 3)), 1e-10, "Mdot - 2C skew")


def test_combined_model_gravity_and_potential(cell):
    for q, _ in random_states(40, seed=4):
        G = pin.computeGeneralizedGravity(cell.model, cell.data, q)
        assert_close(G[:3], gravity_closed_form(q[:3]), 1e-10, "G_1")
        assert_close(G[3:], gravity_closed_form(q[3:]), 1e-10, "G_2")
        V = pin.computePotentialEnergy(cell.model, cell.data, q)
        expected = potential_closed_form(q[:3], BASES[0, 1]) + potential_closed_form(
            q[3:], BASES[1, 1]
        )
        assert abs(V - expected) <= 1e-10 * max(1.0, abs(expected))


def test_gravity_vector_direction(cell):
    """Gravity along world -y: the outstretched horizontal arm feels a negative-z moment."""
    assert np.allclose(cell.model.gravity.linear, [0.0, -GRAVITY, 0.0])
    G = pin.computeGeneralizedGravity(cell.model, cell.data, np.zeros(6))
    # torque needed to hold the arm horizontal: g (m1 c1 + (m2+m3) l1 + m2 c2 + m3 l2 + m3 c3 ...)
    m1, m2, m3 = MASSES
    l1, l2, _ = LENGTHS
    hold = GRAVITY * (m1 * COM[0] + m2 * (l1 + COM[1]) + m3 * (l1 + l2 + COM[2]))
    assert G[0] == pytest.approx(hold, rel=1e-12)
    assert G[3] == pytest.approx(hold, rel=1e-12)


# ---------------------------------------------------------------- kinematics
def test_forward_kinematics_closed_form(cell):
    for q, _ in random_states(30, seed=5):
        ee = cell.end_effector_poses(q)
        for i in range(2):
            ref = forward_kinematics_closed_form(q[3 * i : 3 * i + 3], BASES[i])
            assert np.abs(ee[i, :2] - ref[:2]).max() < 1e-12
            assert abs(wrap(ee[i, 2] - ref[2])) < 1e-12


def _ee_flat(cell, q):
    return cell.end_effector_poses(q).reshape(6)


def _pose_difference(a, b):
    """a - b for stacked planar poses (6,), angles wrapped."""
    d = a - b
    d[[2, 5]] = wrap(d[[2, 5]])
    return d


def test_jacobian_against_finite_differences(cell):
    h = 1e-6
    for q, _ in random_states(30, seed=6):
        J = cell.jacobian_ee_in_world(q)
        J_fd = np.zeros((6, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = h
            J_fd[:, j] = _pose_difference(_ee_flat(cell, q + e), _ee_flat(cell, q - e)) / (2 * h)
        assert_close(J, J_fd, 1e-7, "J_e vs FD")
        assert np.abs(J[:3, 3:]).max() == 0.0 and np.abs(J[3:, :3]).max() == 0.0


def test_jacobian_dot_times_qd_against_finite_differences(cell):
    """Jdot qd = d/dt (J(q + qd t) qd) at t = 0, and = second derivative of the EE pose."""
    h = 1e-6
    h2 = 1e-4
    for q, qd in random_states(30, seed=7):
        acc = cell.jacobian_ee_dot_times_qd(q, qd)
        fd = (
            cell.jacobian_ee_in_world(q + h * qd) @ qd - cell.jacobian_ee_in_world(q - h * qd) @ qd
        ) / (2 * h)
        assert_close(acc, fd, 1e-7, "Jdot qd vs FD of J qd")
        # fully independent of J: second central difference of the forward kinematics
        p0 = _ee_flat(cell, q)
        dp = _pose_difference(_ee_flat(cell, q + h2 * qd), p0)
        dm = _pose_difference(_ee_flat(cell, q - h2 * qd), p0)
        assert_close(acc, (dp + dm) / h2**2, 1e-5, "Jdot qd vs FD2 of FK")


def test_jacobian_time_variation_against_finite_differences(cell):
    h = 1e-6
    for q, qd in random_states(30, seed=8):
        Jdot = cell.jacobian_ee_time_variation(q, qd)
        fd = (cell.jacobian_ee_in_world(q + h * qd) - cell.jacobian_ee_in_world(q - h * qd)) / (
            2 * h
        )
        assert_close(Jdot, fd, 1e-7, "Jdot vs FD")
        assert_close(Jdot @ qd, cell.jacobian_ee_dot_times_qd(q, qd), 1e-10, "Jdot @ qd")


# ---------------------------------------------------------------- inverse kinematics
def grasp_poses_reference(x_o):
    """Grasp poses from DESIGN section 2: p_o + R(phi) r_i, phi + psi_i."""
    x, y, phi = x_o
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    return np.array([[*(np.array([x, y]) + R @ GRASPS[i]), phi + PSI[i]] for i in range(2)])


def test_ik_closes_the_loop(cell):
    for x, q in reachable_poses(cell, 40, seed=9):
        assert cell.closure_residual(q, x) < 1e-10
        # independent closure check: closed-form FK against the DESIGN grasp poses
        target = grasp_poses_reference(x)
        for i in range(2):
            ee = forward_kinematics_closed_form(q[3 * i : 3 * i + 3], BASES[i])
            assert np.abs(ee[:2] - target[i, :2]).max() < 1e-10
            assert abs(wrap(ee[2] - target[i, 2])) < 1e-10
        x_back = cell.object_pose(q)
        assert np.abs(x_back[:2] - x[:2]).max() < 1e-10 and abs(wrap(x_back[2] - x[2])) < 1e-10
        # elbow branch of the default cell: q2 < 0 for arm 1, q2 > 0 for arm 2
        assert q[1] < 0.0 and q[4] > 0.0
        assert np.all(np.abs(q) <= math.pi)


def test_unreachable_pose_names_arm_and_shortfall(cell):
    with pytest.raises(UnreachablePoseError) as info:
        cell.ik((0.0, 5.0, 0.0))
    err = info.value
    assert err.arm == 1 and "arm 1" in str(err)
    # arm 1: grasp at (-0.25, 5), EE along +x, wrist = grasp - (0.4, 0); outer reach 2.6 m
    expected = math.hypot(-0.65 - BASES[0, 0], 5.0 - BASES[0, 1]) - (LENGTHS[0] + LENGTHS[1])
    assert err.shortfall > 0
    assert err.shortfall == pytest.approx(expected, rel=1e-9)

    # a pose only arm 2 cannot reach: its EE points along -x, so its wrist is at
    # (-2.35 + 0.4, 0.5), 2.65 m from its base; arm 1's wrist (-3.25, 0.5) is 2.55 m away
    with pytest.raises(UnreachablePoseError) as info:
        cell.ik((-2.6, 0.5, 0.0))
    err = info.value
    assert err.arm == 2 and "arm 2" in str(err)
    expected = math.hypot(-1.95 - BASES[1, 0], 0.5 - BASES[1, 1]) - 2.6
    assert err.shortfall == pytest.approx(expected, rel=1e-9)

    # inside the inner radius |l1 - l2| = 0.2 m: arm 1 wrist right on its base
    with pytest.raises(UnreachablePoseError) as info:
        cell.ik((-0.05, 0.5, 0.0))
    assert info.value.arm == 1
    assert info.value.shortfall == pytest.approx(0.2, rel=1e-9)


# ---------------------------------------------------------------- grasp matrix
def test_grasp_matrix_against_finite_differences(cell):
    rng = np.random.default_rng(10)
    h = 1e-6
    h2 = 1e-4
    for _ in range(30):
        x = np.array([rng.uniform(-0.5, 0.5), rng.uniform(1.45, 1.85), rng.uniform(-3.0, 3.0)])
        xd = rng.normal(0.0, 1.0, 3)
        J_o = cell.grasp_matrix(x)
        g0 = cell.grasp_poses(x).reshape(6)
        assert np.allclose(g0, grasp_poses_reference(x).reshape(6), atol=1e-14)
        gp = cell.grasp_poses(x + h * xd).reshape(6)
        gm = cell.grasp_poses(x - h * xd).reshape(6)
        assert_close(J_o @ xd, _pose_difference(gp, gm) / (2 * h), 1e-8, "J_o xd vs FD")
        # Jdot_o xd: d/dt (J_o(x + xd t) xd) and the second difference of the grasp poses
        acc = cell.grasp_matrix_dot_times_xd(x, xd)
        fd = (cell.grasp_matrix(x + h * xd) @ xd - cell.grasp_matrix(x - h * xd) @ xd) / (2 * h)
        assert_close(acc, fd, 1e-8, "Jdot_o xd vs FD of J_o xd")
        gp2 = _pose_difference(cell.grasp_poses(x + h2 * xd).reshape(6), g0)
        gm2 = _pose_difference(cell.grasp_poses(x - h2 * xd).reshape(6), g0)
        assert_close(acc, (gp2 + gm2) / h2**2, 1e-5, "Jdot_o xd vs FD2 of grasp poses")
