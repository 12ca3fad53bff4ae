"""The regressor ``Z_sigma`` of (14)-(15): three stacked bases, one per task axis.

``Z_sigma = [xi(s_1); xi(s_2); xi(s_3)]`` (3 n_terms,), ``sigma_hat = W_hat^T Z_sigma`` with
``W_hat`` (3 n_terms x 3), as in the paper (33 x 3 for 11 terms). The paper does not say what the
basis functions are evaluated at; the basis input ``s_i`` is configurable (DESIGN section 4):

- ``"time"`` (default): normalised time ``s = clip(t / T_f, 0, 1)``, the same on every axis,
  with ``T_f`` the regressor's time scale (a scenario's ``approximator.time_scale``, by
  default its horizon): a run shorter than ``T_f`` sees the same controller over its length;
- ``"phase"``: periodic phase ``s = (t mod P) / P`` with period ``P`` (default 2 pi, the period
  of the lemniscate);
- ``"error"``: a squashed per-axis tracking error ``s_i = (1 + tanh(e_i / c_i)) / 2`` with
  scale ``c_i``.

``evaluate`` also returns ``dZ/dt``, which the observer-based adaptation law (68) needs; for
the error input it uses the error-rate estimate the controller passes in (the observer's, for
the velocity-free controller).
"""

from __future__ import annotations

import math
import warnings
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from qbss_pin.approximation.kernels import stack_three
from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]

BASIS_INPUTS = ("time", "phase", "error")


class Basis(Protocol):
    """What the regressor needs from an approximator's basis (attributes may be read-only)."""

    @property
    def name(self) -> str:
        """Short name of the basis, for tables and reports."""
        ...

    @property
    def n_terms(self) -> int:
        """Number of basis functions per input."""
        ...

    def values_and_derivatives(self, t: Array) -> tuple[Array, Array]:
        """Basis values and their derivatives, shape ``t.shape + (n_terms,)``."""
        ...


# A basis may also have ``values_and_derivatives_at(s: float) -> (values, derivatives)``,
# shapes (n_terms,): a faster path for one scalar input (the time and phase inputs use it).


class TimeScaleWarning(UserWarning):
    """The time input passed the regressor's time scale: ``s = t / T_f`` is held at 1.

    Examples:
        >>> import warnings
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> regressor = qp.Regressor(qp.QBSSBasis(N=4), time_scale=2.0)  # T_f = 2 s
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     Z, _ = regressor.evaluate(3.0, np.zeros(3), np.zeros(3))  # t = 3 s > T_f
        >>> [w.category.__name__ for w in caught]
        ['TimeScaleWarning']
        >>> bool(np.allclose(Z[:5], qp.QBSSBasis(N=4).values(1.0)))  # s held at 1
        True
    """


@checked_arguments
class Regressor:
    """Builds ``Z_sigma`` (and its time derivative) from a basis and a basis-input rule.

    Args:
        basis: The approximator basis (e.g. :class:`~qbss_pin.approximation.qbss.QBSSBasis`).
        basis_input: ``"time"``, ``"phase"`` or ``"error"`` (see the module docstring).
        time_scale: ``T_f`` of the time input ``s = t / T_f`` [s], > 0. Past ``T_f`` the
            input is held at ``s = 1`` (the basis is defined on [0, 1]), and the first such
            time gives a :class:`TimeScaleWarning`.
        phase_period: ``P`` for the phase input [s], > 0.
        error_scale: ``c`` (3,) for the error input [m, m, rad], > 0.

    Attributes:
        n_terms: Terms per axis.
        size: Entries of ``Z_sigma``, ``3 n_terms``.

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> basis = qp.QBSSBasis(N=10)
        >>> regressor = qp.Regressor(basis, basis_input="time", time_scale=20.0)  # T_f [s]
        >>> regressor.n_terms, regressor.size  # 11 terms per axis, Z_sigma of 33 entries
        (11, 33)
        >>> Z, Z_dot = regressor.evaluate(10.0, np.zeros(3), np.zeros(3))  # s = t / T_f = 0.5
        >>> bool(np.allclose(Z[:11], basis.values(0.5)))
        True
        >>> bool(np.allclose(Z_dot[:11], basis.derivatives(0.5) / 20.0))  # dZ/dt [1/s]
        True
    """

    def __init__(
        self,
        basis: Basis,
        basis_input: str = "time",
        time_scale: float = 20.0,
        phase_period: float = 2.0 * math.pi,
        error_scale: tuple[float, float, float] = (0.05, 0.05, 0.05),
    ) -> None:
        if basis_input not in BASIS_INPUTS:
            raise ParameterError(
                f"basis_input = {basis_input!r}: valid inputs are {', '.join(BASIS_INPUTS)}"
            )
        for name, value in (("time_scale", time_scale), ("phase_period", phase_period)):
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} = {value!r} [s]: must be finite and > 0")
        scale = np.asarray(error_scale, dtype=float)
        if scale.shape != (3,) or not np.all(np.isfinite(scale) & (scale > 0)):
            raise ParameterError(f"error_scale = {error_scale!r}: need three finite values > 0")
        self.basis = basis
        self.basis_input = basis_input
        self.time_scale = float(time_scale)
        self._warned_past_time_scale = False
        self.phase_period = float(phase_period)
        self.error_scale = scale
        self.n_terms = int(basis.n_terms)
        self.size = 3 * self.n_terms
        self._cache_t: float | None = None
        self._cache: tuple[Array, Array] | None = None
        #: ``values_and_derivatives_at(s)`` of the basis (one scalar input), if it has it.
        self._values_and_derivatives_at = getattr(basis, "values_and_derivatives_at", None)

    def inputs(self, t: float, e: Array, e_dot: Array) -> tuple[Array, Array]:
        """Basis inputs ``s`` (3,) and their rates ``ds/dt`` (3,) [1/s]."""
        if self.basis_input != "error":
            s, s_dot = self._time_input(t)
            return np.full(3, s), np.full(3, s_dot)
        th = np.tanh(e / self.error_scale)
        return 0.5 * (1.0 + th), 0.5 * (1.0 - th * th) / self.error_scale * e_dot

    def _time_input(self, t: float) -> tuple[float, float]:
        """The input ``s`` and its rate ``ds/dt`` [1/s] shared by every axis (time, phase)."""
        if self.basis_input == "time":
            ratio = t / self.time_scale
            inside = 0.0 <= ratio <= 1.0
            if not inside and ratio > 1.0 + 1e-9 and not self._warned_past_time_scale:
                self._warn_past_time_scale(t)
            return min(max(ratio, 0.0), 1.0), (1.0 / self.time_scale if inside else 0.0)
        return (t % self.phase_period) / self.phase_period, 1.0 / self.phase_period

    def _warn_past_time_scale(self, t: float) -> None:
        """Say once that the time input is held at 1 from ``t`` [s] on."""
        self._warned_past_time_scale = True
        warnings.warn(
            f"t = {t:.6g} s is past the regressor's time scale T_f = {self.time_scale:g} s: the "
            f"basis input s = t / T_f is held at 1 from here on, so the regressor no longer "
            f"changes; give the regressor a time scale of at least the run's horizon, or use "
            f"the phase input",
            TimeScaleWarning,
            stacklevel=3,
        )

    def evaluate(self, t: float, e: Array, e_dot: Array) -> tuple[Array, Array]:
        """``Z_sigma`` (3 n_terms,) and ``dZ_sigma/dt`` (3 n_terms,) at time ``t`` [s].

        Args:
            t: Time [s].
            e: Tracking error ``x_o - x_d`` (3,) (used by the error input).
            e_dot: Its rate, measured or estimated (3,) (used by the error input's ``dZ/dt``).

        Returns:
            ``(Z, Z_dot)``. For the time and phase inputs they depend on ``t`` only and the
            last pair is reused while ``t`` repeats (an implicit solver evaluates many
            states at one time): treat them as read-only.
        """
        if self.basis_input == "error":
            s, s_dot = self.inputs(t, e, e_dot)
            xi, dxi = self.basis.values_and_derivatives(s)  # (3, n_terms)
            return xi.reshape(-1), (dxi * s_dot[:, None]).reshape(-1)
        if t == self._cache_t and self._cache is not None:
            return self._cache
        result = (np.empty(self.size), np.empty(self.size))
        self.write_into(t, result[0], result[1])
        self._cache_t, self._cache = t, result
        return result

    def write_into(self, t: float, Z: Array, Z_dot: Array) -> None:
        """:meth:`evaluate` at time ``t`` [s] for the time and phase inputs, into ``Z``, ``Z_dot``.

        Args:
            t: Time [s].
            Z: Output (3 n_terms,).
            Z_dot: Output (3 n_terms,) [1/s].
        """
        s, s_dot = self._time_input(t)
        at = self._values_and_derivatives_at
        # same input on every axis; the compiled scalar path of the basis when it has one
        if at is not None:
            xi, dxi = at(s)
        else:
            xi, dxi = (np.ascontiguousarray(a, dtype=float).reshape(-1)
                       for a in self.basis.values_and_derivatives(s))  # fmt: skip
        if xi.shape != (self.n_terms,) or dxi.shape != (self.n_terms,):
            raise ParameterError(
                f"the basis returned {xi.shape} values and {dxi.shape} derivatives at one input; "
                f"expected ({self.n_terms},) each (its n_terms)"
            )
        stack_three(xi, dxi, float(s_dot), Z, Z_dot)
