"""The approximation layer's compiled kernels: the q-BSS basis at one time, the stacked regressor.

Everything of this layer that Numba compiles lives here. They keep no workspace: the caller
passes the tables (q-binomial coefficients, powers) and the output arrays. An approximator
written by a user never touches them: the regressor calls its ``values`` and
``derivatives``.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]
FloatArray = NDArray[np.float64]


@njit(cache=True)
def basis_at(
    t: float,
    q_pow: FloatArray,
    one_minus_q_pow: FloatArray,
    coefficients: FloatArray,
    values: FloatArray,
    derivs: FloatArray,
) -> None:  # pragma: no cover - compiled
    """The basis (7) and its derivatives at one ``t``, written into ``values``, ``derivs``.

    ``xi_k = [m k]_q t^k P_{m-k}`` with ``P_{j+1} = P_j ((1 - q^j) + q^j (1 - t))`` and
    ``P'_{j+1} = P'_j ((1 - q^j) + q^j (1 - t)) - q^j P_j``, ``P_0 = 1``, ``P'_0 = 0``;
    ``d xi_k / dt = [m k]_q (k t^(k-1) P_{m-k} + t^k P'_{m-k})``.
    """
    m = values.shape[0] - 1
    u = 1.0 - t
    prefix = np.empty(m + 1)
    d_prefix = np.empty(m + 1)
    prefix[0] = 1.0
    d_prefix[0] = 0.0
    for j in range(m):
        factor = one_minus_q_pow[j] + q_pow[j] * u
        prefix[j + 1] = prefix[j] * factor
        d_prefix[j + 1] = d_prefix[j] * factor - q_pow[j] * prefix[j]
    power = 1.0  # t^k
    lower = 1.0  # t^(k-1), 1 at k = 0
    for k in range(m + 1):
        values[k] = coefficients[k] * power * prefix[m - k]
        derivs[k] = (k * lower * prefix[m - k] + d_prefix[m - k] * power) * coefficients[k]
        if k > 0:
            lower *= t
        power *= t


@njit(cache=True)
def stack_three(
    xi: Array, dxi: Array, s_dot: float, Z: Array, Z_dot: Array
) -> None:  # pragma: no cover - compiled
    """``Z = [xi; xi; xi]`` and ``Z_dot = [dxi; dxi; dxi] s_dot`` (one input on every axis)."""
    n = xi.shape[0]
    for axis in range(3):
        for k in range(n):
            Z[axis * n + k] = xi[k]
            Z_dot[axis * n + k] = dxi[k] * s_dot
