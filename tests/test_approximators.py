"""Defining properties of every approximator of qbss_pin.approximation.approximators (issue 7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbss_pin.approximation.approximators import (
    APPROXIMATOR_NAMES,
    APPROXIMATORS,
    Approximator,
    BernsteinBasis,
    ChebyshevBasis,
    FourierBasis,
    FuzzyBasis,
    GaussianRBFBasis,
    LegendreBasis,
    approximator_from_settings,
    gram_matrix,
    make_approximator,
)
from qbss_pin.approximation.qbss import QBSSBasis
from qbss_pin.errors import ParameterError
from qbss_pin.studies.builders import build_regressor
from qbss_pin.studies.scenario import ApproximatorSettings, ScenarioError, load_scenario

SIZES = (2, 5, 11, 21)
S = np.linspace(0.0, 1.0, 101)


def all_bases(n: int) -> list:
    return [make_approximator(name, n) for name in APPROXIMATOR_NAMES]


def gauss(n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


# ---------------------------------------------------------------------- interface
@pytest.mark.parametrize("n", SIZES)
def test_interface_shapes_and_names(n: int) -> None:
    for name, basis in zip(APPROXIMATOR_NAMES, all_bases(n), strict=True):
        assert isinstance(basis, Approximator)
        assert basis.name == name
        assert basis.n_terms == n
        for s in (0.3, np.array(0.3), S, S.reshape(1, -1, 1)):
            values, derivs = basis.values_and_derivatives(s)
            shape = (*np.shape(s), n)
            assert values.shape == derivs.shape == shape
            assert values.dtype == np.float64
            np.testing.assert_array_equal(basis.values(s), values)
            np.testing.assert_array_equal(basis.derivatives(s), derivs)
        assert isinstance(repr(basis), str)


def test_registry() -> None:
    assert APPROXIMATOR_NAMES == (
        "qbss",
        "bernstein",
        "fourier",
        "legendre",
        "chebyshev",
        "rbf",
        "fuzzy",
    )
    assert APPROXIMATORS["qbss"] is QBSSBasis
    q = make_approximator("qbss", 11, q=0.8, p=2)
    assert (q.params.N, q.params.p, q.params.q, q.n_terms) == (8, 2, 0.8, 11)
    assert make_approximator("qbss", N=10).n_terms == 11
    assert make_approximator("rbf", 5, width=0.1).width == 0.1
    assert make_approximator("fuzzy", 5).width == pytest.approx(0.25)


# ---------------------------------------------------------------------- derivatives
@pytest.mark.parametrize("n", SIZES)
def test_derivatives_match_central_differences(n: int) -> None:
    s = np.linspace(0.0, 1.0, 37)
    h = 1e-6
    for basis in all_bases(n):
        _, derivs = basis.values_and_derivatives(s)
        fd = (basis.values(s + h) - basis.values(s - h)) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(derivs))))
        np.testing.assert_allclose(derivs, fd, rtol=0, atol=1e-6 * scale, err_msg=basis.name)


# ---------------------------------------------------------------------- partition of unity
@pytest.mark.parametrize("n", SIZES)
def test_partition_of_unity(n: int) -> None:
    bases = [make_approximator("qbss", n), make_approximator("bernstein", n), FuzzyBasis(n)]
    bases.append(FuzzyBasis(n, width=0.01))  # narrow memberships: no underflow (softmax)
    for basis in bases:
        values, derivs = basis.values_and_derivatives(S)
        np.testing.assert_allclose(values.sum(axis=-1), 1.0, atol=1e-12, err_msg=repr(basis))
        assert np.all(values >= 0.0)
        np.testing.assert_allclose(derivs.sum(axis=-1), 0.0, atol=1e-9 * n * n)
    for basis in (FourierBasis(n), LegendreBasis(n), ChebyshevBasis(n), GaussianRBFBasis(n)):
        if n > 1:  # the others do not sum to 1
            assert np.ptp(basis.values(S).sum(axis=-1)) > 1e-3, basis


# ---------------------------------------------------------------------- orthogonality
@pytest.mark.parametrize("n", SIZES)
def test_fourier_and_legendre_are_orthogonal_with_unit_weight(n: int) -> None:
    fourier = gram_matrix(FourierBasis(n))
    expected = np.diag([1.0] + [0.5] * (n - 1))
    np.testing.assert_allclose(fourier, expected, atol=1e-12)
    legendre = gram_matrix(LegendreBasis(n))
    np.testing.assert_allclose(legendre, np.diag(1.0 / (2 * np.arange(n) + 1)), atol=1e-13)


@pytest.mark.parametrize("n", SIZES)
def test_chebyshev_is_orthogonal_with_its_weight(n: int) -> None:
    # Gauss-Chebyshev: int_0^1 f(s) / sqrt(s (1 - s)) ds = (pi / M) sum f((1 + cos th_j) / 2)
    M = 100
    s = 0.5 * (1.0 + np.cos((2 * np.arange(M) + 1) * math.pi / (2 * M)))
    xi = ChebyshevBasis(n).values(s)
    gram = (math.pi / M) * xi.T @ xi
    np.testing.assert_allclose(gram, np.diag([math.pi] + [math.pi / 2] * (n - 1)), atol=1e-12)


def test_bernstein_and_gaussian_bases_are_not_orthogonal() -> None:
    for basis in (BernsteinBasis(4), GaussianRBFBasis(5), FuzzyBasis(5)):
        g = gram_matrix(basis)
        assert np.max(np.abs(g - np.diag(np.diag(g)))) > 1e-3


# ---------------------------------------------------------------------- reproduction
@pytest.mark.parametrize("n", SIZES)
def test_bernstein_and_qbss_reproduce_linear_functions_through_their_nodes(n: int) -> None:
    for basis in (BernsteinBasis(max(n - 1, 1)), make_approximator("qbss", max(n, 2), q=1.0)):
        # S(a + b t) = a + b t at q = 1, alpha = beta = p = 0
        np.testing.assert_allclose(basis.values(S) @ (0.3 - 2.0 * basis.nodes), 0.3 - 2.0 * S,
                                   atol=1e-13)  # fmt: skip
    q = QBSSBasis(N=max(n, 2), p=1, alpha=0.2, beta=0.5, q=0.8)
    m, N = q.params.m, q.params.N
    from qbss_pin.approximation.qcalculus import q_integer

    expected = (q_integer(m, 0.8) * S + 0.2) / (q_integer(N, 0.8) + 0.5)  # S(e_1)
    np.testing.assert_allclose(q.values(S) @ q.nodes, expected, atol=1e-12)


def _least_squares(basis, f) -> float:
    """Max error of the least-squares fit of f on a fine grid, checked on another grid."""
    s_fit, _ = gauss(60)
    coeffs, *_ = np.linalg.lstsq(basis.values(s_fit), f(s_fit), rcond=None)
    s_check = np.linspace(0.0, 1.0, 333)
    return float(np.max(np.abs(basis.values(s_check) @ coeffs - f(s_check))))


@pytest.mark.parametrize("n", SIZES)
def test_legendre_and_chebyshev_reproduce_polynomials_of_their_degree(n: int) -> None:
    rng = np.random.default_rng(n)
    coeffs = rng.normal(size=n)  # degree n - 1 in monomials of (s - 0.4)

    def poly(s: np.ndarray) -> np.ndarray:
        return np.polynomial.polynomial.polyval(s - 0.4, coeffs)

    for basis in (LegendreBasis(n), ChebyshevBasis(n), BernsteinBasis(max(n - 1, 1))):
        assert _least_squares(basis, poly) < 1e-10, basis
    if n >= 3:  # one degree more is not representable
        higher = np.append(coeffs, 4.0**n)  # best-approximation error ~ 2 (1/4)^n 4^n
        err = _least_squares(
            LegendreBasis(n), lambda s: np.polynomial.polynomial.polyval(s - 0.4, higher)
        )
        assert err > 1e-3


@pytest.mark.parametrize("n", (3, 5, 11, 21))
def test_fourier_reproduces_trigonometric_polynomials(n: int) -> None:
    K = (n - 1) // 2

    def trig(s: np.ndarray) -> np.ndarray:
        k = np.arange(1, K + 1)
        return 0.7 + np.sum(
            np.cos(2 * np.pi * k * s[..., None]) / k - 0.5 * np.sin(2 * np.pi * k * s[..., None]),
            axis=-1,
        )

    assert _least_squares(FourierBasis(n), trig) < 1e-10
    # and the fit is the series itself: coefficients from the orthogonality
    s, w = gauss(100)
    basis = FourierBasis(n)
    xi = basis.values(s)
    c = (xi * w[:, None]).T @ trig(s) / np.diag(gram_matrix(basis))
    k = np.arange(1, K + 1)
    expected = np.empty(n)
    expected[0], expected[1::2], expected[2::2] = 0.7, 1.0 / k[: len(expected[1::2])], -0.5
    np.testing.assert_allclose(c, expected, atol=1e-12)


@pytest.mark.parametrize("n", (2, 5, 11, 21))
def test_rbf_and_fuzzy_interpolate_at_their_centres(n: int) -> None:
    def f(s: np.ndarray) -> np.ndarray:
        return np.sin(3.0 * s) + s * s

    for basis in (GaussianRBFBasis(n), FuzzyBasis(n), GaussianRBFBasis(n, 0.05)):
        A = basis.values(basis.centres)  # (n, n) interpolation matrix
        weights = np.linalg.solve(A, f(basis.centres))
        np.testing.assert_allclose(
            basis.values(basis.centres) @ weights, f(basis.centres), atol=1e-9
        )
    # RBF: peak 1 at its own centre; fuzzy with narrow memberships ~ indicator of the centre
    np.testing.assert_allclose(np.diag(GaussianRBFBasis(n).values(np.linspace(0, 1, n))), 1.0)
    narrow = FuzzyBasis(n, width=0.1 / n).values(np.linspace(0, 1, n))
    np.testing.assert_allclose(narrow, np.eye(n), atol=1e-12)


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("build", "fragments"),
    [
        (lambda: FourierBasis(0), ("n_terms", ">= 1")),
        (lambda: LegendreBasis(2.5), ("n_terms", "integer")),
        (lambda: ChebyshevBasis(True), ("n_terms", "integer")),
        (lambda: GaussianRBFBasis(1), ("n_terms", ">= 2")),
        (lambda: FuzzyBasis(1), ("n_terms", ">= 2")),
        (lambda: GaussianRBFBasis(5, width=0.0), ("width", "> 0")),
        (lambda: FuzzyBasis(5, width=float("nan")), ("width", "finite")),
        (lambda: FuzzyBasis(5, width="wide"), ("width", "number")),
        (lambda: BernsteinBasis(0), ("degree", ">= 1")),
        (lambda: make_approximator("bernstein", 1), ("n_terms", ">= 2")),
        (lambda: make_approximator("splines", 5), ("splines", "qbss", "fuzzy")),
        (lambda: make_approximator("fourier", 5, width=0.1), ("width", "valid: n_terms")),
        (lambda: make_approximator("qbss", 2, p=2), ("n_terms", "p + 2")),
        (lambda: make_approximator("qbss", 7, N=10), ("n_terms", "N + p + 1")),
        (lambda: make_approximator("qbss", 11, q=1.5), ("q",)),
    ],
)
def test_bad_parameters_raise_parameter_error(build, fragments) -> None:
    with pytest.raises(ParameterError) as info:
        build()
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))


# ---------------------------------------------------------------------- scenario, study
def test_scenario_names_each_approximator_and_the_regressor_uses_it() -> None:
    for name in APPROXIMATOR_NAMES:
        s = load_scenario("paper", [f"approximator.name={name}", "approximator.n_terms=7"])
        regressor = build_regressor(s)
        expected = 11 if name == "qbss" else 7  # qbss keeps N + p + 1
        assert regressor.basis.name == name
        assert regressor.size == 3 * expected
        Z, Z_dot = regressor.evaluate(5.0, np.zeros(3), np.zeros(3))
        assert Z.shape == Z_dot.shape == (3 * expected,)
    s = load_scenario("paper", ["approximator.name=fuzzy", "approximator.width=0.05"])
    assert approximator_from_settings(s.approximator).width == 0.05
    assert approximator_from_settings(ApproximatorSettings()).name == "qbss"


@pytest.mark.parametrize(
    ("overrides", "fragments"),
    [
        (["approximator.name=splines"], ("approximator.name", "fuzzy")),
        (["approximator.name=rbf", "approximator.n_terms=1"], ("approximator.n_terms", ">= 2")),
        (["approximator.n_terms=0"], ("approximator.n_terms",)),
        (["approximator.width=-1"], ("approximator.width",)),
    ],
)
def test_scenario_refuses_bad_approximator_settings(overrides, fragments) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper", overrides)
    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))


@pytest.mark.parametrize("name", APPROXIMATOR_NAMES)
def test_every_controller_runs_with_every_approximator(name: str) -> None:
    from qbss_pin.studies.metrics import run_metrics
    from qbss_pin.studies.study import run_controller

    s = load_scenario(
        "paper",
        [f"approximator.name={name}", "approximator.n_terms=5", "simulation.horizon=0.05"],
    )
    for controller in ("full", "observer", "full-filtered"):
        m = run_metrics(run_controller(s, controller, progress=False))
        assert not m["diverged"], (name, controller)
        assert m["rms_position_error_whole_m"] < 0.1
