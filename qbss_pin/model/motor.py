"""Permanent-magnet DC motor driving one joint through a gear.

Model (DESIGN section 2), with the gear ``q = r theta_m``::

    L dI/dt + R I + K_b theta_m_dot = v                (armature circuit)
    J_m theta_m_ddot + B_m theta_m_dot + r tau = K_m I  (rotor)

Seen from the joint, the motor therefore delivers the torque ``(K_m / r) I`` and adds the
reflected rotor inertia ``J_m / r^2`` and damping ``B_m / r^2``; the back-EMF is
``(K_b / r) q_dot``.

A motor may have a current limit ``I_max`` (its drive's): the drive then applies the
voltage within ``[K_e qd - R I_max, K_e qd + R I_max]`` (:meth:`DCMotor.drive_voltage`), the
band whose steady-state current is within ``+-I_max``, so that
``dI/dt <= (R / L) (I_max - I)`` and the current never passes the limit (see
``docs/simulation.md``, "A realistic digital loop").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments


@checked_arguments
@dataclass(frozen=True)
class DCMotor:
    """Parameters of one geared DC motor (defaults: DESIGN section 3).

    Attributes:
        resistance: Armature resistance ``R`` [ohm], > 0.
        inductance: Armature inductance ``L`` [H], > 0.
        back_emf_constant: ``K_b`` [V s/rad] at the rotor, > 0.
        torque_constant: ``K_m`` [N m/A] at the rotor, > 0.
        rotor_inertia: ``J_m`` [kg m^2], >= 0.
        rotor_damping: Viscous friction ``B_m`` [N m s/rad] at the rotor, >= 0.
        gear_ratio: ``r`` in ``q = r theta_m`` (dimensionless), > 0; 0.01 is a 100:1 reduction.
        current_limit: Largest armature current ``I_max`` [A] the drive lets through, > 0, or
            ``None`` (the default) for none (:meth:`drive_voltage`).

    Examples:
        >>> import qbss_pin as qp
        >>> motor = qp.DCMotor()  # R = 1.6 ohm, L = 4.8 mH, K_m = K_b = 0.26, r = 0.01
        >>> motor.joint_torque_per_ampere, motor.joint_back_emf_constant  # K_m/r, K_b/r
        (26.0, 26.0)
        >>> qp.DCMotor(resistance=0.8).resistance  # [ohm]
        0.8
    """

    resistance: float = 1.6
    inductance: float = 4.8e-3
    back_emf_constant: float = 0.26
    torque_constant: float = 0.26
    rotor_inertia: float = 2e-4
    rotor_damping: float = 1e-3
    gear_ratio: float = 0.01
    current_limit: float | None = None

    def __post_init__(self) -> None:
        """Validate every field: finite, positive (inertia and damping may be zero)."""
        may_be_zero = {"rotor_inertia", "rotor_damping"}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "current_limit" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(
                    f"DCMotor.{f.name} = {value!r} has the wrong type: expected a number"
                )
            valid = value >= 0 if f.name in may_be_zero else value > 0
            if not (math.isfinite(value) and valid):
                bound = ">= 0" if f.name in may_be_zero else "> 0"
                raise ParameterError(
                    f"DCMotor.{f.name} = {value!r} is out of range: must be finite and {bound}"
                )

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen at the joint, ``J_m / r^2`` [kg m^2]."""
        return self.rotor_inertia / self.gear_ratio**2

    @property
    def reflected_damping(self) -> float:
        """Rotor damping seen at the joint, ``B_m / r^2`` [N m s/rad]."""
        return self.rotor_damping / self.gear_ratio**2

    @property
    def joint_torque_per_ampere(self) -> float:
        """Joint torque per armature current, ``K_m / r`` [N m/A]."""
        return self.torque_constant / self.gear_ratio

    @property
    def joint_back_emf_constant(self) -> float:
        """Back-EMF per joint rate, ``K_b / r`` [V s/rad]."""
        return self.back_emf_constant / self.gear_ratio

    def drive_voltage(self, voltage: float, joint_rate: float) -> float:
        """The voltage [V] the drive applies for the commanded ``voltage`` [V].

        Without a current limit, ``voltage``. With one, ``voltage`` clipped to
        ``[K_e qd - R I_max, K_e qd + R I_max]`` (``K_e = K_b / r``): the voltages whose
        steady-state current at this joint rate is within ``+-I_max``. Then
        ``L dI/dt = v - R I - K_e qd <= R (I_max - I)``, so a current at or below the limit
        stays there (it approaches ``I_max`` with the armature time constant ``L / R``), and
        symmetrically for ``-I_max``. A supply limit applies after this (the plant's).

        Args:
            voltage: Commanded voltage [V].
            joint_rate: Joint rate ``qd`` [rad/s].

        Examples:
            >>> import qbss_pin as qp
            >>> motor = qp.DCMotor(current_limit=2.0)  # [A]; R = 1.6 ohm
            >>> motor.drive_voltage(10.0, 0.0), motor.drive_voltage(-1.0, 0.0)  # [V]
            (3.2, -1.0)
        """
        if self.current_limit is None:
            return voltage
        emf = self.joint_back_emf_constant * joint_rate
        band = self.resistance * self.current_limit
        return min(max(voltage, emf - band), emf + band)

    def current_rate(self, current: float, voltage: float, joint_rate: float) -> float:
        """Armature current rate ``dI/dt = (v - R I - (K_b / r) qd) / L`` [A/s].

        Args:
            current: Armature current ``I`` [A].
            voltage: Applied voltage ``v`` [V].
            joint_rate: Joint rate ``qd`` [rad/s].
        """
        return (
            voltage - self.resistance * current - self.joint_back_emf_constant * joint_rate
        ) / self.inductance

    def blocked_rotor_current(self, voltage: float, t: float) -> float:
        """Current [A] after a voltage step at ``t = 0`` with the rotor held still.

        ``I(t) = (v / R) (1 - exp(-R t / L))`` (analytic first-order response).

        Args:
            voltage: Step voltage ``v`` [V].
            t: Time since the step [s].
        """
        return voltage / self.resistance * -math.expm1(-self.resistance * t / self.inductance)
