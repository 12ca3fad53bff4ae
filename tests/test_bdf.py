"""CompiledBDF against SciPy's BDF, which it ports, and against closed-form solutions."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.integrate import BDF
from scipy.integrate._ivp.bdf import BdfDenseOutput, change_D
from scipy.linalg import LinAlgWarning, lu_factor

from qbss_pin.simulation.bdf import CompiledBDF
from qbss_pin.simulation.kernels.bdf import _change_differences, _diagonal_tail_start

N = 40
RNG = np.random.default_rng(2)
#: A stiff nonlinear test system: eigenvalues from -1 to -1e5, a quadratic term, forcing.
A = -np.diag(10.0 ** RNG.uniform(0, 5, N)) + RNG.normal(scale=0.3, size=(N, N))


def fun(t: float, y: np.ndarray) -> np.ndarray:
    return A @ y + np.sin(t) + 0.1 * y**2


def jac(t: float, y: np.ndarray) -> np.ndarray:
    return A + np.diag(0.2 * y)


def scaled_difference(ref, fast, rtol: float, atol: float) -> float:
    """Largest ``|y_fast - y_ref| / (atol + rtol |y_ref|)`` at the reference solver's time.

    The fast solver's accepted times differ from SciPy's by rounding, so its state is read
    at ``ref.t`` from its own interpolant when ``ref.t`` lies in its last step.
    """
    if fast.t == ref.t:
        y = fast.y
    elif min(fast.t_old, fast.t) <= ref.t <= max(fast.t_old, fast.t):
        y = fast.dense_output()(ref.t)
    else:
        return 0.0
    return float(np.max(np.abs(y - ref.y) / (atol + rtol * np.abs(ref.y))))


def step_both(kwargs: dict, t_bound: float = 1.0, y0: np.ndarray | None = None):
    """Step SciPy's BDF and CompiledBDF side by side; yield both after every step."""
    y0 = np.ones(N) if y0 is None else y0
    solvers = [cls(fun, 0.0, y0, t_bound, **kwargs) for cls in (BDF, CompiledBDF)]
    while solvers[0].status == "running":
        for solver in solvers:
            solver.step()
        yield solvers


@pytest.mark.parametrize("analytic_jacobian", [True, False])
def test_same_steps_orders_and_counts_as_scipy(analytic_jacobian):
    """Step for step: the same orders and evaluation counts; t and y equal to rounding."""
    rtol, atol = 1e-8, 1e-10
    kwargs = {"rtol": rtol, "atol": atol} | ({"jac": jac} if analytic_jacobian else {})
    steps = 0
    for ref, fast in step_both(kwargs):
        steps += 1
        assert fast.status == ref.status and fast.order == ref.order
        assert fast.t == pytest.approx(ref.t, rel=1e-9, abs=1e-12)
        # rounding differences stay far inside the error scale atol + rtol |y|
        assert scaled_difference(ref, fast, rtol, atol) < 1e-3
    assert steps > 500
    assert (fast.nfev, fast.njev, fast.nlu) == (ref.nfev, ref.njev, ref.nlu)
    assert fast.t == ref.t == 1.0


def test_dense_output_equals_scipy_on_the_same_step():
    """The compiled interpolant equals SciPy's BdfDenseOutput from the same differences."""
    solver = CompiledBDF(fun, 0.0, np.ones(N), 1.0, jac=jac, rtol=1e-6, atol=1e-9)
    for _ in range(60):
        solver.step()
    assert solver.order > 1
    ours = solver.dense_output()
    scipys = BdfDenseOutput(
        solver.t_old, solver.t, solver.h_abs * solver.direction, solver.order,
        solver.D[: solver.order + 1].copy(),
    )  # fmt: skip
    times = np.linspace(solver.t_old, solver.t, 7)
    np.testing.assert_allclose(ours(times), scipys(times), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(ours.rows(times), scipys(times).T, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(ours(times[3]), scipys(times[3]), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(ours(solver.t), solver.y, rtol=1e-15, atol=1e-15)  # ends at y_n


@pytest.mark.parametrize("order", [1, 2, 3, 5])
@pytest.mark.parametrize("factor", [0.2, 0.5, 1.7, 10.0])
def test_change_of_step_size_equals_scipy(order, factor):
    D = RNG.normal(size=(8, N))
    expected = D.copy()
    change_D(expected, order, factor)
    _change_differences(D, order, factor)
    np.testing.assert_allclose(D, expected, rtol=1e-12, atol=1e-12)


def test_stiff_linear_system_matches_the_matrix_exponential():
    """y' = A y with eigenvalues -1 .. -1e4: the solution at t = 2 to the tolerance."""
    rng = np.random.default_rng(5)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    lam = -np.array([1.0, 3.0, 10.0, 100.0, 1e3, 1e4])
    M = Q @ np.diag(lam) @ Q.T
    y0 = rng.normal(size=6)
    solver = CompiledBDF(lambda t, y: M @ y, 0.0, y0, 2.0, jac=lambda t, y: M, rtol=1e-9,
                         atol=1e-12)  # fmt: skip
    while solver.status == "running":
        solver.step()
    exact = Q @ (np.exp(lam * 2.0) * (Q.T @ y0))
    assert solver.status == "finished"
    np.testing.assert_allclose(solver.y, exact, rtol=0, atol=1e-8)


def test_backward_in_time():
    """Integrating y' = -y from t = 1 back to t = 0 multiplies by e."""
    solver = CompiledBDF(lambda t, y: -y, 1.0, np.array([1.0]), 0.0, rtol=1e-10, atol=1e-12)
    while solver.status == "running":
        solver.step()
    assert solver.t == 0.0
    assert solver.y[0] == pytest.approx(np.e, rel=1e-8)


def test_lu_matches_lu_factor_and_keeps_its_checks():
    solver = CompiledBDF(fun, 0.0, np.ones(N), 1.0, jac=jac)
    c = 1e-3
    factors, pivots = solver._factor(c, jac(0.0, np.ones(N)))
    ref_factors, ref_pivots = lu_factor(np.identity(N) - c * jac(0.0, np.ones(N)))
    np.testing.assert_array_equal(factors, ref_factors)
    np.testing.assert_array_equal(pivots, ref_pivots)
    with pytest.raises(ValueError, match="infs or NaNs"):
        solver._factor(c, np.full((N, N), np.nan))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solver._factor(1.0, np.identity(N))  # I - I = 0: singular
    assert any(issubclass(w.category, LinAlgWarning) for w in caught)


def test_a_right_hand_side_that_turns_nan_fails_like_scipy():
    """Newton fails, the step halves down to the minimum: TOO_SMALL_STEP, as SciPy."""

    def broken(t, y):
        return -y if t < 0.3 else np.full_like(y, np.nan)

    def identity(t, y):
        return -np.identity(3)

    solvers = [cls(broken, 0.0, np.ones(3), 1.0, jac=identity) for cls in (BDF, CompiledBDF)]
    messages = []
    for solver in solvers:
        message = None
        while solver.status == "running":
            message = solver.step()
        messages.append(message)
    assert [s.status for s in solvers] == ["failed", "failed"]
    assert messages[0] == messages[1] == BDF.TOO_SMALL_STEP
    assert solvers[1].t == pytest.approx(solvers[0].t, rel=1e-12)


def test_unsupported_problems_are_refused():
    with pytest.raises(ValueError, match="jac_sparsity"):
        CompiledBDF(fun, 0.0, np.ones(N), 1.0, jac_sparsity=np.ones((N, N)))
    with pytest.raises(ValueError, match="float64"):
        CompiledBDF(lambda t, y: -y, 0.0, np.ones(2, dtype=complex), 1.0)


# ---------------------------------------------------------------------- block elimination
def weights_like_system(n_lead: int = 12, n_tail: int = 60, seed: int = 3):
    """A stiff leading block driving leaky states with a diagonal Jacobian block (W' = -k W +
    g(y)), the structure of the paper's plant and adaptive weights."""
    rng = np.random.default_rng(seed)
    A11 = -np.diag(10.0 ** rng.uniform(0, 4, n_lead)) + rng.normal(scale=0.5, size=(n_lead,) * 2)
    A12 = rng.normal(scale=0.1, size=(n_lead, n_tail))
    B = rng.normal(size=(n_tail, n_lead))
    leak = rng.uniform(0.1, 5.0, n_tail)

    def f(t, y):
        lead, tail = y[:n_lead], y[n_lead:]
        return np.concatenate(
            (A11 @ lead + A12 @ tail + np.cos(t), B @ np.tanh(lead) - leak * tail)
        )

    def jacobian(t, y):
        lead = y[:n_lead]
        J = np.zeros((n_lead + n_tail,) * 2)
        J[:n_lead, :n_lead], J[:n_lead, n_lead:] = A11, A12
        J[n_lead:, :n_lead] = B * (1.0 - np.tanh(lead) ** 2)
        J[n_lead:, n_lead:] = np.diag(-leak)
        return J

    return f, jacobian, n_lead + n_tail


def test_diagonal_tail_start_matches_a_direct_search():
    rng = np.random.default_rng(4)
    for _ in range(50):
        n = int(rng.integers(2, 30))
        J = np.where(rng.uniform(size=(n, n)) < 0.05, rng.normal(size=(n, n)), 0.0)
        expected = next(
            k for k in range(n + 1)
            if np.count_nonzero(J[k:, k:] - np.diag(np.diag(J[k:, k:]))) == 0
        )  # fmt: skip
        assert _diagonal_tail_start(J) == expected


@pytest.mark.parametrize("c", [1e-6, 1e-3, 1e-1, 3.0])
def test_block_elimination_solves_like_a_dense_solve(c):
    f, jacobian, n = weights_like_system()
    y = np.random.default_rng(6).normal(size=n)
    J = jacobian(0.0, y)
    solver = CompiledBDF(f, 0.0, y, 1.0, jac=jacobian)
    LU = solver._factor(c, J)
    assert len(LU) == 5  # the Schur complement path
    b = np.random.default_rng(7).normal(size=n)
    x = solver._solve(LU, b.copy())
    np.testing.assert_allclose(x, np.linalg.solve(np.identity(n) - c * J, b), rtol=1e-10,
                               atol=1e-12)  # fmt: skip


def test_block_elimination_falls_back_and_keeps_the_checks():
    f, jacobian, n = weights_like_system()
    J = jacobian(0.0, np.zeros(n))
    solver = CompiledBDF(f, 0.0, np.zeros(n), 1.0, jac=jacobian)
    c = 0.5
    J_zero_pivot = J.copy()
    J_zero_pivot[-1, -1] = 1.0 / c  # the tail pivot 1 - c J_nn is zero
    assert len(solver._factor(c, J_zero_pivot)) == 2  # dense LU instead
    J_nan = J.copy()
    J_nan[0, -1] = np.nan
    with pytest.raises(ValueError, match="infs or NaNs"):
        solver._factor(1e-3, J_nan)
    # at c = 1 the Schur complement I - J11 = diag(1, ..., 1, 0): an exactly zero pivot
    J_singular = np.diag(np.r_[np.zeros(11), 1.0, np.full(n - 12, -1.0)])
    J_singular[12:, [0, 11]] = 1.0  # couples the tail to the leading 12 states
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        LU = solver._factor(1.0, J_singular)
    assert len(LU) == 5
    assert any(issubclass(w.category, LinAlgWarning) for w in caught)


def test_block_eliminating_bdf_takes_scipys_steps():
    """On a system with a diagonal tail: SciPy's orders, counts and solution to rounding."""
    f, jacobian, n = weights_like_system()
    rtol, atol = 1e-7, 1e-10
    y0 = np.linspace(0.5, 1.5, n)
    solvers = [cls(f, 0.0, y0, 2.0, jac=jacobian, rtol=rtol, atol=atol)
               for cls in (BDF, CompiledBDF)]  # fmt: skip
    steps = 0
    while solvers[0].status == "running":
        for solver in solvers:
            solver.step()
        ref, fast = solvers
        steps += 1
        assert fast.order == ref.order and fast.status == ref.status
        assert scaled_difference(ref, fast, rtol, atol) < 1e-3
    assert steps > 100
    assert fast.t == ref.t == 2.0
    assert (fast.nfev, fast.njev, fast.nlu) == (ref.nfev, ref.njev, ref.nlu)
