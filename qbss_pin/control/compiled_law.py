"""What a shipped controller hands the engine to run its law on the compiled fast path.

The engine's general path calls a controller's :meth:`~qbss_pin.control.controller.
Controller.evaluate` at every right-hand side. The controllers shipped with the package also
describe their law as a :class:`CompiledLaw`: a law kernel of :mod:`qbss_pin.control.kernels`
and its workspace, which the engine runs between the plant's mechanics and the voltage map
(17) in one compiled call (:mod:`qbss_pin.simulation.kernels.loop`), bit for bit the same
numbers as ``evaluate``. A controller written by a user never needs one: the default
:meth:`~qbss_pin.control.controller.Controller._loop_law` returns ``None`` and the engine takes
the general path.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from qbss_pin.approximation.qbss import QBSSBasis
from qbss_pin.approximation.regressor import Regressor
from qbss_pin.control.kernels import (
    figure_eight_into,
    qbss_regressor_into,
    qbss_time_regressor_into,
)
from qbss_pin.control.trajectories import Lemniscate, PaperPrintedPath
from qbss_pin.utils.overrides import uses_definitions_of

Array = NDArray[np.float64]


class CompiledLaw(NamedTuple):
    """A shipped controller's law in the form the engine runs inside one compiled call.

    Attributes:
        law: A law kernel of :mod:`qbss_pin.control.kernels`,
            ``law(Y, F_I, workspace, dz) -> (u, F_Ic)``: writes the controller's ``dz/dt``
            into ``dz`` and returns the task-space input ``u`` (3,) and the internal-force
            command ``F_Ic`` (6,) [N, N, N m] that the voltage map (17) takes. ``Y`` is the
            loop state ``[y (12), z]``, ``F_I`` the internal force (6,) [N, N, N m]. The
            engine runs the law between the plant's mechanics and the voltage map when it
            knows the kernel (:data:`qbss_pin.simulation.kernels.loop.RATES`).
        workspace: The law's parameters and time-dependent values, read when the run
            starts; the engine passes it to ``law``.
        at_time: Writes the values that depend on time only (reference, regressor) for
            ``t`` [s] into ``workspace``; the engine calls it at each new time.
        signals: ``signals(t, Y)``: the controller's recorded signals (what its
            ``evaluate_recorded`` returns) after a ``law`` call at ``(t, Y)``, from the
            law's outputs in ``workspace`` (arrays may be views of it: the engine copies
            them). ``None`` when the controller records through its own methods (a subclass
            overrides them); the engine then records through ``evaluate_recorded``.
        reference: A (3, 3) view of ``workspace`` whose rows are the controller's
            ``reference(t)`` (``x_d``, ``xd_d``, ``xdd_d``) at the last ``at_time``, which a
            recorded sample reads; ``None``: the engine calls ``reference(t)``.
    """

    law: Callable[..., tuple[Array, Array]]
    workspace: Array
    at_time: Callable[[float], None]
    signals: Callable[[float, Array], dict[str, Array]] | None = None
    reference: Array | None = None


def reference_writer(controller: object, rows: Array) -> Callable[[float], None]:
    """``at_time``'s first part: ``write(t)``, ``controller.reference(t)`` into ``rows`` (3, 3).

    ``rows`` are ``x_d``, ``xd_d``, ``xdd_d`` (the law workspace's reference view, the
    :attr:`CompiledLaw.reference` of the law). ``write`` goes straight through the trajectory's
    ``write_into`` (the shipped paths have one) when the controller's ``reference`` is the
    base one, ``trajectory.evaluate(t)`` (the caller checks); otherwise through ``reference``.
    """
    trajectory = getattr(controller, "trajectory", None)
    if type(trajectory) in (Lemniscate, PaperPrintedPath) and "write_into" not in vars(trajectory):
        # the shipped paths (85): the kernel their write_into calls, its arguments bound
        printed = type(trajectory) is PaperPrintedPath
        phase, (cx, cy), (ax, ay) = trajectory.phase, trajectory.center, trajectory.amplitude
        return lambda t: figure_eight_into(float(t), phase, printed, cx, cy, ax, ay, rows)
    into = getattr(trajectory, "write_into", None)
    if into is not None:
        return lambda t: into(t, rows)
    reference = controller.reference  # type: ignore[attr-defined]

    def write(t: float) -> None:
        x_d, xd_d, xdd_d = reference(t)
        rows[0], rows[1], rows[2] = x_d, xd_d, xdd_d

    return write


def regressor_writer(regressor: object) -> Callable[[float, Array, Array], None]:
    """``at_time``'s second part: ``write(t, Z, Z_dot)``, the regressor at ``t`` into them.

    The regressor's ``write_into`` when it is a :class:`~qbss_pin.approximation.regressor.Regressor`
    with
    its own ``evaluate`` (whose time and phase inputs are ``write_into``); otherwise through
    ``evaluate(t, 0, 0)``. For the time and phase inputs (the compiled laws' domain).
    """
    if uses_definitions_of(regressor, Regressor, ("evaluate", "write_into", "_time_input")):
        basis = regressor.basis  # type: ignore[attr-defined]
        if (
            type(basis) is QBSSBasis
            and uses_definitions_of(basis, QBSSBasis, ("values_and_derivatives_at",))
            and basis.coefficients.shape == (regressor.n_terms,)  # type: ignore[attr-defined]
        ):  # write_into's two compiled calls in one, its Python layers left out
            time_input = regressor._time_input  # type: ignore[attr-defined]
            values, derivs = np.empty(regressor.n_terms), np.empty(regressor.n_terms)  # type: ignore[attr-defined]
            q_pow, one_minus_q_pow = basis._q_pow, basis._one_minus_q_pow
            coefficients = basis.coefficients

            def write_qbss(t: float, Z: Array, Z_dot: Array) -> None:
                s, s_dot = time_input(t)
                qbss_regressor_into(float(s), float(s_dot), q_pow, one_minus_q_pow,
                                    coefficients, values, derivs, Z, Z_dot)  # fmt: skip

            if regressor.basis_input != "time":  # type: ignore[attr-defined]
                return write_qbss
            time_scale = float(regressor.time_scale)  # type: ignore[attr-defined]

            def write_time(t: float, Z: Array, Z_dot: Array) -> None:
                # s = t / T_f within [0, 1] in the kernel; _time_input at and past the ends
                at = (float(t), time_scale, q_pow, one_minus_q_pow, coefficients, values, derivs)
                if not qbss_time_regressor_into(*at, Z, Z_dot):
                    write_qbss(t, Z, Z_dot)

            return write_time
        return regressor.write_into  # type: ignore[attr-defined]
    zeros = np.zeros(3)

    def write(t: float, Z: Array, Z_dot: Array) -> None:
        Z[:], Z_dot[:] = regressor.evaluate(t, zeros, zeros)  # type: ignore[attr-defined]

    return write
