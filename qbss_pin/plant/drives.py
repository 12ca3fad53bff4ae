"""What every electrically driven cell plant shares: the motors' circuits, drives and disturbance.

:class:`MotorDrives` is the part of a plant that does not depend on the cell's task space: the
motor table (``K_t = K_m / r``, ``R``, ``L``, ``K_e = K_b / r`` per joint), the voltage limit,
the current-limiting drives and the joint disturbance ``tau_d(t)`` with its per-time cache.
The planar :class:`~qbss_pin.plant.cooperative_plant.CooperativePlant` and the spatial
:class:`~qbss_pin.plant.spatial_plant.SpatialPlant` both build on it, so a motor or a drive
behaves the same whatever the cell (STYLE.md point 10). With ``n`` joints::

    L dI/dt = v - R I - K_e qd
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from qbss_pin.errors import ParameterError
from qbss_pin.model.motor import DCMotor
from qbss_pin.plant.disturbance import NoDisturbance

Array = NDArray[np.float64]


class MotorDrives:
    """The motors' electrical side of a plant, and its joint disturbance (a base class).

    Attributes (set by :meth:`_init_drives`):
        resistance, inductance, torque_per_ampere, back_emf: Per joint (n,) [ohm], [H],
            [N m/A at the joint], [V s/rad at the joint].
        current_limits: The drives' current limits (n,) [A] (``inf`` for a motor without),
            or ``None`` when no motor has one.
        voltage_limit: Symmetric saturation of every voltage [V], or ``None``.
        disturbance: ``t -> tau_d`` (n,) [N m].
    """

    def _init_drives(
        self,
        motors: Sequence[DCMotor],
        n: int,
        disturbance: Callable[[float], Array] | None,
        voltage_limit: float | None,
    ) -> None:
        """Build the motor table, the current band and the disturbance cache for ``n`` joints."""
        if voltage_limit is not None and not (math.isfinite(voltage_limit) and voltage_limit > 0):
            raise ParameterError(
                f"voltage_limit = {voltage_limit!r} [V]: must be None or finite and > 0"
            )
        self.disturbance = disturbance if disturbance is not None else NoDisturbance()
        self.voltage_limit = voltage_limit
        self.resistance: Array = np.array([m.resistance for m in motors])
        self.inductance: Array = np.array([m.inductance for m in motors])
        self.torque_per_ampere: Array = np.array([m.joint_torque_per_ampere for m in motors])
        self.back_emf: Array = np.array([m.joint_back_emf_constant for m in motors])
        self._motor_table = np.array(
            [self.torque_per_ampere, self.resistance, self.inductance, self.back_emf]
        )
        limits = [m.current_limit for m in motors]
        #: The drives' current limits (n,) [A] (``inf`` for a motor without), or ``None``
        #: when no motor has one.
        self.current_limits: Array | None = (
            None
            if all(limit is None for limit in limits)
            else np.array([np.inf if limit is None else float(limit) for limit in limits])
        )
        self._current_band = (
            None if self.current_limits is None else self.resistance * self.current_limits
        )
        self._tau_d_t: float | None = None
        self._tau_d: Array = np.zeros(n)
        self._tau_d_source: Callable[[float], Array] | None = None

    def disturbance_at(self, t: float) -> Array:
        """Disturbance torques ``tau_d(t)`` (n,) [N m], read-only.

        The last value is reused while ``t`` repeats (an implicit solver and its Jacobian
        evaluate many states at one time; the disturbance is a function of time only).
        """
        source = self.disturbance
        if t != self._tau_d_t or source is not self._tau_d_source:
            tau_d = source(t)
            if not getattr(type(source), "returns_fresh_arrays", False):
                tau_d = np.array(tau_d, dtype=float)  # a copy: the caller's stays writable
            tau_d.setflags(write=False)
            self._tau_d_t, self._tau_d, self._tau_d_source = t, tau_d, source
        return self._tau_d

    def saturate(self, v: Array) -> Array:
        """Apply the voltage limit (if any) to the commanded voltages (n,) [V]."""
        if self.voltage_limit is None:
            return v
        return np.clip(v, -self.voltage_limit, self.voltage_limit)

    def drive_voltages(self, v: Array, qd: Array) -> Array:
        """The voltages (n,) [V] the drives apply for the voltages ``v`` (within the limit).

        Without current limits, ``v`` itself. With them (:attr:`current_limits`), each
        motor's voltage clipped to ``[K_e qd - R I_max, K_e qd + R I_max]`` (see
        :meth:`~qbss_pin.model.motor.DCMotor.drive_voltage`), then to the voltage limit: the
        current cannot pass ``+-I_max`` while the supply can give that band.

        Args:
            v: Voltages within the voltage limit (n,) [V].
            qd: Joint rates (n,) [rad/s].
        """
        band = self._current_band
        if band is None:
            return v
        emf = self.back_emf * qd
        return self.saturate(np.minimum(np.maximum(v, emf - band), emf + band))
