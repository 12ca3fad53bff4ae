"""Gains of the paper's controllers, Assumption 2 (38)-(41).

``K_v = (k_v + gamma) I_3``, ``K_p = mu K_v``, ``L_p = mu l_v I_3``, ``L_v = (l_v + mu) I_3``; the
internal-force gain ``K_I = k_I I_6`` of (18). The paper's values (Section 5): ``l_v = 45``,
``gamma = 5``, ``k_v = 15``, ``mu = 10``, ``K_I = 100 I_6``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments


@checked_arguments
@dataclass(frozen=True)
class ControlGains:
    """Scalar gains of (38)-(41) and (18), all > 0 (``k_internal`` >= 0).

    Attributes:
        l_v: Observer gain ``l_v`` [1/s].
        gamma: ``gamma`` [1/s].
        k_v: ``k_v`` [1/s] (the paper's stability proof assumes ``k_v > mu``).
        mu: ``mu`` [1/s].
        k_internal: Internal-force gain ``K_I`` (dimensionless in (18)).

    Examples:
        >>> import qbss_pin as qp
        >>> gains = qp.ControlGains(k_v=20.0)
        >>> gains.K_v, gains.K_p  # (39) [1/s], (38) [1/s^2]
        (25.0, 250.0)
        >>> gains.L_v, gains.L_p  # (41) [1/s], (40) [1/s^2]
        (55.0, 450.0)
        >>> qp.ControlGains(mu=0.0)
        Traceback (most recent call last):
            ...
        qbss_pin.errors.ParameterError: gains.mu = 0.0: must be finite and > 0
    """

    l_v: float = 45.0
    gamma: float = 5.0
    k_v: float = 15.0
    mu: float = 10.0
    k_internal: float = 100.0

    def __post_init__(self) -> None:
        """Validate every gain (finite; positive, ``k_internal`` may be zero)."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"gains.{f.name} = {value!r}: expected a number")
            ok = value >= 0 if f.name == "k_internal" else value > 0
            if not (math.isfinite(value) and ok):
                bound = ">= 0" if f.name == "k_internal" else "> 0"
                raise ParameterError(f"gains.{f.name} = {value!r}: must be finite and {bound}")

    @property
    def K_v(self) -> float:
        """Velocity gain ``K_v = k_v + gamma`` (39) [1/s]."""
        return self.k_v + self.gamma

    @property
    def K_p(self) -> float:
        """Position gain ``K_p = mu K_v`` (38) [1/s^2]."""
        return self.mu * self.K_v

    @property
    def L_p(self) -> float:
        """Observer gain ``L_p = mu l_v`` (40) [1/s^2]."""
        return self.mu * self.l_v

    @property
    def L_v(self) -> float:
        """Observer gain ``L_v = l_v + mu`` (41) [1/s]."""
        return self.l_v + self.mu
