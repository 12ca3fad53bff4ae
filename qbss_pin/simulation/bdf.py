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
from numba import njit
from numpy.typing import NDArray
from scipy import integrate
from scipy.integrate._ivp.base import DenseOutput
from scipy.linalg import LinAlgWarning
from scipy.linalg.lapack import dgetrf as _getrf
from scipy.linalg.lapack import dgetrs as _getrs

Array = NDArray[np.float64]

#: SciPy's BDF constants (``scipy/integrate/_ivp/bdf.py``).
MAX_ORDER = 5
NEWTON_MAXITER = 4
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0

# outcomes of one Newton iteration (_newton_update)
_CONTINUE, _CONVERGED, _DIVERGING = 0, 1, 2

#: Smallest trailing diagonal block of the Jacobian that is eliminated (see _factor).
_MIN_DIAGONAL_TAIL = 16
# outcomes of _schur_factor besides LAPACK's info (0, or the 1-based zero pivot)
_NOT_FINITE, _SMALL_TAIL_PIVOT = -1, -2
#: A trailing pivot ``1 - c J_ii`` below this (in magnitude) is left to the dense LU.
_TAIL_PIVOT_FLOOR = 1e-8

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


# ---------------------------------------------------------------------- compiled kernels
@njit(cache=True)
def _identity_minus(c: float, J: Array, out: Array) -> bool:  # pragma: no cover - compiled
    """``out = I - c J``; False if an entry is not finite."""
    n = J.shape[0]
    finite = True
    for j in range(n):
        for i in range(n):
            value = (1.0 if i == j else 0.0) - c * J[i, j]
            out[i, j] = value
            if not math.isfinite(value):
                finite = False
    return finite


@njit(cache=True)
def _predict(
    D: Array, order: int, gamma: Array, alpha_order: float, atol: Array, rtol: float,
    y_predict: Array, scale: Array, psi: Array,
) -> None:  # fmt: skip  # pragma: no cover - compiled
    """Predictor ``sum_j D_j``, its error scale, and ``psi = D[1:k+1]^T gamma[1:k+1] / alpha_k``."""
    n = D.shape[1]
    for i in range(n):
        s = D[0, i]
        for j in range(1, order + 1):
            s += D[j, i]
        y_predict[i] = s
        scale[i] = atol[i] + rtol * abs(s)
        p = 0.0
        for j in range(1, order + 1):
            p += D[j, i] * gamma[j]
        psi[i] = p / alpha_order


@njit(cache=True)
def _newton_rhs(f: Array, c: float, psi: Array, d: Array, b: Array) -> int:  # pragma: no cover
    """``b = c f - psi - d``: 2 if finite, 0 if ``f`` is not, 1 if only ``b`` is not."""
    n = f.shape[0]
    for i in range(n):
        if not math.isfinite(f[i]):
            return 0
    finite = 2
    for i in range(n):
        b[i] = c * f[i] - psi[i] - d[i]
        if not math.isfinite(b[i]):
            finite = 1
    return finite


@njit(cache=True)
def _newton_update(
    dy: Array, scale: Array, y: Array, d: Array, dy_norm_old: float, remaining: float,
    tol: float,
) -> tuple[int, float]:  # fmt: skip  # pragma: no cover - compiled
    """One Newton iteration's convergence test and update (SciPy's ``solve_bdf_system``).

    Args:
        dy: The Newton correction.
        scale: Error scale of the step.
        y: Iterate, updated in place (``y += dy``) unless diverging.
        d: Sum of the corrections, updated in place likewise.
        dy_norm_old: RMS norm of the previous correction, negative for the first.
        remaining: ``NEWTON_MAXITER - k``.
        tol: Newton tolerance.

    Returns:
        ``(outcome, dy_norm)``: continue, converged or diverging, and the RMS norm.
    """
    n = dy.shape[0]
    s = 0.0
    for i in range(n):
        r = dy[i] / scale[i]
        s += r * r
    dy_norm = math.sqrt(s) / n**0.5
    has_rate = dy_norm_old >= 0.0
    rate = dy_norm / dy_norm_old if has_rate else 0.0
    if has_rate and (rate >= 1.0 or rate**remaining / (1.0 - rate) * dy_norm > tol):
        return _DIVERGING, dy_norm
    for i in range(n):
        y[i] += dy[i]
        d[i] += dy[i]
    if dy_norm == 0.0 or (has_rate and rate / (1.0 - rate) * dy_norm < tol):
        return _CONVERGED, dy_norm
    return _CONTINUE, dy_norm


@njit(cache=True)
def _error_norm(
    error_const: float, d: Array, y_new: Array, atol: Array, rtol: float, scale: Array
) -> float:  # pragma: no cover - compiled
    """``scale = atol + rtol |y_new|`` (in place) and the RMS norm of ``error_const d / scale``."""
    n = d.shape[0]
    s = 0.0
    for i in range(n):
        scale[i] = atol[i] + rtol * abs(y_new[i])
        r = error_const * d[i] / scale[i]
        s += r * r
    return math.sqrt(s) / n**0.5


@njit(cache=True)
def _scaled_norm(c: float, v: Array, scale: Array) -> float:  # pragma: no cover - compiled
    """RMS norm of ``c v / scale``."""
    n = v.shape[0]
    s = 0.0
    for i in range(n):
        r = c * v[i] / scale[i]
        s += r * r
    return math.sqrt(s) / n**0.5


@njit(cache=True)
def _update_differences(D: Array, d: Array, order: int) -> None:  # pragma: no cover
    """The difference array after an accepted step (SciPy's update, in place)."""
    n = D.shape[1]
    for i in range(n):
        D[order + 2, i] = d[i] - D[order + 1, i]
        D[order + 1, i] = d[i]
    for j in range(order, -1, -1):
        for i in range(n):
            D[j, i] += D[j + 1, i]


@njit(cache=True)
def _compute_R(order: int, factor: float) -> Array:  # pragma: no cover - compiled
    """SciPy's ``compute_R``: the matrix that changes the differences array."""
    M = np.zeros((order + 1, order + 1))
    M[0, :] = 1.0
    for i in range(1, order + 1):
        for j in range(1, order + 1):
            M[i, j] = (i - 1 - factor * j) / i
    for i in range(1, order + 1):
        for j in range(order + 1):
            M[i, j] *= M[i - 1, j]
    return M


@njit(cache=True)
def _change_differences(D: Array, order: int, factor: float) -> None:  # pragma: no cover
    """SciPy's ``change_D``: ``D[:k+1] = (R U)^T D[:k+1]`` for a step-size change."""
    R = _compute_R(order, factor)
    U = _compute_R(order, 1.0)
    RU = R @ U
    n = D.shape[1]
    rows = np.empty(order + 1)
    for i in range(n):
        for a in range(order + 1):
            s = 0.0
            for b in range(order + 1):
                s += RU[b, a] * D[b, i]
            rows[a] = s
        for a in range(order + 1):
            D[a, i] = rows[a]


@njit(cache=True)
def _interpolate_rows(
    times: Array, t: float, h: float, D: Array, out: Array
) -> None:  # pragma: no cover - compiled
    """``out[k] = D_0 + sum_j D_{j+1} prod_{l<=j} (t_k - (t - l h)) / ((l + 1) h)``.

    The order is ``D.shape[0] - 1``; the shifts and denominators are SciPy's
    ``t - h * arange(order)`` and ``h * (1 + arange(order))``.
    """
    order = D.shape[0] - 1
    n = D.shape[1]
    p = np.empty(order)
    for k in range(times.shape[0]):
        prod = 1.0
        for j in range(order):
            prod *= (times[k] - (t - h * j)) / (h * (1 + j))
            p[j] = prod
        for i in range(n):
            s = 0.0
            for j in range(order):
                s += D[j + 1, i] * p[j]
            out[k, i] = s + D[0, i]


@njit(cache=True)
def _diagonal_tail_start(J: Array) -> int:  # pragma: no cover - compiled
    """The smallest ``k`` with ``J[k:, k:]`` diagonal (a non-finite entry counts as nonzero)."""
    n = J.shape[0]
    k = 0
    for i in range(n):
        for j in range(n):
            if i != j and J[i, j] != 0.0 and min(i, j) + 1 > k:
                k = min(i, j) + 1
    return k


@njit(cache=True)
def _schur_factor(
    c: float, J: Array, k: int, S: Array, piv: Array, a22: Array, W: Array, A12: Array
) -> int:  # pragma: no cover - compiled
    """Block elimination of ``A = I - c J`` whose trailing block ``A22 = diag(a22)``.

    Writes ``a22``, ``A12 = -c J[:k, k:]``, ``W = A22^-1 A21`` and the LU factors (partial
    pivoting, LAPACK's convention: unit lower triangle below the diagonal, 0-based row
    swaps in ``piv``) of the Schur complement ``S = A11 - A12 W``.

    Returns:
        0; or the 1-based index of an exactly zero pivot of ``S``; or ``_NOT_FINITE`` when
        an entry of ``J`` is not finite; or ``_SMALL_TAIL_PIVOT`` when some
        ``|a22_i| < _TAIL_PIVOT_FLOOR`` (the caller then factorises ``A`` densely).
    """
    n = J.shape[0]
    m = n - k
    check = 0.0  # x - x is 0 for finite x, NaN otherwise
    for i in range(m):
        v = 1.0 - c * J[k + i, k + i]
        check += v - v
        if abs(v) < _TAIL_PIVOT_FLOOR:
            return _SMALL_TAIL_PIVOT
        a22[i] = v
    for i in range(m):
        for j in range(k):
            v = -c * J[k + i, j]
            check += v - v
            W[i, j] = v / a22[i]
    for i in range(k):
        for j in range(m):
            v = -c * J[i, k + j]
            check += v - v
            A12[i, j] = v
    for i in range(k):
        for j in range(k):
            v = (1.0 if i == j else 0.0) - c * J[i, j]
            check += v - v
            S[i, j] = v
    if check != 0.0:
        return _NOT_FINITE
    for i in range(k):  # S -= A12 W
        for l in range(m):
            a = A12[i, l]
            if a != 0.0:
                for j in range(k):
                    S[i, j] -= a * W[l, j]
    info = 0
    for col in range(k):  # LU with partial pivoting (getrf's algorithm, unblocked)
        p = col
        big = abs(S[col, col])
        for r in range(col + 1, k):
            if abs(S[r, col]) > big:
                big, p = abs(S[r, col]), r
        piv[col] = p
        if p != col:
            for j in range(k):
                S[col, j], S[p, j] = S[p, j], S[col, j]
        pivot = S[col, col]
        if pivot == 0.0:
            if info == 0:
                info = col + 1
            continue
        for r in range(col + 1, k):
            S[r, col] /= pivot
            f = S[r, col]
            if f != 0.0:
                for j in range(col + 1, k):
                    S[r, j] -= f * S[col, j]
    return info


@njit(cache=True)
def _schur_solve(
    S: Array, piv: Array, a22: Array, W: Array, A12: Array, b: Array, x: Array
) -> None:  # pragma: no cover - compiled
    """``x = A^-1 b`` from :func:`_schur_factor`'s factors (``b`` is overwritten).

    ``x2 = A22^-1 b2 - W x1`` with ``S x1 = b1 - A12 A22^-1 b2``.
    """
    k = S.shape[0]
    m = a22.shape[0]
    for i in range(m):
        x[k + i] = b[k + i] / a22[i]
    for i in range(k):
        s = b[i]
        for j in range(m):
            s -= A12[i, j] * x[k + j]
        b[i] = s
    for i in range(k):  # row swaps, then the unit lower and the upper triangle
        p = piv[i]
        if p != i:
            b[i], b[p] = b[p], b[i]
    for i in range(k):
        s = b[i]
        for j in range(i):
            s -= S[i, j] * b[j]
        b[i] = s
    for i in range(k - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, k):
            s -= S[i, j] * b[j]
        b[i] = s / S[i, i]
    for i in range(k):
        x[i] = b[i]
    for i in range(m):
        s = x[k + i]
        for j in range(k):
            s -= W[i, j] * x[j]
        x[k + i] = s
