"""The end effectors' drift ``Jdot qd`` in closed form on the planar cells (the hot path's).

Independent reference: Pinocchio's ``getFrameClassicalAcceleration`` after
``forwardKinematics(q, qd, 0)``, the calls the closed form replaces, at random states of every
shipped planar cell (planar URDF arms and the real robots' planar sub-chains).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import qbss_pin as qp
from qbss_pin.model.kernels import is_planar_z_chain, planar_chain_bias_into

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.mark.parametrize("name", sorted(qp.shipped_cells()))
def test_the_closed_form_drift_is_pinocchios_classical_acceleration(name):
    cell = qp.load_cell(name)
    assert cell.planar_z_chain
    model, data = cell.model, cell.data
    rng = np.random.default_rng(7)
    bias = np.empty((2, 6))
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        qd = rng.uniform(-3.0, 3.0, model.nv)
        pin.computeJointJacobians(model, data, q)
        J1, J2 = (pin.getFrameJacobian(model, data, f, LWA) for f in cell.ee_frame_ids)
        planar_chain_bias_into(J1, J2, qd, bias)
        pin.forwardKinematics(model, data, q, qd, np.zeros(model.nv))
        for i, f in enumerate(cell.ee_frame_ids):
            expected = pin.getFrameClassicalAcceleration(model, data, f, LWA).vector
            scale = max(1.0, float(np.abs(expected).max()))
            np.testing.assert_allclose(bias[i], expected, rtol=0, atol=1e-12 * scale)


def test_a_joint_off_the_z_axis_is_not_a_planar_z_chain():
    cell = qp.load_cell("default")
    pin.computeJointJacobians(cell.model, cell.data, pin.neutral(cell.model))
    J1, J2 = (pin.getFrameJacobian(cell.model, cell.data, f, LWA) for f in cell.ee_frame_ids)
    assert is_planar_z_chain(J1, J2)
    tilted = J1.copy()
    tilted[3:6, 1] = [0.0, np.sin(0.01), np.cos(0.01)]  # joint 2's axis tilted by 0.01 rad
    assert not is_planar_z_chain(tilted, J2)
    prismatic = J2.copy()
    prismatic[3:6, 4] = 0.0  # no angular part: a sliding joint
    assert not is_planar_z_chain(J1, prismatic)
