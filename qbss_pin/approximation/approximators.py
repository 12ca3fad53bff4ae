"""Function approximators for the regressor ``Z_sigma``: one interface, seven bases.

Every approximator is a set of ``n_terms`` scalar basis functions ``xi_k(s)`` on the
dimensionless input ``s`` in ``[0, 1]`` (what :class:`~qbss_pin.approximation.regressor.Regressor`
feeds
it), with exact derivatives ``d xi_k / ds``. All evaluation methods are vectorised: ``s`` of
any shape gives an array of shape ``s.shape + (n_terms,)``, term index last.

========== ===================================================================== ===========
name       basis                                                                 sums to 1
========== ===================================================================== ===========
qbss       q-Bernstein-Schurer-Stancu basis (7) of the paper, ``N + p + 1``       yes
           terms (:class:`~qbss_pin.approximation.qbss.QBSSBasis`)
bernstein  classical Bernstein polynomials of degree ``n_terms - 1`` (q-BSS at     yes
           ``q = 1``, ``p = alpha = beta = 0``)
fourier    ``1, cos 2 pi s, sin 2 pi s, cos 4 pi s, ...`` (truncated after         no
           ``n_terms``)
legendre   shifted Legendre polynomials ``P_k(2 s - 1)``, ``k < n_terms``         no
chebyshev  shifted Chebyshev polynomials of the first kind ``T_k(2 s - 1)``       no
rbf        Gaussian radial basis network, *not normalised*:                      no
           ``exp(-(s - c_k)^2 / (2 w^2))``, centres ``c_k`` uniform on ``[0, 1]``
fuzzy      fuzzy system with Gaussian memberships ``mu_k`` (same centres/width),  yes
           product inference and centre-average defuzzification: the basis is
           the normalised membership vector ``mu_k / sum_j mu_j``
========== ===================================================================== ===========

With one input per axis the product inference of a fuzzy system is the membership itself,
and centre-average defuzzification ``y = sum_k theta_k mu_k / sum_k mu_k`` is linear in the
rule consequents ``theta_k``: the regressor is the normalised membership vector (Wang's
fuzzy basis functions). The default width of the Gaussians is the centre spacing
``1 / (n_terms - 1)``.

Use :func:`make_approximator` (by name) or :func:`approximator_from_settings` (from a
scenario's ``[approximator]`` section); :data:`APPROXIMATORS` maps names to classes.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.approximation.qbss import QBSSBasis
from qbss_pin.errors import ParameterError
from qbss_pin.utils.arguments import checked_arguments

__all__ = [
    "APPROXIMATORS",
    "APPROXIMATOR_NAMES",
    "Approximator",
    "BernsteinBasis",
    "ChebyshevBasis",
    "FourierBasis",
    "FuzzyBasis",
    "GaussianRBFBasis",
    "LegendreBasis",
    "QBSSBasis",
    "approximator_from_settings",
    "make_approximator",
]

FloatArray = NDArray[np.float64]


class Approximator(abc.ABC):
    """Interface of a basis ``xi_0(s), ..., xi_{n-1}(s)`` on ``s`` in ``[0, 1]``.

    Subclasses implement :meth:`values_and_derivatives`; :meth:`values` and
    :meth:`derivatives` default to it. :class:`~qbss_pin.approximation.qbss.QBSSBasis` is
    registered as a virtual subclass (it has the same methods).

    Attributes:
        name: Registry name (``"fourier"``, ...).
        n_terms: Number of basis functions per input.
        params: The parameters that define the basis (for tables and reports).

    Examples:
        >>> import numpy as np
        >>> import qbss_pin as qp
        >>> class Monomials(qp.Approximator):
        ...     # 1, s, s^2, ...: a user's basis needs only values_and_derivatives.
        ...
        ...     name = "monomials"
        ...
        ...     def __init__(self, n_terms=3):
        ...         self.n_terms = n_terms
        ...
        ...     def values_and_derivatives(self, s):
        ...         s = np.asarray(s, dtype=float)[..., None]
        ...         k = np.arange(self.n_terms)
        ...         return s**k, k * s ** np.maximum(k - 1, 0)
        >>> basis = Monomials()
        >>> basis, basis.values(0.5).tolist(), basis.derivatives(0.5).tolist()
        (Monomials(n_terms=3), [1.0, 0.5, 0.25], [0.0, 1.0, 1.0])
        >>> qp.Regressor(basis).size  # three axes; ready for a controller
        9
        >>> isinstance(qp.QBSSBasis(), qp.Approximator)  # the paper's basis has the interface
        True
    """

    name: str = "approximator"
    n_terms: int

    @property
    def params(self) -> dict[str, Any]:
        """Defining parameters, as plain numbers."""
        return {"n_terms": self.n_terms}

    @abc.abstractmethod
    def values_and_derivatives(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Basis values and exact derivatives ``d xi_k / ds``.

        Args:
            s: Dimensionless input(s), any shape; domain ``[0, 1]``.

        Returns:
            ``(values, derivatives)``, float64 arrays of shape ``s.shape + (n_terms,)``
            (derivatives per unit of ``s``).
        """

    def values(self, s: ArrayLike) -> FloatArray:
        """Basis values ``xi_k(s)``, shape ``s.shape + (n_terms,)`` (dimensionless)."""
        return self.values_and_derivatives(s)[0]

    def derivatives(self, s: ArrayLike) -> FloatArray:
        """Exact derivatives ``d xi_k / ds``, shape ``s.shape + (n_terms,)``."""
        return self.values_and_derivatives(s)[1]

    def __repr__(self) -> str:
        """``ClassName(param=value, ...)``."""
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"


Approximator.register(QBSSBasis)


def _require_terms(n_terms: Any, minimum: int, name: str = "n_terms") -> int:
    """``n_terms`` as an int ``>= minimum``, else :class:`ParameterError`."""
    if isinstance(n_terms, bool) or not isinstance(n_terms, (int, np.integer)):
        raise ParameterError(
            f"{name} = {n_terms!r} has the wrong type: {name} must be an integer >= {minimum}"
        )
    if n_terms < minimum:
        raise ParameterError(f"{name} = {n_terms!r} is out of range: {name} must be >= {minimum}")
    return int(n_terms)


def _require_width(width: Any, default: float) -> float:
    """``width`` as a finite float > 0 (``None``: ``default``), else :class:`ParameterError`."""
    if width is None:
        return default
    if isinstance(width, bool) or not isinstance(width, (int, float, np.floating, np.integer)):
        raise ParameterError(
            f"width = {width!r} has the wrong type: width must be a finite number > 0"
        )
    w = float(width)
    if not (math.isfinite(w) and w > 0.0):
        raise ParameterError(f"width = {width!r} is out of range: width must be finite and > 0")
    return w


class BernsteinBasis(Approximator):
    """Classical Bernstein polynomials ``C(m, k) s^k (1 - s)^(m - k)``, ``k = 0..m``.

    The q-BSS basis at ``q = 1``, ``p = 0``, ``alpha = beta = 0`` (evaluated by
    :class:`~qbss_pin.approximation.qbss.QBSSBasis`). Nonnegative on ``[0, 1]``, sums to 1, and
    reproduces linear functions: ``sum_k (k / m) xi_k(s) = s``.

    Args:
        degree: Polynomial degree ``m >= 1``; ``n_terms = m + 1``.

    Attributes:
        nodes: ``k / m``, ``k = 0..m`` (the sampling nodes of the operator).

    Raises:
        ParameterError: ``degree`` is not an integer ``>= 1``.
    """

    name = "bernstein"

    def __init__(self, degree: int = 10) -> None:
        self.degree = _require_terms(degree, 1, "degree")
        self._basis = QBSSBasis(N=self.degree, p=0, alpha=0.0, beta=0.0, q=1.0)
        self.n_terms = self.degree + 1
        self.nodes = self._basis.nodes

    @property
    def params(self) -> dict[str, Any]:
        """``{"degree": m}``."""
        return {"degree": self.degree}

    def values(self, s: ArrayLike) -> FloatArray:
        """Bernstein polynomials at ``s`` (see :meth:`QBSSBasis.values`)."""
        return self._basis.values(s)

    def values_and_derivatives(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Values and exact derivatives (see :meth:`QBSSBasis.values_and_derivatives`)."""
        return self._basis.values_and_derivatives(s)

    def values_and_derivatives_at(self, s: float) -> tuple[FloatArray, FloatArray]:
        """At one scalar ``s``, compiled (see :meth:`QBSSBasis.values_and_derivatives_at`)."""
        return self._basis.values_and_derivatives_at(s)


class FourierBasis(Approximator):
    """Truncated Fourier series on ``[0, 1]``: ``1, cos 2 pi s, sin 2 pi s, cos 4 pi s, ...``.

    Term ``0`` is 1; term ``2 k - 1`` is ``cos(2 pi k s)`` and term ``2 k`` is
    ``sin(2 pi k s)``, ``k = 1, 2, ...``, cut after ``n_terms`` (an odd ``n_terms = 2 K + 1``
    is the complete series up to harmonic ``K``). Orthogonal on ``[0, 1]`` with unit weight
    (``int xi_j xi_k ds`` is 1 for ``j = k = 0``, 1/2 on the rest of the diagonal).

    Args:
        n_terms: Number of terms ``>= 1``.

    Raises:
        ParameterError: ``n_terms`` is not an integer ``>= 1``.
    """

    name = "fourier"

    def __init__(self, n_terms: int = 11) -> None:
        self.n_terms = _require_terms(n_terms, 1)
        j = np.arange(self.n_terms)
        harmonic = (j + 1) // 2
        self._omega = 2.0 * math.pi * harmonic.astype(np.float64)  # [rad per unit s]
        self._is_sin = (j % 2 == 0) & (j > 0)

    def values_and_derivatives(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Values and exact derivatives (``d cos(w s)/ds = -w sin(w s)``, ...)."""
        phase = np.asarray(s, dtype=np.float64)[..., None] * self._omega
        c, sn = np.cos(phase), np.sin(phase)
        values = np.where(self._is_sin, sn, c)
        derivs = np.where(self._is_sin, self._omega * c, -self._omega * sn)
        return values, derivs


class _ShiftedPolynomial(Approximator):
    """A shifted polynomial family ``p_k(2 s - 1)`` evaluated by a three-term recurrence.

    Subclasses give ``_next``: the values and ``x``-derivatives of degree ``k + 1`` from those
    of degrees ``k`` and ``k - 1`` (``p_0 = 1``, ``p_1 = x``).
    """

    def __init__(self, n_terms: int = 11) -> None:
        self.n_terms = _require_terms(n_terms, 1)

    def _next(
        self, k: int, x: FloatArray, values: FloatArray, dx: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Value and ``x``-derivative of degree ``k + 1``."""
        raise NotImplementedError

    def values_and_derivatives(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Values and exact derivatives ``d p_k(2 s - 1) / ds``."""
        x = 2.0 * np.asarray(s, dtype=np.float64) - 1.0
        n = self.n_terms
        values = np.empty((*x.shape, n))
        dx = np.empty((*x.shape, n))
        values[..., 0] = 1.0
        dx[..., 0] = 0.0
        if n > 1:
            values[..., 1] = x
            dx[..., 1] = 1.0
        for k in range(1, n - 1):
            values[..., k + 1], dx[..., k + 1] = self._next(k, x, values, dx)
        return values, 2.0 * dx


class LegendreBasis(_ShiftedPolynomial):
    """Shifted Legendre polynomials ``P_k(2 s - 1)``, ``k = 0..n_terms-1``.

    Evaluated by the three-term recurrence ``(k + 1) P_{k+1} = (2 k + 1) x P_k - k P_{k-1}``
    and ``P'_{k+1} = P'_{k-1} + (2 k + 1) P_k`` (exact derivatives, times 2 for ``d/ds``).
    Orthogonal on ``[0, 1]`` with unit weight: ``int P_j P_k ds = delta_jk / (2 k + 1)``.

    Args:
        n_terms: Number of terms ``>= 1`` (degree ``n_terms - 1``).

    Raises:
        ParameterError: ``n_terms`` is not an integer ``>= 1``.
    """

    name = "legendre"

    def _next(
        self, k: int, x: FloatArray, values: FloatArray, dx: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        value = ((2 * k + 1) * x * values[..., k] - k * values[..., k - 1]) / (k + 1)
        return value, dx[..., k - 1] + (2 * k + 1) * values[..., k]


class ChebyshevBasis(_ShiftedPolynomial):
    """Shifted Chebyshev polynomials of the first kind ``T_k(2 s - 1)``, ``k < n_terms``.

    Recurrence ``T_{k+1} = 2 x T_k - T_{k-1}``, ``T'_{k+1} = 2 T_k + 2 x T'_k - T'_{k-1}``
    (exact derivatives, times 2 for ``d/ds``). Orthogonal on ``[0, 1]`` with the weight
    ``1 / sqrt(s (1 - s))``: ``int T_j T_k w ds`` is ``pi`` for ``j = k = 0`` and ``pi / 2``
    on the rest of the diagonal.

    Args:
        n_terms: Number of terms ``>= 1`` (degree ``n_terms - 1``).

    Raises:
        ParameterError: ``n_terms`` is not an integer ``>= 1``.
    """

    name = "chebyshev"

    def _next(
        self, k: int, x: FloatArray, values: FloatArray, dx: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        value = 2.0 * x * values[..., k] - values[..., k - 1]
        return value, 2.0 * values[..., k] + 2.0 * x * dx[..., k] - dx[..., k - 1]


class _GaussianCentres(Approximator):
    """Shared set-up of the Gaussian bases: centres ``linspace(0, 1, n)`` and width ``w``."""

    def __init__(self, n_terms: int = 11, width: float | None = None) -> None:
        self.n_terms = _require_terms(n_terms, 2)
        self.centres: FloatArray = np.linspace(0.0, 1.0, self.n_terms)
        self.centres.setflags(write=False)
        self.width = _require_width(width, 1.0 / (self.n_terms - 1))

    @property
    def params(self) -> dict[str, Any]:
        """``{"n_terms": n, "width": w}``."""
        return {"n_terms": self.n_terms, "width": self.width}

    def _exponent(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``-(s - c_k)^2 / (2 w^2)`` and its derivative ``-(s - c_k) / w^2``."""
        d = np.asarray(s, dtype=np.float64)[..., None] - self.centres
        w2 = self.width * self.width
        return -0.5 * d * d / w2, -d / w2


class GaussianRBFBasis(_GaussianCentres):
    """Gaussian radial basis network (not normalised): ``exp(-(s - c_k)^2 / (2 w^2))``.

    Centres ``c_k = k / (n_terms - 1)``; width ``w`` (default the centre spacing).

    Args:
        n_terms: Number of neurons ``>= 2``.
        width: Standard deviation ``w`` of the Gaussians (units of ``s``), finite ``> 0``;
            ``None``: ``1 / (n_terms - 1)``.

    Raises:
        ParameterError: ``n_terms`` is not an integer ``>= 2``, or ``width`` is not a
            finite number ``> 0``.
    """

    name = "rbf"

    def values_and_derivatives(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Values and exact derivatives ``-(s - c_k) / w^2 phi_k``."""
        exponent, d_exponent = self._exponent(s)
        values = np.exp(exponent)
        return values, d_exponent * values


class FuzzyBasis(_GaussianCentres):
    """Fuzzy basis functions: normalised Gaussian memberships ``mu_k / sum_j mu_j``.

    A fuzzy system with Gaussian memberships ``mu_k(s) = exp(-(s - c_k)^2 / (2 w^2))`` (rule
    ``k``: IF s is A_k THEN y is theta_k), product inference and centre-average
    defuzzification gives ``y = sum_k theta_k xi_k(s)`` with these ``xi_k``. They are
    positive and sum to 1 (partition of unity). Evaluated as a softmax (the largest
    exponent subtracted), so no underflow on or off ``[0, 1]``.

    Args:
        n_terms: Number of rules ``>= 2``.
        width: Standard deviation ``w`` of the memberships (units of ``s``), finite ``> 0``;
            ``None``: ``1 / (n_terms - 1)``.

    Raises:
        ParameterError: ``n_terms`` is not an integer ``>= 2``, or ``width`` is not a
            finite number ``> 0``.
    """

    name = "fuzzy"

    def values_and_derivatives(self, s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Values and exact derivatives ``xi_k (d_k - sum_j xi_j d_j)``, ``d_k = -(s-c_k)/w^2``."""
        exponent, d_exponent = self._exponent(s)
        exponent -= exponent.max(axis=-1, keepdims=True)
        values = np.exp(exponent)
        values /= values.sum(axis=-1, keepdims=True)
        mean = np.sum(values * d_exponent, axis=-1, keepdims=True)
        return values, values * (d_exponent - mean)


#: Approximator classes by registry name.
APPROXIMATORS: dict[str, type] = {
    "qbss": QBSSBasis,
    "bernstein": BernsteinBasis,
    "fourier": FourierBasis,
    "legendre": LegendreBasis,
    "chebyshev": ChebyshevBasis,
    "rbf": GaussianRBFBasis,
    "fuzzy": FuzzyBasis,
}
#: Registry names, in table order.
APPROXIMATOR_NAMES: tuple[str, ...] = tuple(APPROXIMATORS)

#: Parameters :func:`make_approximator` accepts per approximator (besides ``n_terms``).
_PARAMS: dict[str, tuple[str, ...]] = {
    "qbss": ("N", "p", "alpha", "beta", "q"),
    "bernstein": (),
    "fourier": (),
    "legendre": (),
    "chebyshev": (),
    "rbf": ("width",),
    "fuzzy": ("width",),
}


@checked_arguments
def make_approximator(name: str, n_terms: int | None = None, **params: Any) -> Any:
    """Build an approximator by registry name.

    Args:
        name: One of :data:`APPROXIMATOR_NAMES`.
        n_terms: Terms per input. For ``qbss`` it sets ``N = n_terms - p - 1`` unless ``N``
            is given (then it must agree with ``N + p + 1``); for ``bernstein`` the degree
            is ``n_terms - 1``. Default 11.
        **params: ``qbss``: ``N``, ``p``, ``alpha``, ``beta``, ``q``; ``rbf`` and
            ``fuzzy``: ``width`` (``None`` for the default).

    Returns:
        The approximator (an :class:`Approximator`).

    Raises:
        ParameterError: Unknown name, a parameter the approximator does not take, or an
            invalid value (the message names the parameter and the valid range).

    Examples:
        >>> import qbss_pin as qp
        >>> fourier = qp.make_approximator("fourier", n_terms=5)
        >>> fourier  # 1, cos 2 pi s, sin 2 pi s, cos 4 pi s, sin 4 pi s
        FourierBasis(n_terms=5)
        >>> fourier.values(0.1).round(6).tolist()  # s dimensionless
        [1.0, 0.809017, 0.587785, 0.309017, 0.951057]
        >>> qp.make_approximator("qbss", n_terms=8, p=2)  # N = n_terms - p - 1
        QBSSBasis(N=5, p=2, alpha=0.0, beta=0.0, q=0.9)
    """
    if name not in APPROXIMATORS:
        raise ParameterError(
            f"approximator = {name!r} is unknown; valid approximators: "
            f"{', '.join(APPROXIMATOR_NAMES)}"
        )
    unknown = sorted(set(params) - set(_PARAMS[name]))
    if unknown:
        valid = ", ".join(("n_terms", *_PARAMS[name]))
        raise ParameterError(
            f"{name} approximator: unknown parameter(s) {', '.join(unknown)}; valid: {valid}"
        )
    if name == "qbss":
        p = params.get("p", 0)
        if "N" not in params:
            n = 11 if n_terms is None else _require_terms(n_terms, 1)
            if isinstance(p, int) and not isinstance(p, bool) and n - p - 1 < 1:
                raise ParameterError(
                    f"n_terms = {n} is out of range for the qbss approximator with p = {p}: "
                    f"n_terms must be >= p + 2 = {p + 2} (N = n_terms - p - 1 >= 1)"
                )
            params = {**params, "N": n - p - 1 if isinstance(p, int) else n - 1}
        basis = QBSSBasis(**params)
        if n_terms is not None and basis.n_terms != n_terms:
            raise ParameterError(
                f"n_terms = {n_terms!r} disagrees with N + p + 1 = {basis.n_terms} of the "
                "qbss approximator; give one of them"
            )
        return basis
    n = 11 if n_terms is None else n_terms
    if name == "bernstein":
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise ParameterError(
                f"n_terms = {n!r} is out of range for the bernstein approximator: n_terms must "
                "be an integer >= 2 (degree n_terms - 1 >= 1)"
            )
        return BernsteinBasis(int(n) - 1)
    return APPROXIMATORS[name](n, **params)


def approximator_from_settings(settings: Any) -> Any:
    """Build the approximator of a scenario's ``[approximator]`` section.

    Args:
        settings: An :class:`~qbss_pin.studies.scenario.ApproximatorSettings` (``name``; ``N``,
            ``p``, ``alpha``, ``beta``, ``q`` for ``qbss``; ``n_terms`` for the others;
            ``width`` for ``rbf`` and ``fuzzy``).

    Returns:
        The approximator.

    Raises:
        ParameterError: As :func:`make_approximator`.
    """
    a = settings
    if a.name == "qbss":
        return QBSSBasis(N=a.N, p=a.p, alpha=a.alpha, beta=a.beta, q=a.q)
    extra: Mapping[str, Any] = {"width": a.width} if a.name in ("rbf", "fuzzy") else {}
    return make_approximator(a.name, a.n_terms, **extra)


def gram_matrix(basis: Any, n_points: int = 400) -> FloatArray:
    """Gram matrix ``G_jk = int_0^1 xi_j(s) xi_k(s) ds`` by Gauss-Legendre quadrature.

    Args:
        basis: An approximator.
        n_points: Quadrature points (exact for polynomial bases up to degree
            ``2 n_points - 1``).

    Returns:
        ``(n_terms, n_terms)`` symmetric matrix (dimensionless).
    """
    x, w = np.polynomial.legendre.leggauss(n_points)
    s = 0.5 * (x + 1.0)
    xi = basis.values(s)
    return (xi * (0.5 * w)[:, None]).T @ xi
