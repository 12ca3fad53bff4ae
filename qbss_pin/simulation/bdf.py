"""SciPy's BDF method with its step arithmetic compiled (the engine's default stiff solver).

:class:`CompiledBDF` is :class:`scipy.integrate.BDF` (variable order 1-5, quasi-constant step
size, NDF modification, Shampine and Reichelt 1997) with the same formulas, constants and
step-size and order control, step for step; only where the arithmetic runs changes. SciPy
spends about 150 us of Python per step on 100-vectors (predictor, Newton bookkeeping, error
norms, the difference-array updates, the dense output), a quarter of a paper-study run; here
each of those is one compiled call. The linear algebra of the Newton iterations, the
factorisation of ``I - c J`` and its solves, is exact either way but exploits structure: when
a trailing block of the Jacobian is diagonal (the adaptive weights of the paper's controllers:
99 of the 111 states of ``full``), that block is eliminated and only the small Schur
complement is LU-factorised, in one compiled call; otherwise LAPACK ``getrf``/``getrs`` are
called directly, the routines behind ``scipy.linalg.lu_factor``/``lu_solve``.

The results agree with SciPy's to rounding: elementwise operations are the same, but sums
(the RMS norms, the difference-array products, the block elimination) are accumulated in a
different order, so the two solvers' states differ by rounding, far below the tolerances
(``tests/test_bdf.py`` checks step sequences, counts and solutions against SciPy's BDF).
``SimulationOptions(method="scipy-BDF")`` runs SciPy's own class for comparison.

Limits: dense real ``float64`` problems with a callable Jacobian or SciPy's finite-
difference one (no sparse Jacobians, no complex states), forward or backward in time.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import integrate
from scipy.integrate._ivp.base import DenseOutput
from scipy.linalg import LinAlgWarning
from scipy.linalg.lapack import dgetrf as _getrf
from scipy.linalg.lapack import dgetrs as _getrs

from qbss_pin.simulation.kernels.bdf import (
    _CONVERGED,
    _DIVERGING,
    _NOT_FINITE,
    _SMALL_TAIL_PIVOT,
    _change_differences,
    _diagonal_tail_start,
    _error_norm,
    _identity_minus,
    _interpolate_rows,
    _newton_rhs,
    _newton_update,
    _predict,
    _scaled_norm,
    _schur_factor,
    _schur_solve,
    _update_differences,
)

Array = NDArray[np.float64]

#: SciPy's BDF constants (``scipy/integrate/_ivp/bdf.py``).
MAX_ORDER = 5
NEWTON_MAXITER = 4
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0


#: Smallest trailing diagonal block of the Jacobian that is eliminated (see _factor).
_MIN_DIAGONAL_TAIL = 16

#: Dense LU ``(factors, pivots)`` or the block elimination ``(S, piv, a22, W, A12)``.
_Factors = tuple[Array, ...]


def _warn_singular(info: int) -> None:
    """SciPy's warning for an exactly zero pivot."""
    warnings.warn(
        f"Diagonal number {info} is exactly zero. Singular matrix.", LinAlgWarning, stacklevel=4
    )


class CompiledBDF(integrate.BDF):
    """:class:`scipy.integrate.BDF` with compiled step arithmetic (same algorithm).

    Takes SciPy's arguments (``fun, t0, y0, t_bound, max_step, rtol, atol, jac,
    first_step``); the start (first evaluation, initial step, first Jacobian) is SciPy's
    own. ``jac_sparsity`` and complex states are not supported.

    Raises:
        ValueError: A sparse Jacobian or a non-real state (use SciPy's BDF for those).
    """

    def __init__(self, fun, t0, y0, t_bound, **kwargs: Any) -> None:
        if kwargs.get("jac_sparsity") is not None:
            raise ValueError("CompiledBDF: jac_sparsity is not supported (use scipy's BDF)")
        super().__init__(fun, t0, y0, t_bound, **kwargs)
        if self.y.dtype != np.float64 or not isinstance(self.J, np.ndarray):
            raise ValueError(
                "CompiledBDF: needs a real float64 state and a dense Jacobian (use scipy's BDF)"
            )
        n = self.n
        self._atol = np.ascontiguousarray(np.broadcast_to(self.atol, (n,)), dtype=float)
        self._a = np.empty((n, n), order="F")  # I - c J, factorised in place
        self._b = np.empty(n)  # Newton right-hand side
        self._rtol = float(self.rtol)
        self._gamma = np.ascontiguousarray(self.gamma, dtype=float)
        self._alpha = [float(a) for a in self.alpha]
        self._error_const = [float(e) for e in self.error_const]

    # ------------------------------------------------------------------ linear algebra
    def _factor(self, c: float, J: Array) -> _Factors:
        """Factors of ``I - c J`` (``lu_factor``'s checks, count and warning).

        When the trailing block of ``J`` is diagonal (``n - k >= max(16, n / 4)`` states,
        found by :func:`_diagonal_tail_start`; the adaptive weights of the paper's
        controllers), that block is eliminated and only its ``k x k`` Schur complement is
        LU-factorised: exact block elimination, about 10x cheaper than one dense LU of the
        whole matrix. Otherwise one dense LAPACK ``getrf``.
        """
        self.nlu += 1
        n = self.n
        k = _diagonal_tail_start(J)
        if n - k >= max(_MIN_DIAGONAL_TAIL, n // 4):
            m = n - k
            S, piv = np.empty((k, k)), np.empty(k, dtype=np.int64)
            a22, W, A12 = np.empty(m), np.empty((m, k)), np.empty((k, m))
            info = _schur_factor(c, J, k, S, piv, a22, W, A12)
            if info == _NOT_FINITE:
                raise ValueError("array must not contain infs or NaNs")
            if info != _SMALL_TAIL_PIVOT:
                if info > 0:
                    _warn_singular(info)
                return S, piv, a22, W, A12
        if not _identity_minus(c, J, self._a):
            raise ValueError("array must not contain infs or NaNs")
        factors, pivots, info = _getrf(self._a, overwrite_a=True)
        if info > 0:
            _warn_singular(info)
        return factors, pivots

    def _solve(self, LU: _Factors, b: Array) -> Array:
        """``(I - c J)^-1 b`` from :meth:`_factor` (overwrites ``b``)."""
        if len(LU) == 2:
            return _getrs(LU[0], LU[1], b, overwrite_b=True)[0]
        x = np.empty(self.n)
        _schur_solve(*LU, b, x)
        return x

    # ------------------------------------------------------------------ one step
    def _solve_bdf_system(
        self, t_new: float, y_predict: Array, c: float, psi: Array, LU: _Factors,
        scale: Array,
    ) -> tuple[bool, int, Array, Array]:  # fmt: skip
        """SciPy's ``solve_bdf_system``: simplified Newton iterations on the BDF equations."""
        y = y_predict.copy()
        d = np.zeros(self.n)
        b = self._b
        dy_norm_old = -1.0  # none yet
        converged = False
        k = 0
        for k in range(NEWTON_MAXITER):  # k + 1 iterations are returned, as SciPy does
            f = self.fun(t_new, y)
            finite = _newton_rhs(f, c, psi, d, b)
            if finite == 0:  # the right-hand side is not finite
                break
            if finite == 1:  # c f - psi - d overflowed: lu_solve would refuse it
                raise ValueError("array must not contain infs or NaNs")
            dy = self._solve(LU, b)
            outcome, dy_norm = _newton_update(
                dy, scale, y, d, dy_norm_old, float(NEWTON_MAXITER - k), self.newton_tol
            )
            if outcome == _DIVERGING:
                break
            if outcome == _CONVERGED:
                converged = True
                break
            dy_norm_old = dy_norm
        return converged, k + 1, y, d

    def _change_D(self, order: int, factor: float) -> None:
        _change_differences(self.D, order, factor)

    def _step_impl(self) -> tuple[bool, str | None]:
        """One step, as ``scipy.integrate.BDF._step_impl``."""
        t = self.t
        D = self.D
        direction = self.direction
        max_step = self.max_step
        min_step = 10 * abs(np.nextafter(t, direction * np.inf) - t)
        order = self.order
        if self.h_abs > max_step:
            h_abs = max_step
            self._change_D(order, max_step / self.h_abs)
            self.n_equal_steps = 0
        elif self.h_abs < min_step:
            h_abs = min_step
            self._change_D(order, min_step / self.h_abs)
            self.n_equal_steps = 0
        else:
            h_abs = self.h_abs

        atol, rtol = self._atol, self._rtol
        alpha_order = self._alpha[order]
        J = self.J
        LU = self.LU
        current_jac = self.jac is None
        n = self.n
        y_predict, scale, psi = np.empty(n), np.empty(n), np.empty(n)

        step_accepted = False
        while not step_accepted:
            if h_abs < min_step:
                return False, self.TOO_SMALL_STEP
            h = h_abs * direction
            t_new = t + h
            if direction * (t_new - self.t_bound) > 0:
                t_new = self.t_bound
                self._change_D(order, abs(t_new - t) / h_abs)
                self.n_equal_steps = 0
                LU = None
            h = t_new - t
            h_abs = abs(h)

            _predict(D, order, self._gamma, alpha_order, atol, rtol, y_predict, scale, psi)

            converged = False
            c = h / alpha_order
            while not converged:
                if LU is None:
                    LU = self._factor(c, J)
                converged, n_iter, y_new, d = self._solve_bdf_system(
                    t_new, y_predict, c, psi, LU, scale
                )
                if not converged:
                    if current_jac:
                        break
                    J = self.jac(t_new, y_predict)
                    LU = None
                    current_jac = True

            if not converged:
                factor = 0.5
                h_abs *= factor
                self._change_D(order, factor)
                self.n_equal_steps = 0
                LU = None
                continue

            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
            error_norm = _error_norm(self._error_const[order], d, y_new, atol, rtol, scale)
            if error_norm > 1:
                factor = max(MIN_FACTOR, safety * error_norm ** (-1 / (order + 1)))
                h_abs *= factor
                self._change_D(order, factor)
                self.n_equal_steps = 0
                # as SciPy: no convergence problem, so the LU is kept
            else:
                step_accepted = True

        self.n_equal_steps += 1
        self.t = t_new
        self.y = y_new
        self.h_abs = h_abs
        self.J = J
        self.LU = LU

        # D^{j+1} y_n = D^j y_n - D^j y_{n-1}; d = D^{k+1} y_n (SciPy's comment)
        _update_differences(D, d, order)

        if self.n_equal_steps < order + 1:
            return True, None

        error_const = self._error_const
        error_m_norm = (
            _scaled_norm(error_const[order - 1], D[order], scale) if order > 1 else math.inf
        )
        error_p_norm = (
            _scaled_norm(error_const[order + 1], D[order + 2], scale)
            if order < MAX_ORDER
            else math.inf
        )
        factors = [
            _order_factor(norm, k)
            for norm, k in ((error_m_norm, order), (error_norm, order + 1),
                            (error_p_norm, order + 2))
        ]  # fmt: skip
        delta_order = factors.index(max(factors)) - 1  # np.argmax: the first maximum
        order += delta_order
        self.order = order

        factor = min(MAX_FACTOR, safety * max(factors))
        self.h_abs *= factor
        self._change_D(order, factor)
        self.n_equal_steps = 0
        self.LU = None
        return True, None

    def _dense_output_impl(self) -> CompiledBdfDenseOutput:
        return CompiledBdfDenseOutput(
            self.t_old, self.t, self.h_abs * self.direction, self.order,
            self.D[: self.order + 1].copy(),
        )  # fmt: skip


def _order_factor(error_norm: float, exponent: int) -> float:
    """``error_norm ** (-1 / exponent)`` as NumPy gives it (``inf`` for a zero norm)."""
    if error_norm == 0.0:
        return math.inf
    return float(np.float64(error_norm) ** (-1.0 / exponent))


class CompiledBdfDenseOutput(DenseOutput):
    """The BDF interpolating polynomial of one step (SciPy's ``BdfDenseOutput``), compiled.

    ``y(t) = D_0 + sum_j D_{j+1} prod_{l<=j} (t - (t_n - l h)) / ((l + 1) h)``.
    """

    def __init__(self, t_old: float, t: float, h: float, order: int, D: Array) -> None:
        self.t_old, self.t = t_old, t  # DenseOutput.__init__'s fields, without its checks
        self.t_min, self.t_max = min(t, t_old), max(t, t_old)
        self.h = h
        self.order = order
        self.D = D

    def rows(self, times: Array) -> Array:
        """The state at each of ``times`` (m,), one row each: (m, n)."""
        times = np.ascontiguousarray(times, dtype=float)
        out = np.empty((times.shape[0], self.D.shape[1]))
        _interpolate_rows(times, self.t, self.h, self.D, out)
        return out

    def _call_impl(self, t: Array) -> Array:
        if np.ndim(t) == 0:
            return self.rows(np.array([t], dtype=float))[0]
        return self.rows(t).T
