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

from qbss_pin.control.compiled_law import CompiledLaw, reference_writer
from qbss_pin.control.controller import Array, Controller
from qbss_pin.control.internal_force import internal_force_demand
from qbss_pin.control.kernels import pid_law, pid_loop_law, pid_workspace
from qbss_pin.control.trajectories import Trajectory
from qbss_pin.errors import ParameterError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.plant.measurements import Measurements
from qbss_pin.utils.arguments import checked_arguments
from qbss_pin.utils.overrides import uses_definitions_of


@checked_arguments
class TaskSpacePID(Controller):
    """Task-space PID on voltages with the internal-force loop (17), (18).

    Args:
        cell: The cell's kinematics (Jacobians, grasp matrix); its dynamics are not used.
        trajectory: Desired object trajectory.
        kp: Proportional gains (3,) or scalar [V/m, V/rad in the sense of (17)].
        kd: Derivative gains (3,) or scalar [V s/m, V s/rad in the same sense].
        ki: Integral gains (3,) or scalar [V/(m s), V/(rad s) in the same sense].
        k_internal: Internal-force gain ``K_I`` (scalar, dimensionless, >= 0).
        F_Id: Desired internal force (6,) [N, N, N m]; zero by default.

    Examples:
        >>> import qbss_pin as qp
        >>> scenario = qp.load_scenario("paper")
        >>> cell, trajectory = qp.build_cell(scenario), qp.build_trajectory(scenario)
        >>> pid = qp.TaskSpacePID(cell, trajectory, kp=5000.0, kd=200.0, ki=10000.0)
        >>> pid.name, pid.n_states  # the integral of x_d - x_o [m s, m s, rad s]
        ('pid', 3)
        >>> result = qp.simulate_scenario(scenario, pid, horizon=0.05)
        >>> result.completed, result.controller_states.shape
        (True, (11, 3))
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
        self.F_Id = internal_force_demand(cell, trajectory, F_Id)
        self._voltage_map = cell.task_space_voltages_from_jacobians
        self._reference_t: float | None = None
        self._reference_value: tuple[Array, Array, Array] = trajectory.evaluate(0.0)

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """Desired pose, twist and acceleration at ``t``.

        The last value is reused while ``t`` repeats: treat the arrays as read-only.
        """
        if t != self._reference_t:
            self._reference_t, self._reference_value = t, self.trajectory.evaluate(t)
        return self._reference_value

    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """Voltages (6,) [V] and the integrator derivative ``x_d - x_o`` (3,)."""
        x_d, xd_d, xdd_d = self.reference(t)
        u, error, F_Ic = np.empty(3), np.empty(3), np.empty(6)
        pid_law(
            meas.x_o, meas.xd_o, x_d, xd_d, xdd_d, z, self.kp, self.kd, self.ki, meas.F_I,
            self.F_Id, self.k_internal, u, error, F_Ic,
        )  # fmt: skip
        return self._voltage_map(meas.J, meas.x_o[2], u, F_Ic), error  # (17)

    def _loop_law(self) -> CompiledLaw | None:
        """:meth:`evaluate` as one compiled right-hand side (:mod:`qbss_pin.control.kernels`).

        The gains as they are when the run starts (workspace:
        :func:`~qbss_pin.control.kernels.pid_workspace`).
        """
        if not uses_definitions_of(self, TaskSpacePID, ("evaluate", "reference")):
            return None
        ws = pid_workspace(self.kp, self.kd, self.ki, self.F_Id, self.k_internal)
        write_reference = reference_writer(self, ws.reference)
        recorded = uses_definitions_of(self, TaskSpacePID, ("evaluate_recorded", "signals"))
        return CompiledLaw(pid_loop_law, ws.array, write_reference,
                           _no_signals if recorded else None, ws.reference)  # fmt: skip


def _no_signals(t: float, Y: Array) -> dict[str, Array]:
    """The PID records no signals (:meth:`Controller.signals`)."""
    return {}


def _gain(name: str, value: float | Array) -> Array:
    gain = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(gain)) or np.any(gain < 0):
        raise ParameterError(f"{name} = {value!r}: gains must be finite and >= 0")
    return gain
