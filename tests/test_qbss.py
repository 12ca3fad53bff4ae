"""Tests of qbss_pin.approximation.qbss: the q-BSS basis (7) and operator (1), (5), (6).

Each test compares against something independent of the implementation: exact rational
arithmetic (``fractions.Fraction``), the classical Bernstein-Schurer-Stancu operator
written here with ``math.comb``, known moments, finite differences, or closed forms.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from fractions import Fraction
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qbss_pin.approximation.qbss import QBSSBasis, QBSSParameters
from qbss_pin.errors import ParameterError

# ---------------------------------------------------------------------------------------
# Exact references
# ---------------------------------------------------------------------------------------


@cache
def exact_q_binomial_row(m: int, q: Fraction) -> tuple[Fraction, ...]:
    """[m 0]_q, ..., [m m]_q exactly, by the q-Pascal rule [n k] = [n-1 k-1] + q^k [n-1 k]."""
    q_pow = exact_powers(q, m)
    row = [Fraction(1)]
    for n in range(1, m + 1):
        row = [Fraction(1)] + [row[k - 1] + q_pow[k] * row[k] for k in range(1, n)] + [1]
    return tuple(Fraction(c) for c in row)


@cache
def exact_powers(x: Fraction, n: int) -> tuple[Fraction, ...]:
    """x^0, x^1, ..., x^n exactly."""
    out = [Fraction(1)]
    for _ in range(n):
        out.append(out[-1] * x)
    return tuple(out)


def exact_q_integer(k: int, q: Fraction) -> Fraction:
    """[k]_q = 1 + q + ... + q^(k-1), exactly."""
    return sum((q**i for i in range(k)), Fraction(0))


def exact_basis(
    m: int, q: Fraction, t: Fraction
) -> tuple[list[Fraction], list[Fraction], list[Fraction]]:
    """Exact xi_k(t), xi_k'(t) of (7) and the derivative scale, k = 0..m.

    Prefix products P_j = prod_{s<j} (1 - q^s t) and their derivatives by the product rule
    in exact arithmetic. The scale c_k (k t^(k-1) |P_{m-k}| + |t^k P'_{m-k}|) bounds the
    size of the two terms whose sum is the derivative, i.e. what rounding can be measured
    against where the derivative itself crosses zero.
    """
    coeff = exact_q_binomial_row(m, q)
    q_pow = exact_powers(q, m)
    t_pow = exact_powers(t, m)
    prefix = [Fraction(1)]
    d_prefix = [Fraction(0)]
    for j in range(m):
        factor = 1 - q_pow[j] * t
        d_prefix.append(d_prefix[j] * factor - q_pow[j] * prefix[j])
        prefix.append(prefix[j] * factor)
    values, derivs, scales = [], [], []
    for k in range(m + 1):
        n = m - k
        a = k * t_pow[k - 1] * prefix[n] if k > 0 else Fraction(0)
        b = t_pow[k] * d_prefix[n]
        values.append(coeff[k] * t_pow[k] * prefix[n])
        derivs.append(coeff[k] * (a + b))
        scales.append(coeff[k] * (abs(a) + abs(b)))
    return values, derivs, scales


def poly_mul(a: list[Fraction], b: list[Fraction]) -> list[Fraction]:
    """Product of two polynomials given by ascending coefficient lists."""
    out = [Fraction(0)] * (len(a) + len(b) - 1)
    for i, ai in enumerate(a):
        for j, bj in enumerate(b):
            out[i + j] += ai * bj
    return out


def poly_eval(c: list[Fraction], t: Fraction) -> Fraction:
    """Evaluate an ascending coefficient list at t (Horner)."""
    acc = Fraction(0)
    for ci in reversed(c):
        acc = acc * t + ci
    return acc


def classical_bss(f, t: float, N: int, p: int, alpha: float, beta: float) -> float:
    """Classical Bernstein-Schurer-Stancu operator, the q = 1 case of (1)."""
    m = N + p
    return sum(
        f((k + alpha) / (N + beta)) * math.comb(m, k) * t**k * (1.0 - t) ** (m - k)
        for k in range(m + 1)
    )


# ---------------------------------------------------------------------------------------
# Partition of unity, moments, classical limit
# ---------------------------------------------------------------------------------------

GRID = np.linspace(0.0, 1.0, 2001)
SHAPES = [(1, 0), (10, 0), (10, 5), (60, 0), (30, 30)]
PARAMS = [
    (10, 0, 0.0, 0.0, 0.9),
    (5, 3, 0.5, 2.0, 0.7),
    (20, 4, 1.0, 1.0, 1.0),
    (1, 0, 0.0, 0.0, 0.3),
    (40, 20, 0.25, 3.0, 0.99),
    (60, 0, 0.0, 5.0, 0.5),
]


@pytest.mark.parametrize("q", [0.3, 0.7, 0.9, 1.0])
@pytest.mark.parametrize(("N", "p"), SHAPES)
def test_partition_of_unity_on_fine_grid(q: float, N: int, p: int) -> None:
    """sum_k xi_k(t) = 1 (q-binomial theorem) and xi_k(t) >= 0 on a 2001-point grid."""
    values = QBSSBasis(N=N, p=p, q=q).values(GRID)
    assert values.shape == (GRID.size, N + p + 1)
    assert np.all(values >= 0.0)
    np.testing.assert_allclose(values.sum(axis=-1), 1.0, rtol=0, atol=1e-13)


@pytest.mark.parametrize(("N", "p", "alpha", "beta", "q"), PARAMS)
def test_first_moments(N: int, p: int, alpha: float, beta: float, q: float) -> None:
    """S(1) = 1 and S(e_1)(t) = ([m]_q t + alpha) / ([N]_q + beta), [k]_q summed exactly."""
    basis = QBSSBasis(N=N, p=p, alpha=alpha, beta=beta, q=q)
    qf = Fraction(q)
    m_q = float(exact_q_integer(N + p, qf))
    n_q = float(exact_q_integer(N, qf))
    np.testing.assert_allclose(basis.apply(lambda x: np.ones_like(x), GRID), 1.0, atol=1e-13)
    np.testing.assert_allclose(basis.apply(lambda x: 1.0, GRID), 1.0, atol=1e-13)
    expected = (m_q * GRID + alpha) / (n_q + beta)
    np.testing.assert_allclose(basis.apply(lambda x: x, GRID), expected, rtol=0, atol=1e-13)


@pytest.mark.parametrize("q", [0.5, 0.9, 0.99, 1.0])
@pytest.mark.parametrize("N", [1, 7, 40])
def test_second_moment_of_q_bernstein(q: float, N: int) -> None:
    """For p = alpha = beta = 0: S(e_2)(t) = t^2 + t (1 - t) / [N]_q (q-Bernstein operator)."""
    basis = QBSSBasis(N=N, q=q)
    expected = GRID**2 + GRID * (1.0 - GRID) / float(exact_q_integer(N, Fraction(q)))
    np.testing.assert_allclose(basis.apply(np.square, GRID), expected, rtol=0, atol=1e-13)


@pytest.mark.parametrize(
    ("N", "p", "alpha", "beta"), [(1, 0, 0.0, 0.0), (7, 2, 0.5, 1.5), (25, 5, 0.0, 3.0)]
)
def test_q_equal_one_is_classical_bss(N: int, p: int, alpha: float, beta: float) -> None:
    """At q = 1 basis and operator equal the classical ones written with math.comb."""
    basis = QBSSBasis(N=N, p=p, alpha=alpha, beta=beta, q=1.0)
    m = N + p
    t = np.linspace(0.0, 1.0, 41)
    expected_values = np.array(
        [[math.comb(m, k) * ti**k * (1.0 - ti) ** (m - k) for k in range(m + 1)] for ti in t]
    )
    np.testing.assert_allclose(basis.values(t), expected_values, rtol=1e-13, atol=1e-300)

    def f(x):
        return np.sin(3.0 * x) + x**2

    expected = np.array([classical_bss(f, ti, N, p, alpha, beta) for ti in t])
    np.testing.assert_allclose(basis.apply(f, t), expected, rtol=0, atol=1e-13)
    np.testing.assert_allclose(basis.nodes, (np.arange(m + 1) + alpha) / (N + beta), rtol=1e-15)
    assert basis.coefficients.tolist() == [float(math.comb(m, k)) for k in range(m + 1)]


# ---------------------------------------------------------------------------------------
# Derivatives
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("N", "p", "q"), [(10, 0, 0.9), (5, 3, 0.3), (12, 8, 1.0), (3, 0, 0.7), (1, 0, 0.5)]
)
def test_derivatives_match_finite_differences(N: int, p: int, q: float) -> None:
    """Interior: central differences (h = 1e-6); ends: second-order one-sided (h = 1e-5)."""
    basis = QBSSBasis(N=N, p=p, q=q)
    t = np.linspace(0.02, 0.98, 49)
    h = 1e-6
    central = (basis.values(t + h) - basis.values(t - h)) / (2 * h)
    derivs = basis.derivatives(t)
    scale = np.abs(derivs).max()
    np.testing.assert_allclose(derivs, central, rtol=0, atol=1e-7 * scale)

    h = 1e-5
    v = basis.values
    forward = (-3 * v(0.0) + 4 * v(h) - v(2 * h)) / (2 * h)
    backward = (3 * v(1.0) - 4 * v(1.0 - h) + v(1.0 - 2 * h)) / (2 * h)
    np.testing.assert_allclose(basis.derivatives(0.0), forward, rtol=0, atol=1e-6 * scale)
    np.testing.assert_allclose(basis.derivatives(1.0), backward, rtol=0, atol=1e-6 * scale)


@pytest.mark.parametrize("q", [0.25, 0.875, 1.0 - 2.0**-10, 1.0])  # dyadic: cheap exact
@pytest.mark.parametrize("m", [1, 2, 10, 60])
def test_derivatives_at_end_points_closed_form(q: float, m: int) -> None:
    """xi'(0) = (-[m]_q, [m]_q, 0, ...); xi'_k(1) = -[m k]_q (q;q)_{m-k-1} for k < m, xi'_m(1) = m.

    (q;q)_j = prod_{s=1}^{j} (1 - q^s). The zeros must be exact.
    """
    qf = Fraction(q)
    basis = QBSSBasis(N=m, q=q)
    at_zero = basis.derivatives(0.0)
    m_q = float(exact_q_integer(m, qf))
    assert at_zero[0] == pytest.approx(-m_q, rel=1e-14)
    assert at_zero[1] == pytest.approx(m_q, rel=1e-14)
    assert np.all(at_zero[2:] == 0.0)
    coeff = exact_q_binomial_row(m, qf)
    expected = [
        -coeff[k] * math.prod((1 - qf**s for s in range(1, m - k)), start=Fraction(1))
        for k in range(m)
    ] + [Fraction(m)]
    at_one = basis.derivatives(1.0)
    for k in range(m + 1):
        assert abs(Fraction(at_one[k]) - expected[k]) <= 1e-13 * abs(expected[k]), k
    np.testing.assert_array_equal(basis.values(1.0), [0.0] * m + [1.0])


def test_exact_reference_derivative_matches_monomial_expansion() -> None:
    """Self-check of the test's exact derivative: exact monomial expansion at m = 8."""
    m, q = 8, Fraction(7, 10)
    coeff = exact_q_binomial_row(m, q)
    for t in (Fraction(0), Fraction(1, 3), Fraction(1), Fraction(-1, 2), Fraction(3, 2)):
        values, derivs, _ = exact_basis(m, q, t)
        for k in range(m + 1):
            poly = [Fraction(0)] * k + [coeff[k]]
            for s in range(m - k):
                poly = poly_mul(poly, [Fraction(1), -(q**s)])
            d_poly = [i * c for i, c in enumerate(poly)][1:]
            assert poly_eval(poly, t) == values[k]
            assert poly_eval(d_poly, t) == derivs[k]


# ---------------------------------------------------------------------------------------
# Accuracy at high degree against exact rational arithmetic
# ---------------------------------------------------------------------------------------

T_EXACT = [
    0.0,
    1.0,
    0.5,
    0.1,
    1.0 / 3.0,
    0.75,
    0.9,
    0.99,
    0.999999,
    1.0 - 2.0**-40,
    1e-3,
    1e-6,
]
REL_TOL = 1e-12  # met with margin (worst 5e-15); monomial expansion is off by 1e-9 to 1e+11
ABS_TOL = 1e-300  # for values that underflow (t = 1e-6: t^60 = 1e-360)


@pytest.mark.parametrize(
    "q_exact",
    [Fraction(9, 10), Fraction(7, 8), Fraction(1)],
    ids=["q=9/10", "q=7/8", "q=1"],
)
def test_m60_against_exact_rational(q_exact: Fraction) -> None:
    """At m = 60 values and derivatives, scalar and batched, agree with exact arithmetic.

    The float basis gets float(q) and the exact reference the exact double value of each
    t. For q = 9/10 the float q = 0.9 is not 9/10 exactly; the 2e-17 relative difference
    is far inside the tolerance, and q = 7/8 (exact in binary) checks without it. (The
    exact value of the double 0.9 would make the reference 40 times slower.)
    Values: relative 1e-12 (absolute 1e-300 for underflowing ones); derivatives: 1e-12
    times the size of the two product-rule terms (the derivative crosses zero).
    """
    m = 60
    basis = QBSSBasis(N=45, p=15, q=float(q_exact))  # the basis depends on m = N + p only
    batched_v, batched_d = basis.values_and_derivatives(np.array(T_EXACT))
    for i, t in enumerate(T_EXACT):
        values, derivs, scales = exact_basis(m, q_exact, Fraction(t))
        for v_float, d_float in [
            (basis.values(t), basis.derivatives(t)),
            (batched_v[i], batched_d[i]),
        ]:
            for k in range(m + 1):
                err_v = abs(Fraction(v_float[k]) - values[k])
                assert err_v <= REL_TOL * abs(values[k]) + ABS_TOL, (t, k, "value")
                err_d = abs(Fraction(d_float[k]) - derivs[k])
                assert err_d <= REL_TOL * scales[k] + ABS_TOL, (t, k, "derivative")


def test_evaluates_outside_unit_interval() -> None:
    """The basis is a polynomial: t < 0 and t > 1 also agree with exact arithmetic.

    Outside [0, 1] the factors 1 - q^s t cancel, so errors are measured against the
    condition of the product form: the same basis evaluated with every sign made
    positive, which is the exact basis at -|t| in absolute value.
    """
    q = 0.8
    basis = QBSSBasis(N=12, p=2, q=q)
    for t in (-0.5, 1.25, 1.0 / q, 2.0):
        values, derivs, _ = exact_basis(14, Fraction(q), Fraction(t))
        sizes, _, d_sizes = exact_basis(14, Fraction(q), -abs(Fraction(t)))
        v, d = basis.values_and_derivatives(t)
        for k in range(15):
            assert abs(Fraction(v[k]) - values[k]) <= 1e-13 * abs(sizes[k]), (t, k)
            assert abs(Fraction(d[k]) - derivs[k]) <= 1e-13 * d_sizes[k], (t, k)


# ---------------------------------------------------------------------------------------
# Convergence (q = q_N -> 1)
# ---------------------------------------------------------------------------------------

FUNCTIONS = {
    "exp": np.exp,
    "sin": lambda x: np.sin(2 * np.pi * x),
    "abs": lambda x: np.abs(x - 0.5),  # not differentiable at 1/2
    "sqrt": np.sqrt,  # not Lipschitz at 0
}
# Observed sup errors at N = 640 are about 2/3 of these bounds.
CONVERGENCE_CASES = [
    ((0, 0.0, 0.0), "exp", 1e-3),
    ((0, 0.0, 0.0), "sin", 0.015),
    ((0, 0.0, 0.0), "abs", 0.03),
    ((0, 0.0, 0.0), "sqrt", 0.02),
    ((2, 1.0, 2.0), "exp", 4e-3),
    ((2, 1.0, 2.0), "sin", 0.025),
    ((2, 1.0, 2.0), "abs", 0.03),
]


@pytest.mark.parametrize(("shape", "name", "bound"), CONVERGENCE_CASES)
def test_uniform_convergence_with_q_n_to_one(
    shape: tuple[int, float, float], name: str, bound: float
) -> None:
    """With q_N = 1 - 1/N the sup error on [0, 1] falls with N = 10, 40, 160, 640.

    Each quadrupling of N must cut the error by 40 % at least, and the error at N = 640
    must be below the stated bound.
    """
    p, alpha, beta = shape
    f = FUNCTIONS[name]
    t = np.linspace(0.0, 1.0, 501)
    errors = []
    for N in (10, 40, 160, 640):
        basis = QBSSBasis(N=N, p=p, alpha=alpha, beta=beta, q=1.0 - 1.0 / N)
        errors.append(np.abs(basis.apply(f, t) - f(t)).max())
    for coarse, fine in itertools.pairwise(errors):
        assert fine < 0.6 * coarse, errors
    assert errors[-1] < bound, errors


def test_no_convergence_for_fixed_q() -> None:
    """For fixed q = 0.9 the error for e_2 tends to t (1 - t) (1 - q), not to 0."""
    t = np.linspace(0.0, 1.0, 101)
    basis = QBSSBasis(N=640, q=0.9)
    error = np.abs(basis.apply(np.square, t) - t**2).max()
    assert error == pytest.approx(0.25 * 0.1, rel=1e-6)


# ---------------------------------------------------------------------------------------
# Parameters and validation
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"q": 0}, "q"),
        ({"q": 0.0}, "q"),
        ({"q": 1.2}, "q"),
        ({"q": -0.3}, "q"),
        ({"q": math.nan}, "q"),
        ({"q": math.inf}, "q"),
        ({"q": True}, "q"),
        ({"q": "0.9"}, "q"),
        ({"N": 0}, "N"),
        ({"N": -3}, "N"),
        ({"N": 2.5}, "N"),
        ({"N": 3.0}, "N"),
        ({"N": True}, "N"),
        ({"N": None}, "N"),
        ({"p": -1}, "p"),
        ({"p": 1.5}, "p"),
        ({"p": False}, "p"),
        ({"alpha": -1.0}, "alpha"),
        ({"alpha": 2.0, "beta": 1.0}, "alpha"),
        ({"alpha": 0.5}, "alpha"),
        ({"alpha": math.nan, "beta": 1.0}, "alpha"),
        ({"alpha": True, "beta": 2.0}, "alpha"),
        ({"beta": math.inf}, "beta"),
        ({"beta": math.nan}, "beta"),
        ({"beta": "1"}, "beta"),
    ],
)
def test_bad_parameters_raise_parameter_error_naming_them(kwargs: dict, name: str) -> None:
    """Every invalid parameter raises ParameterError whose message names it and its range."""
    for build in (QBSSParameters, QBSSBasis):
        with pytest.raises(ParameterError, match=rf"^{name} = .+: {name} must") as info:
            build(**kwargs)
        assert isinstance(info.value, ValueError)


def test_parameter_messages() -> None:
    """Messages give parameter, value received and valid range."""
    with pytest.raises(ParameterError) as info:
        QBSSParameters(q=1.5)
    assert str(info.value) == "q = 1.5 is out of range: q must be in (0, 1]"
    with pytest.raises(ParameterError) as info:
        QBSSParameters(alpha=2.0, beta=1.0)
    assert str(info.value) == (
        "alpha = 2.0 is out of range: alpha must satisfy 0 <= alpha <= beta = 1.0"
    )
    with pytest.raises(ParameterError, match=r"^params = 3 has the wrong type"):
        QBSSBasis.from_parameters(3)


def test_parameters_defaults_normalisation_and_frozen() -> None:
    """Defaults N=10, p=0, alpha=beta=0, q=0.9 (11 terms); numpy numbers are normalised."""
    params = QBSSParameters()
    assert (params.N, params.p, params.alpha, params.beta, params.q) == (10, 0, 0.0, 0.0, 0.9)
    assert params.m == 10
    assert params.n_terms == 11
    other = QBSSParameters(N=np.int64(7), p=np.int32(2), alpha=1, beta=Fraction(3, 2), q=1)
    assert type(other.N) is int and type(other.p) is int
    assert type(other.alpha) is float and type(other.beta) is float and type(other.q) is float
    assert (other.m, other.n_terms) == (9, 10)
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.q = 0.5  # type: ignore[misc]


def test_basis_attributes_against_exact() -> None:
    """Attributes: nodes ([k]_q + alpha)/([N]_q + beta) and coefficients [m k]_q to 1e-15."""
    N, p, alpha, beta, q = 6, 3, 0.25, 1.5, 0.7
    basis = QBSSBasis(N, p, alpha, beta, q)
    params = QBSSParameters(N, p, alpha, beta, q)
    assert basis.params == params
    assert basis.name == "qbss"
    assert basis.n_terms == 10
    assert repr(basis) == "QBSSBasis(N=6, p=3, alpha=0.25, beta=1.5, q=0.7)"
    qf = Fraction(q)
    exact_nodes = [
        (exact_q_integer(k, qf) + Fraction(alpha)) / (exact_q_integer(N, qf) + Fraction(beta))
        for k in range(N + p + 1)
    ]
    np.testing.assert_allclose(basis.nodes, [float(x) for x in exact_nodes], rtol=1e-15)
    exact_coeff = [float(c) for c in exact_q_binomial_row(N + p, qf)]
    np.testing.assert_allclose(basis.coefficients, exact_coeff, rtol=1e-15)
    assert basis.nodes[-1] <= 1 + p
    with pytest.raises(ValueError, match="read-only"):
        basis.nodes[0] = 1.0
    same = QBSSBasis.from_parameters(params)
    assert same.params is params
    np.testing.assert_array_equal(same.values(0.3), basis.values(0.3))


def test_shapes_dtypes_and_shared_work() -> None:
    """Any shape of t gives t.shape + (n_terms,), float64; values_and_derivatives agrees."""
    basis = QBSSBasis()
    for t in (0.3, np.float32(0.3), [0.1, 0.2], np.full((3, 4), 0.6), np.zeros((2, 0, 5))):
        shape = (*np.shape(t), 11)
        v, d = basis.values_and_derivatives(t)
        assert v.shape == d.shape == shape
        assert v.dtype == d.dtype == np.float64
        np.testing.assert_array_equal(basis.values(t), v)
        np.testing.assert_array_equal(basis.derivatives(t), d)
    assert basis.apply(np.sin, np.full((3, 4), 0.6)).shape == (3, 4)
    assert basis.apply(np.sin, 0.6).shape == ()


def test_batch_paths_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """The vectorised small-batch path and the recurrence large-batch path give the same."""
    basis = QBSSBasis(N=20, p=5, q=0.85)
    t = np.linspace(-0.2, 1.2, 57).reshape(3, 19)
    monkeypatch.setattr(QBSSBasis, "_MATRIX_PATH_MAX_ELEMENTS", 10**9)
    v_matrix, d_matrix = basis.values_and_derivatives(t)
    monkeypatch.setattr(QBSSBasis, "_MATRIX_PATH_MAX_ELEMENTS", 0)
    v_loop, d_loop = basis.values_and_derivatives(t)
    np.testing.assert_array_equal(v_matrix, v_loop)
    np.testing.assert_allclose(d_matrix, d_loop, rtol=0, atol=1e-13 * np.abs(d_loop).max())


def test_weights_for() -> None:
    """weights_for(f) = f(nodes); constants broadcast; a wrong shape raises ParameterError."""
    basis = QBSSBasis(N=4, p=1, alpha=0.5, beta=1.0, q=0.6)
    np.testing.assert_array_equal(basis.weights_for(np.cos), np.cos(basis.nodes))
    np.testing.assert_array_equal(basis.weights_for(lambda x: 2.0), np.full(6, 2.0))
    with pytest.raises(ParameterError, match=r"^f returned an array of shape"):
        basis.weights_for(lambda x: np.ones(3))


# ---------------------------------------------------------------------------------------
# Property test
# ---------------------------------------------------------------------------------------


@st.composite
def valid_parameters(draw: st.DrawFn) -> QBSSParameters:
    """Random valid parameters with m = N + p <= 60."""
    N = draw(st.integers(1, 60))
    p = draw(st.integers(0, 60 - N))
    beta = draw(st.floats(0.0, 100.0))
    alpha = beta * draw(st.floats(0.0, 1.0))
    q = draw(st.floats(0.0, 1.0, exclude_min=True))
    return QBSSParameters(N=N, p=p, alpha=alpha, beta=beta, q=q)


@settings(max_examples=300, deadline=None)
@given(params=valid_parameters(), t=st.floats(0.0, 1.0))
def test_property_nonnegative_partition_of_unity(params: QBSSParameters, t: float) -> None:
    """For random valid parameters and t in [0, 1]: xi_k(t) >= -1e-15, sum within 1e-12."""
    basis = QBSSBasis.from_parameters(params)
    values = basis.values(t)
    assert np.all(values >= -1e-15)
    assert abs(values.sum() - 1.0) <= 1e-12
    assert np.all(np.isfinite(basis.derivatives(t)))
