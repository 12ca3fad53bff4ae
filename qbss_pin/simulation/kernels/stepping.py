"""The compiled pieces of the engine's stepping: RK4 stages, the Euler controller, checks.

Each reproduces the NumPy expression in its docstring bit for bit (same operations in the same
order), so that the sampled-data loop and the bound checks give the same numbers as the
NumPy code they replace.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]


@njit(cache=True)
def axpy(a: float, x: Array, y: Array) -> Array:  # pragma: no cover - compiled
    """``y + a x``: an RK4 stage state (as NumPy's ``y + a * x``, bitwise)."""
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = y[i] + a * x[i]
    return out


@njit(cache=True)
def rk4_combine(
    y: Array, h: float, k1: Array, k2: Array, k3: Array, k4: Array
) -> Array:  # pragma: no cover - compiled
    """``y + (h / 6) (k1 + 2 k2 + 2 k3 + k4)``, evaluated in NumPy's order (bitwise)."""
    c = h / 6.0
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = y[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return out


@njit(cache=True)
def euler_state(
    y_next: Array, z: Array, period: float, dz: Array
) -> Array:  # pragma: no cover - compiled
    """``[y_next, z + period dz]``: the next loop state of one sample (Euler controller)."""
    n = y_next.shape[0]
    out = np.empty(n + z.shape[0])
    out[:n] = y_next
    for i in range(z.shape[0]):
        out[n + i] = z[i] + period * dz[i]
    return out


@njit(cache=True)
def all_finite(a: Array, b: Array) -> bool:  # pragma: no cover - compiled
    """Whether every entry of ``a`` and ``b`` is finite."""
    for i in range(a.shape[0]):
        if not np.isfinite(a[i]):
            return False
    for i in range(b.shape[0]):
        if not np.isfinite(b[i]):
            return False
    return True


@njit(cache=True)
def state_extremes(Y: Array) -> tuple[float, float, float, float, float]:  # pragma: no cover
    """What :meth:`_Loop.check_state` bounds, in one pass over the state ``Y``.

    Returns:
        ``(sum of Y, object speed [m/s], |omega| [rad/s], max |I| [A], max |z|)``; the sum
        is non-finite when any entry is.
    """
    total = 0.0
    for k in range(Y.shape[0]):
        total += Y[k]
    current = 0.0
    for k in range(6, 12):
        current = max(current, abs(Y[k]))
    controller_state = 0.0
    for k in range(12, Y.shape[0]):
        controller_state = max(controller_state, abs(Y[k]))
    return total, np.hypot(Y[3], Y[4]), abs(Y[5]), current, controller_state
