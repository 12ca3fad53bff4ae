"""Gains of the paper's controllers, Assumption 2 (38)-(41).

``K_v = (k_v + gamma) I_3``, ``K_p = mu K_v``, ``L_p = mu l_v I_3``, ``L_v = (l_v + mu) I_3``; the
internal-force gain ``K_I = k_I I_6`` of (18). The paper's values (Section 5): ``l_v = 45``,
``gamma = 5``, ``k_v = 15``, ``mu = 10``, ``K_I = 100 I_6``.

The Section 4 proof needs two conditions on them besides positivity: ``k_v > mu`` (Assumption
2) and ``l_v > 2 K_v`` (used to bound the observer's cross terms in (70)). Gains that break
either are allowed (a stability analysis, ``qbss-pin stability``, can still show a loop
stable) but give a :class:`GainConditionWarning`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields

from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments


class GainConditionWarning(UserWarning):
    """Gains that break a condition of the paper's stability proof (``k_v > mu``, ``l_v > 2 K_v``).

    Examples:
        >>> import warnings
        >>> import qbss_pin as qp
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     gains = qp.ControlGains(k_v=20.0)  # 2 K_v = 50 > l_v = 45
        >>> [w.category.__name__ for w in caught]
        ['GainConditionWarning']
    """


@checked_arguments
@dataclass(frozen=True)
class ControlGains:
    """Scalar gains of (38)-(41) and (18), all > 0 (``k_internal`` >= 0).

    Attributes:
        l_v: Observer gain ``l_v`` [1/s].
        gamma: ``gamma`` [1/s].
        k_v: ``k_v`` [1/s] (the paper's stability proof assumes ``k_v > mu`` and
            ``l_v > 2 K_v``; see :class:`GainConditionWarning`).
        mu: ``mu`` [1/s].
        k_internal: Internal-force gain ``K_I`` (dimensionless in (18)).

    Examples:
        >>> import qbss_pin as qp
        >>> gains = qp.ControlGains(k_v=12.0)  # k_v > mu and l_v = 45 > 2 K_v = 34
        >>> gains.K_v, gains.K_p  # (39) [1/s], (38) [1/s^2]
        (17.0, 170.0)
        >>> gains.L_v, gains.L_p  # (41) [1/s], (40) [1/s^2]
        (55.0, 450.0)
        >>> gains.proof_conditions()  # the conditions of the Section 4 proof that fail
        []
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
        broken = self.proof_conditions()
        if broken:
            warnings.warn(
                f"gains l_v = {self.l_v:g}, gamma = {self.gamma:g}, k_v = {self.k_v:g}, "
                f"mu = {self.mu:g} break the paper's stability proof: {'; '.join(broken)}; the "
                f"loop may still be stable (check it with qbss-pin stability)",
                GainConditionWarning,
                stacklevel=4,  # past __post_init__, __init__ and the argument check
            )

    def proof_conditions(self) -> list[str]:
        """The conditions of the paper's Section 4 proof that these gains break, in words.

        ``k_v > mu`` (Assumption 2) and ``l_v > 2 K_v`` (the observer gain must dominate the
        velocity gain, used for (70)); an empty list when both hold.
        """
        broken = []
        if not self.k_v > self.mu:
            broken.append(f"k_v = {self.k_v:g} <= mu = {self.mu:g} (needs k_v > mu)")
        if not self.l_v > 2.0 * self.K_v:
            broken.append(f"l_v = {self.l_v:g} <= 2 K_v = {2.0 * self.K_v:g} (needs l_v > 2 K_v)")
        return broken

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
