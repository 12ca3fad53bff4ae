"""q-Bernstein-Schurer-Stancu (q-BSS) basis and operator.

The paper approximates unknown dynamics with the q-BSS operator (1), (5), (6)::

    S(f)(t) = sum_{k=0}^{m} f(([k]_q + alpha) / ([N]_q + beta)) xi_k(t),   m = N + p,

for ``f`` defined on ``[0, 1 + p]``, with the basis (7)::

    xi_k(t) = [m k]_q t^k (1 - t)_q^(m-k),   (1 - t)_q^j = prod_{s=0}^{j-1} (1 - q^s t),

where ``[k]_q`` is the q-integer (4) and ``[m k]_q`` the q-binomial (2) (see
:mod:`qbss_pin.approximation.qcalculus`). Parameters: integers ``N >= 1``, ``p >= 0``, reals
``0 <= alpha <= beta`` and ``q`` in ``(0, 1]``. The basis sums to 1 (q-binomial theorem),
``S(1) = 1`` and ``S(e_1)(t) = ([m]_q t + alpha) / ([N]_q + beta)``. At ``q = 1`` the
operator is the classical Bernstein-Schurer-Stancu operator.

For fixed ``q < 1`` the operators do not converge for every continuous ``f`` as
``N -> inf``; uniform convergence needs ``q = q_N -> 1`` (e.g. ``q_N = 1 - 1/N``).

Numerics: the polynomial is evaluated in product form, never in monomials (expanding it
loses all accuracy by m = 60). Powers ``t^k`` and prefix products
``P_j = (1 - t)_q^j`` come from one ``cumprod``; each factor is evaluated as
``(1 - q^s) + q^s (1 - t)``, a sum of two non-negative terms for ``t`` in ``[0, 1]``, so
values are accurate to about ``m`` ulps relative, and non-negative, on ``[0, 1]``.
Derivatives use the product rule through the prefix products (no division by factors
that vanish, no finite differences). The variable ``t`` and all basis values are
dimensionless.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.approximation.kernels import basis_at
from qbss_pin.approximation.qcalculus import (
    _require_finite_real,
    _require_int,
    _require_q,
    q_binomial,
    q_integer,
)
from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments

__all__ = ["QBSSBasis", "QBSSParameters"]

FloatArray = NDArray[np.float64]


@checked_arguments
@dataclass(frozen=True)
class QBSSParameters:
    """Parameters of the q-BSS operator (1), (5)-(7), validated on construction.

    Attributes:
        N: Degree parameter, integer ``>= 1``.
        p: Schurer extension, integer ``>= 0``; ``f`` is sampled on ``[0, 1 + p]``.
        alpha: Stancu shift, real with ``0 <= alpha <= beta``.
        beta: Stancu scale, real with ``beta >= alpha``.
        q: q-calculus parameter, real in ``(0, 1]``; ``q = 1`` is the classical operator.

    Examples:
        >>> import qbss_pin as qp
        >>> params = qp.QBSSParameters(N=10, p=1, alpha=0.5, beta=1.0, q=0.9)
        >>> params.m, params.n_terms  # degree N + p, number of basis functions
        (11, 12)
        >>> qp.QBSSBasis.from_parameters(params)
        QBSSBasis(N=10, p=1, alpha=0.5, beta=1.0, q=0.9)
        >>> qp.QBSSParameters(N=0)
        Traceback (most recent call last):
            ...
        qbss_pin.errors.ParameterError: N = 0 is out of range: N must be an integer >= 1
    """

    N: int = 10
    p: int = 0
    alpha: float = 0.0
    beta: float = 0.0
    q: float = 0.9

    def __post_init__(self) -> None:
        """Validate and normalise every field (``int`` for N, p; ``float`` for the rest).

        Raises:
            ParameterError: A field has the wrong type (booleans are not integers, floats
                are not integers), is NaN or infinite, or is out of range.
        """
        N = _require_int(self.N, "N", 1)
        p = _require_int(self.p, "p", 0)
        alpha = _require_finite_real(self.alpha, "alpha", "with 0 <= alpha <= beta")
        beta = _require_finite_real(self.beta, "beta", "with 0 <= alpha <= beta")
        if alpha < 0.0:
            raise ParameterError(
                f"alpha = {alpha!r} is out of range: alpha must satisfy 0 <= alpha <= beta"
            )
        if alpha > beta:
            raise ParameterError(
                f"alpha = {alpha!r} is out of range: alpha must satisfy "
                f"0 <= alpha <= beta = {beta!r}"
            )
        q = _require_q(self.q)
        object.__setattr__(self, "N", N)
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "alpha", alpha)
        object.__setattr__(self, "beta", beta)
        object.__setattr__(self, "q", q)

    @property
    def m(self) -> int:
        """Polynomial degree ``m = N + p`` of the basis (7)."""
        return self.N + self.p

    @property
    def n_terms(self) -> int:
        """Number of basis functions ``m + 1``."""
        return self.m + 1


@checked_arguments
class QBSSBasis:
    """The q-BSS basis ``xi_0, ..., xi_m`` of (7) and the operator ``S`` of (1), (5), (6).

    Every evaluation method accepts ``t`` of any shape (a scalar included) and returns a
    float64 array of shape ``t.shape + (n_terms,)``, term index last.

    Attributes:
        params: The validated :class:`QBSSParameters`.
        name: ``"qbss"``.
        n_terms: ``m + 1``.
        nodes: ``(n_terms,)`` read-only array of the sampling nodes
            ``([k]_q + alpha) / ([N]_q + beta)``, ``k = 0..m``, in ``[0, 1 + p]``.
        coefficients: ``(n_terms,)`` read-only array of the q-binomials ``[m k]_q``.

    Examples:
        >>> import qbss_pin as qp
        >>> basis = qp.QBSSBasis(N=4, q=0.9)
        >>> basis.n_terms, basis.nodes.round(4).tolist()  # nodes [k]_q / [N]_q
        (5, [0.0, 0.2908, 0.5525, 0.788, 1.0])
        >>> xi = basis.values([0.0, 0.5, 1.0])  # s dimensionless; shape (3, n_terms)
        >>> xi.shape, xi.sum(axis=-1).round(12).tolist()  # a partition of unity
        ((3, 5), [1.0, 1.0, 1.0])
        >>> round(float(basis.apply(lambda s: s, 0.3)), 12)  # S reproduces linear functions
        0.3
    """

    name: str = "qbss"

    #: Batch size limit (in float64 elements of the ``(m + 3, m + 1)``-per-point work array)
    #: below which :meth:`derivatives` uses the vectorised O(m^2)-per-point form; above it
    #: an O(m)-per-point recurrence loop over the m factors is faster.
    _MATRIX_PATH_MAX_ELEMENTS: int = 1 << 14

    def __init__(
        self,
        N: int = 10,
        p: int = 0,
        alpha: float = 0.0,
        beta: float = 0.0,
        q: float = 0.9,
    ) -> None:
        """Build the basis for the given parameters (validated by :class:`QBSSParameters`).

        Args:
            N: Degree parameter, integer ``>= 1``.
            p: Schurer extension, integer ``>= 0``.
            alpha: Stancu shift, ``0 <= alpha <= beta``.
            beta: Stancu scale, ``beta >= alpha``.
            q: q-parameter in ``(0, 1]``.

        Raises:
            ParameterError: A parameter is invalid, or the q-binomials ``[m k]_q``
                overflow float64 (``m > 1029`` at ``q = 1``).
        """
        self._setup(QBSSParameters(N=N, p=p, alpha=alpha, beta=beta, q=q))

    @classmethod
    def from_parameters(cls, params: QBSSParameters) -> QBSSBasis:
        """Build the basis from an existing :class:`QBSSParameters`.

        Args:
            params: Validated parameters.

        Returns:
            The basis, with ``basis.params is params``.

        Raises:
            ParameterError: ``params`` is not a :class:`QBSSParameters`, or the q-binomials
                overflow float64.
        """
        if not isinstance(params, QBSSParameters):
            raise ParameterError(
                f"params = {params!r} has the wrong type: params must be a QBSSParameters"
            )
        basis = cls.__new__(cls)
        basis._setup(params)
        return basis

    def _setup(self, params: QBSSParameters) -> None:
        """Precompute q powers, coefficients, nodes and the evaluation templates."""
        self.params = params
        m, q = params.m, params.q
        self._m = m
        k = np.arange(m + 1, dtype=np.float64)
        q_pow = np.power(q, k)  # q^s, s = 0..m
        one_minus_q_pow = -np.expm1(k * math.log(q))  # 1 - q^s without cancellation

        coefficients = np.array([q_binomial(m, j, q) for j in range(m + 1)])  # [m k]_q, (2)
        if not np.all(np.isfinite(coefficients)):
            raise ParameterError(
                f"m = N + p = {m} is out of range for q = {q!r}: the q-binomials [m k]_q "
                "overflow float64"
            )
        q_int = np.array([q_integer(j, q) for j in range(m + 1)])  # [k]_q, (4)
        nodes = (q_int + params.alpha) / (q_integer(params.N, q) + params.beta)  # (6)
        coefficients.setflags(write=False)
        nodes.setflags(write=False)
        self.coefficients: FloatArray = coefficients
        self.nodes: FloatArray = nodes
        self._k = k

        # Work array template, rows r = 0..m+2, columns i = 0..m; entry = C + D * x_r with
        # x_r = t (rows 0, 2) or 1 - t (other rows); a cumprod along the columns gives
        #   row 0: t^i                                       (powers, (7))
        #   row 1: P_i = prod_{s<i} (1 - q^s t)              (prefix products, (7))
        #   row 2: t^(i-1) (1 at i = 0)                      (for d t^k / dt = k t^(k-1))
        #   row 3+j: H[j, i] = prod_{j<s<i} (1 - q^s t)     (for the product rule)
        # Each factor 1 - q^s t is (1 - q^s) + q^s (1 - t): no cancellation on [0, 1].
        rows = m + 3
        const = np.zeros((rows, m + 1))
        slope = np.zeros((rows, m + 1))
        const[:, 0] = 1.0
        slope[0, 1:] = 1.0
        const[1, 1:] = one_minus_q_pow[:m]
        slope[1, 1:] = q_pow[:m]
        const[2, 1] = 1.0
        slope[2, 2:] = 1.0
        s = np.arange(m)
        later = s[None, :] > s[:, None]  # later[j, s] = s > j
        const[3:, 1:] = np.where(later, one_minus_q_pow[None, :m], 1.0)
        slope[3:, 1:] = np.where(later, q_pow[None, :m], 0.0)
        self._const = const
        self._slope = slope
        # x_r = offset_r + sign_r * t, i.e. t on rows 0 and 2, 1 - t elsewhere.
        self._offset = np.ones((rows, 1))
        self._offset[[0, 2]] = 0.0
        self._sign = -np.ones((rows, 1))
        self._sign[[0, 2]] = 1.0
        # dP_n = -sum_{j<n} q^j P_j H[j, n-1]  (product rule, P_{j+1} = P_j (1 - q^j t)).
        # Weights W[j, c] = -q^j [j <= m-1-c], column c standing for n = m - c, so that
        # (P_0..P_{m-1}) @ (W * H reversed) gives dP_m, dP_{m-1}, ..., dP_1 directly.
        n_minus_1 = (m - 1 - s)[None, :]
        self._dp_weights = np.where(s[:, None] <= n_minus_1, -q_pow[:m, None], 0.0)
        self._q_pow = q_pow
        self._one_minus_q_pow = one_minus_q_pow

    @property
    def n_terms(self) -> int:
        """Number of basis functions ``m + 1``."""
        return self._m + 1

    def __repr__(self) -> str:
        """Return ``QBSSBasis(N=..., p=..., alpha=..., beta=..., q=...)``."""
        p = self.params
        return f"QBSSBasis(N={p.N}, p={p.p}, alpha={p.alpha!r}, beta={p.beta!r}, q={p.q!r})"

    def _work(self, t: FloatArray, rows: int) -> FloatArray:
        """Return rows ``0..rows-1`` of the cumprod work array, ``t.shape + (rows, m + 1)``."""
        # In-place ufuncs: this sits in ODE right-hand sides, where numpy call overhead
        # dominates (np.multiply.accumulate is np.cumprod without the wrapper cost).
        work = self._slope[:rows] * (self._offset[:rows] + self._sign[:rows] * t[..., None, None])
        work += self._const[:rows]
        np.multiply.accumulate(work, axis=-1, out=work)
        return work

    def values(self, t: ArrayLike) -> FloatArray:
        """Evaluate the basis (7), ``xi_k(t) = [m k]_q t^k (1 - t)_q^(m-k)``.

        Args:
            t: Dimensionless argument(s), any shape; documented domain ``[0, 1]`` (any real
                value is accepted: the basis is a polynomial).

        Returns:
            float64 array of shape ``t.shape + (n_terms,)``; ``[..., k]`` is ``xi_k(t)``
            (dimensionless). On ``[0, 1]`` the values are ``>= 0`` and sum to 1.
        """
        work = self._work(np.asarray(t, dtype=np.float64), 2)
        values = np.multiply(self.coefficients, work[..., 0, :])
        values *= work[..., 1, ::-1]
        return values

    def derivatives(self, t: ArrayLike) -> FloatArray:
        """Evaluate the exact derivatives ``d xi_k / dt`` of the basis (7).

        ``d xi_k / dt = [m k]_q (k t^(k-1) P_{m-k}(t) + t^k P'_{m-k}(t))`` with the prefix
        products ``P_j = (1 - t)_q^j`` and, by the product rule,
        ``P_{j+1} = P_j (1 - q^j t)``, ``P'_{j+1} = P'_j (1 - q^j t) - q^j P_j``, i.e.
        ``P'_n = -sum_{j<n} q^j P_j prod_{j<s<n} (1 - q^s t)``. No factor is ever divided
        out, so the result is exact up to rounding also at ``t = 1`` (and at ``t = q^-s``).

        Args:
            t: Dimensionless argument(s), any shape.

        Returns:
            float64 array of shape ``t.shape + (n_terms,)``; ``[..., k]`` is
            ``d xi_k / dt`` (dimensionless per unit of ``t``). Sums to 0 over ``k``.
        """
        return self.values_and_derivatives(t)[1]

    def values_and_derivatives(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Evaluate the basis (7) and its exact derivatives, sharing the work.

        Args:
            t: Dimensionless argument(s), any shape.

        Returns:
            ``(values, derivatives)``, each float64 of shape ``t.shape + (n_terms,)``, as
            returned by :meth:`values` and :meth:`derivatives`.
        """
        t_arr = np.asarray(t, dtype=np.float64)
        m = self._m
        if t_arr.size * (m + 3) * (m + 1) <= self._MATRIX_PATH_MAX_ELEMENTS:
            work = self._work(t_arr, m + 3)
            powers = work[..., 0, :]  # t^k
            prefix = work[..., 1, :]  # P_j
            # d(t^k)/dt = k t^(k-1)
            d_powers = self._k * work[..., 2, :]
            # [..., c] = P'_{m-c}, c = 0..m-1 (c = m, P'_0 = 0, is left out)
            d_prefix_rev = np.matmul(
                prefix[..., None, :m], self._dp_weights * work[..., 3:, :0:-1]
            )[..., 0, :]
        else:
            work = self._work(t_arr, 3)
            powers = work[..., 0, :]
            prefix = work[..., 1, :]
            d_powers = self._k * work[..., 2, :]
            d_prefix_rev = self._prefix_derivatives_loop(t_arr, prefix)
        prefix_rev = prefix[..., ::-1]  # P_{m-k}
        values = np.multiply(self.coefficients, powers)
        values *= prefix_rev
        derivs = np.multiply(d_powers, prefix_rev)
        d_prefix_rev *= powers[..., :m]
        derivs[..., :m] += d_prefix_rev
        derivs *= self.coefficients
        return values, derivs

    def values_and_derivatives_at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """:meth:`values_and_derivatives` at one scalar ``t``, compiled (the ODE hot path).

        The same product form, with the prefix-product derivatives by the O(m) recurrence
        of :meth:`_prefix_derivatives_loop`; equal to :meth:`values_and_derivatives` up to
        rounding, at about 1 us per call instead of about 12 us.

        Args:
            t: Dimensionless argument (a Python or NumPy float).

        Returns:
            ``(values, derivatives)``, each float64 of shape ``(n_terms,)``.
        """
        values = np.empty(self._m + 1)
        derivs = np.empty(self._m + 1)
        basis_at(float(t), self._q_pow, self._one_minus_q_pow, self.coefficients, values, derivs)
        return values, derivs

    def _prefix_derivatives_loop(self, t: FloatArray, prefix: FloatArray) -> FloatArray:
        """Return ``P'_{m-c}``, ``c = 0..m-1``, by the recurrence (O(m) per point).

        ``P'_{j+1} = P'_j (1 - q^j t) - q^j P_j`` with ``P'_0 = 0``: for ``t`` in ``[0, 1]``
        both terms are ``<= 0``, so there is no cancellation.
        """
        m = self._m
        u = 1.0 - t
        d_prefix = np.zeros((m + 1, *t.shape))  # leading axis: contiguous per-j slices
        for j in range(m):
            factor = self._one_minus_q_pow[j] + self._q_pow[j] * u
            d_prefix[j + 1] = d_prefix[j] * factor - self._q_pow[j] * prefix[..., j]
        return np.moveaxis(d_prefix[:0:-1], 0, -1)

    def weights_for(self, f: Callable[[FloatArray], ArrayLike]) -> FloatArray:
        """Return the weights ``Lambda_f = f(nodes)`` of (6).

        Args:
            f: Vectorised callable on ``[0, 1 + p]``, called once with the ``(n_terms,)``
                node array; it may return a scalar (a constant function).

        Returns:
            float64 array of shape ``(n_terms,)``.

        Raises:
            ParameterError: ``f(nodes)`` cannot be broadcast to shape ``(n_terms,)``.
        """
        raw = np.asarray(f(self.nodes), dtype=np.float64)
        try:
            return np.array(np.broadcast_to(raw, self.nodes.shape))
        except ValueError:
            raise ParameterError(
                f"f returned an array of shape {raw.shape}: f must map the nodes, shape "
                f"({self.n_terms},), to an array of that shape or to a scalar"
            ) from None

    def apply(self, f: Callable[[FloatArray], ArrayLike], t: ArrayLike) -> FloatArray:
        """Evaluate the operator ``S(f)(t) = sum_k f(nodes_k) xi_k(t)`` of (1), (5), (6).

        Args:
            f: Vectorised callable on ``[0, 1 + p]`` (see :meth:`weights_for`).
            t: Dimensionless argument(s), any shape.

        Returns:
            float64 array of the shape of ``t`` (a float64 scalar for scalar ``t``), in the
            units of ``f``.
        """
        return self.values(t) @ self.weights_for(f)
