"""The controller interface of the simulation engine.

A controller reads :class:`~qbss_pin.plant.cooperative_plant.Measurements` (never the plant's
dynamics), may
carry its own states ``z`` (observer states, adaptive weights, integrators), and returns the
six motor voltages. The engine integrates ``z`` together with the plant in continuous time,
or updates it once per sample (forward Euler on ``dz/dt``, what a digital controller runs) in
sampled-data mode.
"""

from __future__ import annotations

import abc

import numpy as np
from numpy.typing import NDArray

from qbss_pin.control.compiled_law import CompiledLaw
from qbss_pin.plant.measurements import Measurements

Array = NDArray[np.float64]


class Controller(abc.ABC):
    """Base class of every controller.

    Attributes:
        name: Short name used in results and reports.
        n_states: Number of controller states.
        task_dimensions: The task-space dimensions the controller is written for: ``(3,)``
            (the planar cell's ``x, y, phi``; the default) or ``(6,)`` (a spatial cell's
            twist). The engine refuses, before the run, a plant whose task axes are not
            among them (a planar controller meeting a spatial plant).

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> class ObjectPD(qp.Controller):
        ...     # PD on the object pose, mapped to voltages by (17); no states of its own.
        ...
        ...     name = "object-pd"
        ...
        ...     def __init__(self, cell, trajectory, kp=3000.0, kd=150.0):
        ...         self.cell, self.trajectory, self.kp, self.kd = cell, trajectory, kp, kd
        ...
        ...     def reference(self, t):  # recorded as x_d, xd_d, xdd_d
        ...         return self.trajectory.evaluate(t)
        ...
        ...     def evaluate(self, t, z, meas):
        ...         x_d, xd_d, xdd_d = self.trajectory.evaluate(t)
        ...         u = xdd_d + self.kp * (x_d - meas.x_o) + self.kd * (xd_d - meas.xd_o)
        ...         v = self.cell.task_space_voltages_from_jacobians(
        ...             meas.J, meas.x_o[2], u, np.zeros(6))  # [V]
        ...         return v, np.zeros(0)  # voltages (6,) and dz/dt (n_states = 0)
        >>> scenario = qp.load_scenario("paper")
        >>> pd = ObjectPD(qp.build_cell(scenario), qp.build_trajectory(scenario))
        >>> result = qp.simulate_scenario(scenario, pd, horizon=0.05)
        >>> result.completed, result.metadata["controller"], result.voltages.shape
        (True, 'object-pd', (11, 6))
    """

    name: str = "controller"
    n_states: int = 0
    task_dimensions: tuple[int, ...] = (3,)

    def initial_state(self, meas: Measurements) -> Array:
        """Controller state at the start of a run, given the first measurements."""
        return np.zeros(self.n_states)

    @abc.abstractmethod
    def evaluate(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array]:
        """Voltages and state derivative.

        Args:
            t: Time [s].
            z: Controller state (n_states,).
            meas: Sensor readings at ``t``. In the engine's right-hand side these arrays are
                the plant's scratch buffers, overwritten by the next evaluation: copy what
                must outlive the call (the returned arrays must not alias them either).

        Returns:
            ``(v, dz_dt)``: commanded voltages (6,) [V] and ``dz/dt`` (n_states,).
        """

    def reference(self, t: float) -> tuple[Array, Array, Array] | None:
        """Desired object pose, twist and acceleration at ``t``, if the controller tracks one."""
        return None

    def signals(self, t: float, z: Array, meas: Measurements) -> dict[str, Array]:
        """Internal signals to record at output times (e.g. ``sigma_hat``), by name."""
        return {}

    def evaluate_recorded(
        self, t: float, z: Array, meas: Measurements
    ) -> tuple[Array, Array, dict[str, Array]]:
        """``(v, dz_dt, signals)`` at a recorded sample: :meth:`evaluate` and :meth:`signals`.

        A controller whose signals come out of the same computation as its voltages
        overrides this to compute them once (the engine calls it at every output time).
        """
        v, dz = self.evaluate(t, z, meas)
        return v, dz, self.signals(t, z, meas)

    def state_jacobian(self, t: float, z: Array, meas: Measurements) -> tuple[Array, Array] | None:
        """Analytic ``(dv/dz (6 x n), d(dz/dt)/dz (n x n))`` at fixed measurements, if known.

        The engine uses it for the implicit solvers' Jacobian; ``None`` (the default) makes it
        difference the controller instead.
        """
        return None

    def _loop_law(self) -> CompiledLaw | None:
        """The law as one compiled kernel, if this controller has one (internal).

        The engine calls it once per run and, when it gets a
        :class:`~qbss_pin.control.compiled_law.CompiledLaw` whose kernel it knows, evaluates
        plant + controller in one compiled call that must equal :meth:`evaluate` bit for bit;
        ``None`` (the default) keeps the general path through :meth:`evaluate`. A shipped
        controller returns ``None`` when a subclass overrides what its law reproduces. A
        controller written by a user leaves this alone.
        """
        return None

    def sampled_data_warnings(self, rate: float) -> list[str]:
        """Known reasons why this controller's gains may be unstable at ``rate`` [Hz]."""
        return []
