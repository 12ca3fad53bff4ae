"""A controller of your own, compared with the paper's: object-space computed torque.

A controller reads the sensors (``Measurements``: encoder kinematics, wrist forces, object
twist) and returns the six motor voltages [V]. This one uses a model of the cell: it asks
for the object acceleration a = xdd_d - K_d e_dot - K_p e, the wrench that gives it,
M_c a + C_c xd_o + G_c (the object-space dynamics, with the motors' reflected inertia),
the joint torques J_e^T (pinv(J_o^T) wrench + F_Ic) of the voltage map (17), and inverts
the motors at steady state, v = R I + K_e qd with I = tau / K_t. It knows neither the
disturbance (84) nor the motors' inductance, but it has the model of the cell's dynamics,
exact here, which the paper's controllers do without (they learn what they miss). Both go
through run_study: results, metrics, figures, the report and run.html.

Run: python examples/custom_controller.py [OUTPUT_FOLDER]
"""

import sys
from pathlib import Path

import numpy as np

import qbss_pin as qp


class ComputedTorque(qp.Controller):
    """Object-space computed torque with internal-force feedback (no states)."""

    name = "computed-torque"
    n_states = 0

    def __init__(self, cell, trajectory, kp=100.0, kd=20.0, k_internal=20.0):
        self.cell, self.trajectory = cell, trajectory
        self.kp, self.kd, self.k_internal = kp, kd, k_internal  # [1/s^2], [1/s], [1]
        self.ohm_per_Kt = np.array([m.resistance / m.joint_torque_per_ampere for m in cell.motors])
        self.K_e = np.array([m.joint_back_emf_constant for m in cell.motors])  # [V s/rad]

    def reference(self, t):
        return self.trajectory.evaluate(t)

    def evaluate(self, t, z, meas):
        x_d, xd_d, xdd_d = self.trajectory.evaluate(t)
        a = xdd_d - self.kd * (meas.xd_o - xd_d) - self.kp * (meas.x_o - x_d)
        M_c, C_c, G_c = self.cell.object_space_dynamics(meas.x_o, meas.xd_o, meas.q)
        wrench = M_c @ a + C_c @ meas.xd_o + G_c  # [N, N, N m] on the object
        F_Ic = -self.k_internal * meas.F_I  # squeeze back towards zero internal force
        tau = self.cell.task_space_voltages_from_jacobians(meas.J, meas.x_o[2], wrench, F_Ic)
        return self.ohm_per_Kt * tau + self.K_e * meas.qd, np.zeros(0)  # voltages [V]


out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/custom_controller")
scenario = qp.load_scenario("paper")
cell = qp.build_cell(scenario)  # the controller's model: here the plant's own cell
mine = ComputedTorque(cell, qp.build_trajectory(scenario))

outcome = qp.run_study(scenario, ["observer", mine], out, force=True, horizon=6.0)
for name, m in outcome.metrics.items():
    print(f"{name:16s} RMS position error over the last half "
          f"{m['rms_position_error_last_half_m'] * 1e3:6.2f} mm, RMS internal-force error "
          f"{m['rms_internal_force_error_N']:.3f} N")  # fmt: skip
print(f"report: {out / 'report.md'}, 3D playback of both runs: {out / 'run.html'}")
