"""qbss_pin.approximation.qcalculus against exact rational arithmetic and classical identities.

The float functions receive a float ``q``; the exact references use
``Fraction(float(q))``, the exact rational value of that double, so a difference measures
the algorithm and not the rounding of the input (``Fraction(0.9)`` and ``Fraction(9, 10)``
differ by 2e-17 relative).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from qbss_pin.approximation.qcalculus import q_binomial, q_factorial, q_integer, q_pochhammer
from qbss_pin.errors import ParameterError

# Rational q values; 1 - 1e-6 checks that [k]_q does not cancel as q -> 1 (the naive
# (1 - q**k) / (1 - q) is wrong there in the 11th digit).
Q_VALUES = [0.9, 0.3, 0.5, 1.0, 1.0 - 1e-6, 0.01]


def exact_q_integer(k: int, q: Fraction) -> Fraction:
    """[k]_q = 1 + q + ... + q^(k-1), exactly (integer arithmetic on q = a / b)."""
    a, b = q.numerator, q.denominator
    if a == b:
        return Fraction(k)
    # (1 - q^k) / (1 - q) = (b^k - a^k) / (b^(k-1) (b - a))
    return Fraction(b**k - a**k, b ** max(k - 1, 0) * (b - a))


def exact_q_factorials(n_max: int, q: Fraction) -> list[Fraction]:
    """[0]_q!, [1]_q!, ..., [n_max]_q!, exactly (definition (3))."""
    out = [Fraction(1)]
    for j in range(1, n_max + 1):
        out.append(out[-1] * exact_q_integer(j, q))
    return out


def exact_q_binomial(n: int, k: int, q: Fraction) -> Fraction:
    """[n k]_q = prod_{j=1}^{k} [n-k+j]_q / [j]_q, exactly (equal to (2))."""
    num = math.prod((exact_q_integer(n - k + j, q) for j in range(1, k + 1)), start=Fraction(1))
    den = math.prod((exact_q_integer(j, q) for j in range(1, k + 1)), start=Fraction(1))
    return num / den


def rel_err(x: float, exact: Fraction) -> float:
    """Relative error |x - exact| / |exact| computed exactly, then rounded."""
    return float(abs(Fraction(x) - exact) / abs(exact))


@pytest.mark.parametrize("q", Q_VALUES)
def test_q_integer_matches_exact_fraction(q: float) -> None:
    """[k]_q agrees with the exact sum 1 + q + ... + q^(k-1) to a few ulps, k = 0..80."""
    qf = Fraction(q)
    assert q_integer(0, q) == 0.0
    for k in range(1, 81):
        assert rel_err(q_integer(k, q), exact_q_integer(k, qf)) < 1e-15, k


@pytest.mark.parametrize("q", Q_VALUES)
def test_q_factorial_matches_exact_fraction(q: float) -> None:
    """[k]_q! agrees with the exact product, k = 0..40 (error grows at most like k ulps)."""
    fac = exact_q_factorials(40, Fraction(q))
    assert q_factorial(0, q) == 1.0
    for k in range(1, 41):
        assert rel_err(q_factorial(k, q), fac[k]) < 1e-14, k


@pytest.mark.parametrize("q", Q_VALUES)
def test_q_binomial_matches_exact_fraction(q: float) -> None:
    """[n k]_q agrees with the exact factorial quotient (2) for all 0 <= k <= n <= 30."""
    fac = exact_q_factorials(30, Fraction(q))
    for n in range(31):
        for k in range(n + 1):
            exact = fac[n] / (fac[n - k] * fac[k])
            assert rel_err(q_binomial(n, k, q), exact) < 1e-14, (n, k)


def test_q_equal_one_is_classical() -> None:
    """At q = 1: [k]_1 = k, [k]_1! = k!, [n k]_1 = comb(n, k), all exactly."""
    for k in range(60):
        assert q_integer(k, 1.0) == float(k)
        assert q_factorial(k, 1) == float(math.factorial(k))
    for n in range(120):
        for k in range(n + 1):
            assert q_binomial(n, k, 1.0) == float(math.comb(n, k))


@pytest.mark.parametrize("q", [0.9, 0.3, 0.99, 1.0])
def test_q_pascal_identities(q: float) -> None:
    """[n k] = [n-1 k-1] + q^k [n-1 k] = q^(n-k) [n-1 k-1] + [n-1 k], for 1 <= k < n <= 60."""
    for n in range(2, 61):
        for k in range(1, n):
            lhs = q_binomial(n, k, q)
            first = q_binomial(n - 1, k - 1, q) + q**k * q_binomial(n - 1, k, q)
            second = q ** (n - k) * q_binomial(n - 1, k - 1, q) + q_binomial(n - 1, k, q)
            assert lhs == pytest.approx(first, rel=1e-13), (n, k)
            assert lhs == pytest.approx(second, rel=1e-13), (n, k)


@pytest.mark.parametrize("q", [0.9, 0.5, 1.0])
def test_q_binomial_symmetry(q: float) -> None:
    """[n k]_q = [n n-k]_q exactly, and [n 0] = [n n] = 1."""
    for n in range(80):
        assert q_binomial(n, 0, q) == 1.0
        assert q_binomial(n, n, q) == 1.0
        for k in range(n + 1):
            assert q_binomial(n, k, q) == q_binomial(n, n - k, q)


def test_q_binomial_no_overflow_at_n_200() -> None:
    """[200 k]_q is finite and accurate for all k (the factorial quotient would overflow)."""
    for k in range(201):
        assert q_binomial(200, k, 1.0) == float(math.comb(200, k))
    q = 1.0 - 2.0**-10  # dyadic, so the exact reference stays cheap
    qf = Fraction(q)
    for k in (1, 50, 100, 199):
        value = q_binomial(200, k, q)
        assert math.isfinite(value)
        assert rel_err(value, exact_q_binomial(200, k, qf)) < 1e-13, k
    assert math.isfinite(q_factorial(200, 0.9))
    # Beyond float64 the documented result is inf, not an exception.
    assert q_factorial(171, 1.0) == math.inf
    assert q_binomial(1100, 550, 1.0) == math.inf


@pytest.mark.parametrize("q", [0.9, 0.3, 1.0])
def test_q_pochhammer_matches_exact_product(q: float) -> None:
    """(1 - t)_q^m equals the exact product prod_{s<m} (1 - q^s t), vectorised over t."""
    qf = Fraction(q)
    t = np.array([0.0, 0.1, 0.5, 0.75, 0.999, 1.0, -0.5, 1.5])
    for m in (0, 1, 5, 30):
        got = q_pochhammer(t, q, m)
        assert isinstance(got, np.ndarray)
        assert got.shape == t.shape
        for ti, gi in zip(t, got, strict=True):
            exact = math.prod((1 - qf**s * Fraction(ti) for s in range(m)), start=Fraction(1))
            assert abs(Fraction(gi) - exact) <= 1e-14 * abs(exact), (m, ti)
    scalar = q_pochhammer(0.25, q, 4)
    assert isinstance(scalar, float)
    assert q_pochhammer(np.full((2, 3), 0.25), q, 4).shape == (2, 3)
    assert np.all(q_pochhammer(np.full((2, 3), 0.25), q, 4) == scalar)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: q_integer(-1, 0.5), "k"),
        (lambda: q_integer(2.5, 0.5), "k"),
        (lambda: q_integer(2.0, 0.5), "k"),
        (lambda: q_integer(True, 0.5), "k"),
        (lambda: q_integer(3, 0.0), "q"),
        (lambda: q_integer(3, -0.5), "q"),
        (lambda: q_integer(3, 1.2), "q"),
        (lambda: q_integer(3, math.nan), "q"),
        (lambda: q_integer(3, math.inf), "q"),
        (lambda: q_integer(3, True), "q"),
        (lambda: q_integer(3, "0.5"), "q"),
        (lambda: q_factorial(-2, 0.5), "k"),
        (lambda: q_factorial(3, 1.5), "q"),
        (lambda: q_binomial(-1, 0, 0.5), "n"),
        (lambda: q_binomial(3.0, 1, 0.5), "n"),
        (lambda: q_binomial(3, -1, 0.5), "k"),
        (lambda: q_binomial(3, 4, 0.5), "k"),
        (lambda: q_binomial(3, 1, 0.0), "q"),
        (lambda: q_pochhammer(0.5, 0.5, -1), "m"),
        (lambda: q_pochhammer(0.5, 0.5, 1.5), "m"),
        (lambda: q_pochhammer(0.5, 2.0, 3), "q"),
    ],
)
def test_bad_arguments_raise_parameter_error_naming_them(call, name: str) -> None:
    """Each invalid argument raises ParameterError (a ValueError) whose message names it."""
    with pytest.raises(ParameterError, match=rf"^{name} = .+: {name} must") as info:
        call()
    assert isinstance(info.value, ValueError)


def test_out_of_range_message_gives_value_and_range() -> None:
    """The message has the documented form 'q = 1.5 is out of range: q must be in (0, 1]'."""
    with pytest.raises(ParameterError) as info:
        q_integer(2, 1.5)
    assert str(info.value) == "q = 1.5 is out of range: q must be in (0, 1]"
    with pytest.raises(ParameterError) as info:
        q_binomial(3, 5, 0.5)
    assert str(info.value) == "k = 5 is out of range: k must be in [0, n] = [0, 3]"


def test_numpy_integer_and_real_types_are_accepted() -> None:
    """NumPy integers for k, n and NumPy floats / Fractions for q are valid inputs."""
    assert q_integer(np.int64(3), np.float64(0.5)) == pytest.approx(1.75, rel=1e-15)
    assert q_binomial(np.int32(4), np.int64(2), Fraction(1, 2)) == pytest.approx(35 / 16, rel=1e-15)
