"""q-calculus primitives of the q-Bernstein-Schurer-Stancu (q-BSS) operator.

Definitions used by the paper, for a real ``q`` in ``(0, 1]`` and integers ``k, n >= 0``:

* q-integer (4): ``[k]_q = (1 - q^k) / (1 - q) = 1 + q + ... + q^(k-1)`` for ``q != 1``,
  and ``[k]_1 = k``.
* q-factorial (3): ``[k]_q! = [k]_q [k-1]_q ... [1]_q``, ``[0]_q! = 1``.
* q-binomial (2): ``[n k]_q = [n]_q! / ([n-k]_q! [k]_q!)`` for ``0 <= k <= n``.
* q-Pochhammer: ``(1 - t)_q^m = prod_{s=0}^{m-1} (1 - q^s t)`` (empty product 1).

All quantities are dimensionless. At ``q = 1`` they reduce to ``k``, ``k!``,
``math.comb(n, k)`` and ``(1 - t)^m``.

Numerics: ``1 - q^k`` is never formed by subtraction (it cancels catastrophically as
``q -> 1``); it is evaluated as ``-expm1(k log q)``, accurate to a few ulps for every
``q`` in ``(0, 1)``.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import ParameterError

__all__ = ["q_binomial", "q_factorial", "q_integer", "q_pochhammer"]

#: Largest k with k! finite in float64 (171! > 1.8e308).
_MAX_FACTORIAL_ARG = 170


def _require_int(value: object, name: str, minimum: int) -> int:
    """Return ``value`` as an ``int`` if it is an integer ``>= minimum``.

    Booleans are rejected although Python treats them as integers; so are floats with an
    integral value (``3.0``), to keep the type contract strict.

    Raises:
        ParameterError: ``value`` is not an integer or is below ``minimum``.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Integral):
        raise ParameterError(
            f"{name} = {value!r} is not an integer: {name} must be an integer >= {minimum}"
        )
    if value < minimum:
        raise ParameterError(
            f"{name} = {value!r} is out of range: {name} must be an integer >= {minimum}"
        )
    return int(value)


def _require_finite_real(value: object, name: str, valid: str) -> float:
    """Return ``value`` as a ``float`` if it is a finite real number (not a bool).

    Args:
        value: The value to check.
        name: Parameter name used in the message.
        valid: Description of the valid range used in the message, e.g. ``"in (0, 1]"``.

    Raises:
        ParameterError: ``value`` is not a real number, or is NaN or infinite.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Real):
        raise ParameterError(
            f"{name} = {value!r} is not a real number: {name} must be a real number {valid}"
        )
    x = float(value)
    if not math.isfinite(x):
        raise ParameterError(f"{name} = {x!r} is out of range: {name} must be finite and {valid}")
    return x


def _require_q(value: object, name: str = "q") -> float:
    """Return ``value`` as a ``float`` if it is a real number in ``(0, 1]``.

    Raises:
        ParameterError: ``value`` is not a real number in ``(0, 1]`` (NaN and inf included).
    """
    q = _require_finite_real(value, name, "in (0, 1]")
    if not 0.0 < q <= 1.0:
        raise ParameterError(f"{name} = {q!r} is out of range: {name} must be in (0, 1]")
    return q


def _q_int(k: int, q: float) -> float:
    """[k]_q of (4) for validated arguments, without cancellation near q = 1.

    ``[k]_q = (1 - q^k) / (1 - q) = expm1(k log q) / expm1(log q)``: both factors are
    evaluated to a few ulps by ``expm1`` (the direct ``1 - q**k`` loses
    ``log10(1 / (1 - q^k))`` digits), so the ratio is accurate to a few ulps for all
    ``q`` in ``(0, 1)``; the sum ``1 + q + ... + q^(k-1)`` is also accurate but costs O(k).
    """
    if q == 1.0:
        return float(k)
    log_q = math.log(q)
    return math.expm1(k * log_q) / math.expm1(log_q)


def q_integer(k: int, q: float) -> float:
    """q-integer [k]_q of eq. (4).

    ``[k]_q = (1 - q^k) / (1 - q) = 1 + q + ... + q^(k-1)`` for ``q != 1`` and ``k`` for
    ``q = 1``. Computed as ``expm1(k log q) / expm1(log q)``, which does not cancel as
    ``q -> 1`` (relative error a few ulps).

    Args:
        k: Integer ``>= 0``.
        q: Real number in ``(0, 1]`` (dimensionless).

    Returns:
        ``[k]_q`` (dimensionless), in ``[min(k, 1), k]``.

    Raises:
        ParameterError: ``k`` is not an integer ``>= 0`` or ``q`` is not in ``(0, 1]``.
    """
    k = _require_int(k, "k", 0)
    q = _require_q(q)
    return _q_int(k, q)


def q_factorial(k: int, q: float) -> float:
    """q-factorial [k]_q! of eq. (3).

    ``[k]_q! = [k]_q [k-1]_q ... [1]_q`` with ``[0]_q! = 1``. At ``q = 1`` the exact integer
    ``k!`` is rounded once to float64. The product of positive factors has relative error
    at most about ``4 k`` ulps.

    Args:
        k: Integer ``>= 0``.
        q: Real number in ``(0, 1]`` (dimensionless).

    Returns:
        ``[k]_q!`` (dimensionless); ``inf`` when it exceeds the float64 range (``k > 170``
        at ``q = 1``).

    Raises:
        ParameterError: ``k`` is not an integer ``>= 0`` or ``q`` is not in ``(0, 1]``.
    """
    k = _require_int(k, "k", 0)
    q = _require_q(q)
    if q == 1.0:
        return float(math.factorial(k)) if k <= _MAX_FACTORIAL_ARG else math.inf
    result = 1.0
    for j in range(2, k + 1):
        result *= _q_int(j, q)  # float overflow gives inf, never an exception
    return result


def q_binomial(n: int, k: int, q: float) -> float:
    """Gaussian (q-)binomial coefficient [n k]_q of eq. (2).

    ``[n k]_q = [n]_q! / ([n-k]_q! [k]_q!)``; ``[n k]_1 = math.comb(n, k)``.

    Algorithm: with ``k <- min(k, n - k)`` (symmetry ``[n k] = [n n-k]``),
    ``[n k]_q = prod_{j=1}^{k} [n-k+j]_q / [j]_q
    = prod_{j=1}^{k} expm1((n-k+j) log q) / expm1(j log q)``.
    Chosen over the alternatives because

    * every ratio is accurate to a few ulps (expm1, no subtraction) and the product of
      ``k`` positive factors keeps the relative error below about ``3 k`` ulps;
    * the partial product after ``i`` factors equals ``[n-k+i i]_q <= [n k]_q``, so nothing
      overflows unless the result itself does (the factorial quotient overflows at
      ``n = 171`` for ``q = 1``);
    * log space (``exp(sum log)``) would turn an absolute error of about
      ``|log [n k]_q| eps`` into a relative one (1e-14 at n = 200), and the q-Pascal
      recursion, also accurate, costs O(n k) instead of O(k).

    At ``q = 1`` the exact integer ``math.comb(n, k)`` is rounded once.

    Args:
        n: Integer ``>= 0``.
        k: Integer with ``0 <= k <= n``.
        q: Real number in ``(0, 1]`` (dimensionless).

    Returns:
        ``[n k]_q`` (dimensionless), ``>= 1``; ``inf`` beyond the float64 range
        (``n > 1029`` at ``q = 1``).

    Raises:
        ParameterError: ``n`` or ``k`` is not an integer ``>= 0``, ``k > n``, or ``q`` is not
            in ``(0, 1]``.
    """
    n = _require_int(n, "n", 0)
    k = _require_int(k, "k", 0)
    if k > n:
        raise ParameterError(f"k = {k} is out of range: k must be in [0, n] = [0, {n}]")
    q = _require_q(q)
    k = min(k, n - k)
    if q == 1.0:
        try:
            return float(math.comb(n, k))
        except OverflowError:
            return math.inf
    log_q = math.log(q)
    result = 1.0
    for j in range(1, k + 1):
        result *= math.expm1((n - k + j) * log_q) / math.expm1(j * log_q)
    return result


def q_pochhammer(t: ArrayLike, q: float, m: int) -> float | NDArray[np.float64]:
    """q-Pochhammer symbol ``(1 - t)_q^m = prod_{s=0}^{m-1} (1 - q^s t)``.

    This is the second factor of the q-BSS basis (7). Each factor is evaluated as
    ``(1 - q^s) + q^s (1 - t)``: for ``t`` in ``[0, 1]`` both terms are non-negative, so
    there is no cancellation even where ``q^s t`` is close to 1 (``1 - q^s`` comes from
    ``expm1`` and ``1 - t`` is exact for ``t`` in ``[1/2, 1]``).

    Args:
        t: Real argument(s), any shape (dimensionless); documented domain ``[0, 1]``, but
            any real value is accepted (the result is a polynomial in ``t``).
        q: Real number in ``(0, 1]`` (dimensionless).
        m: Number of factors, integer ``>= 0``.

    Returns:
        A float for scalar ``t``, else a float64 array of the shape of ``t``.

    Raises:
        ParameterError: ``q`` is not in ``(0, 1]`` or ``m`` is not an integer ``>= 0``.
    """
    q = _require_q(q)
    m = _require_int(m, "m", 0)
    t_arr = np.asarray(t, dtype=np.float64)
    s = np.arange(m, dtype=np.float64)
    q_pow = np.power(q, s)
    one_minus_q_pow = -np.expm1(s * math.log(q))
    factors = one_minus_q_pow + q_pow * (1.0 - t_arr)[..., None]
    result = np.prod(factors, axis=-1)
    if t_arr.ndim == 0:
        return float(result)
    return result
