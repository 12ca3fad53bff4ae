"""Build the default cooperative cell and look at its closed-chain dynamics.

Run: python examples/cell_dynamics.py
"""

import numpy as np

from qbss_pin import CooperativeCell

cell = CooperativeCell.default()
x_o = np.array([-0.2768, 1.60, 0.0])  # object pose (x, y, phi) [m, m, rad]
xd_o = np.array([0.2, -0.1, 0.3])  # object twist [m/s, m/s, rad/s]

q = cell.ik(x_o)
print("joint angles q [rad]:", np.round(q, 4))
print("loop-closure residual:", cell.closure_residual(q, x_o))

M_c, C_c, G_c = cell.object_space_dynamics(x_o, xd_o, q)
print("M_c =\n", np.round(M_c, 4))
print("eigenvalues of M_c:", np.round(np.linalg.eigvalsh(M_c), 4))
print("G_c [N, N, N m]:", np.round(G_c, 4))

# Torques that hold the object still without squeezing it, plus a squeeze along x.
tau = cell.holding_torques(x_o, q)
squeeze = np.array([5.0, 0.0, 0.0, -5.0, 0.0, 0.0])  # internal wrench [N, N, N m]
tau_squeeze = tau + cell.jacobian_ee_in_world(q).T @ squeeze
for label, torques in (("holding", tau), ("holding + squeeze", tau_squeeze)):
    xdd, F = cell.forward_dynamics(x_o, np.zeros(3), torques, q=q)
    print(
        f"{label:18s} xdd_o = {np.round(xdd, 12)}, F_I = {np.round(cell.internal_force(x_o, F), 6)}"
    )
