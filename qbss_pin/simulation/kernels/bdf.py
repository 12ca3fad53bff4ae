"""The compiled step arithmetic of :class:`~qbss_pin.simulation.bdf.CompiledBDF`.

SciPy's BDF formulas (``scipy/integrate/_ivp/bdf.py``), each step's predictor, Newton
bookkeeping, error norms, difference-array updates and dense output in one call each, and the
block elimination of the Newton matrix ``I - c J`` when its trailing block is diagonal. These
kernels keep no workspace: they work on the solver's arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

# outcomes of one Newton iteration (_newton_update)
_CONTINUE, _CONVERGED, _DIVERGING = 0, 1, 2
# outcomes of _schur_factor besides LAPACK's info (0, or the 1-based zero pivot)
_NOT_FINITE, _SMALL_TAIL_PIVOT = -1, -2
#: A trailing pivot ``1 - c J_ii`` below this (in magnitude) is left to the dense LU.
_TAIL_PIVOT_FLOOR = 1e-8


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
