"""A model-free task-space PID on the motor voltages, with internal-force control.

The baseline of the simulation engine's tests and benchmarks (not a controller of the paper):

    u   = xdd_d + K_p (x_d - x_o) + K_d (xd_d - xd_o) + K_i int (x_d - x_o)
    v   = J_e^T (pinv(J_o^T) u + K_I (F_Id - F_I) + F_Id)                      (as (17), (18))

Because the back-EMF adds strong joint damping (``K_t K_e / R`` per joint) and the voltage acts
roughly as a torque ``K_t / R v``, this loop is stable for a wide range of gains. The integral
term carries the gravity load without a model.
"""

from __future__ import annotations

import numpy as np

from .controller import Array, Controller
from .cooperative_cell import CooperativeCell
from .errors import ParameterError
from .plant import Measurements
from .trajectories import Trajectory


class TaskSpacePID(Controller):
    """Task-space PID on voltages with the internal-force loop (17), (18).

    Args:
        cell: The cell's kinematics (Jacobians, grasp matrix); its dynamics are not used.
        trajectory: Desired object trajectory.
        kp: Proportional gains (3,) or scalar [V/m, V/rad in the sense of (17)].
        kd: Derivative gains (3,) or scalar.
        ki: Integral gains (3,) or scalar.
        k_internal: Internal-force gain ``K_I`` (scalar, >= 0).
        F_Id: Desired internal force (6,) [N, N, N m]; zero by default.
    """

    name = "pid"
    n_states = 3

    def __init__(
        self,
        cell: CooperativeCell,
        trajectory: Trajectory,
        kp: float | Array = 5000.0,
        kd: float | Array = 200.0,
        ki: float | Array = 10000.0,
        k_internal: float = 10.0,
        F_Id: Array | None = None,
    ) -> None:
        self.cell = cell
        self.trajectory = trajectory
        self.kp = _gain("kp", kp)
        self.kd = _gain("kd", kd)
        self.ki = _gain("ki", ki)
        if not (np.isfinite(k_internal) and k_internal >= 0):
            raise ParameterError(f"k_internal = {k_internal!r}: must be finite and >= 0")
        self.k_internal = float(k_internal)
        self.F_Id = np.zeros(6) if F_Id is None else np.asarray(F_Id, dtype=float)

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """Desired pose, twist and acceleration at ``t``."""
        return self.trajectory.evaluate(t)

    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """Voltages (6,) [V] and the integrator derivative ``x_d - x_o`` (3,)."""
        x_d, xd_d, xdd_d = self.trajectory.evaluate(t)
        error = x_d - meas.x_o
        u = xdd_d + self.kp * error + self.kd * (xd_d - meas.xd_o) + self.ki * z
        v = self._voltages(meas, u)
        return v, error

    def _voltages(self, meas: Measurements, u: Array) -> Array:
        """``v = J_e^T (pinv(J_o^T) u + K_I (F_Id - F_I) + F_Id)`` (17), (18)."""
        F_Ic = self.k_internal * (self.F_Id - meas.F_I) + self.F_Id
        return self.cell.task_space_voltages_from_jacobians(meas.J, meas.x_o[2], u, F_Ic)


def _gain(name: str, value: float | Array) -> Array:
    gain = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(gain)) or np.any(gain < 0):
        raise ParameterError(f"{name} = {value!r}: gains must be finite and >= 0")
    return gain
