"""The simulation engine: plant + controller in continuous time or as a sampled-data loop.

Continuous time (the paper's setting): the controller sits inside the ODE right-hand side and
its states are integrated with the plant's. The internal-force loop makes the system stiff
(eigenvalues near -5e5 1/s with ``K_I = 100``, DESIGN section 9), so the default solver is
SciPy's implicit BDF, fed a structured Jacobian: finite differences over the 6 pose and twist
states (each a full right-hand side); the 6 current columns exact for the plant (the currents
enter only through ``tau = K_t I`` and ``-R I / L``, linearly) with the controller differenced
in its readings of the currents and wrist forces; and the controller states only through the
controller (the plant depends on them only through the voltages, and
``dI/dt = (v - R I - K_e qd) / L`` is linear in ``v``), or the controller's own analytic
Jacobian when it has one. ``BDF`` is :class:`~qbss_pin.simulation.bdf.CompiledBDF`, SciPy's BDF with
its step arithmetic compiled (same algorithm, agrees to rounding); ``scipy-BDF`` is SciPy's
own class.

Sampled data (what a real robot runs): the controller runs at a fixed rate with a zero-order
hold on the voltages; its states advance by forward Euler once per sample; the plant is
integrated between samples by fixed-step RK4 with steps of at most ``substep`` (the plant
alone has eigenvalues of a few hundred 1/s, well inside RK4's stability region). Before the
run, the one-sample map of the whole loop is linearised at the initial state; a spectral
radius above 1 means the gains are unstable at this rate, and the run says so up front.

Either way the run is stepped by hand, so that a failure (NaN, divergence, loss of loop
closure, singular arm) stops it with a specific :class:`~qbss_pin.errors.SimulationError`
that says what and when, and carries the partial :class:`~qbss_pin.simulation.result.SimulationResult`.
"""

from __future__ import annotations

import math
import os
import sys
import time as _time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import integrate

from qbss_pin.control.compiled_law import CompiledLaw
from qbss_pin.control.controller import Controller
from qbss_pin.errors import (
    DivergenceError,
    IntegrationError,
    LoopClosureError,
    NonFiniteStateError,
    ParameterError,
    QbssPinError,
    SimulationError,
    SingularConfigurationError,
    SingularityError,
    UnreachablePoseError,
)
from qbss_pin.model.kernels import condition_numbers
from qbss_pin.plant.cooperative_plant import (
    CURRENT,
    N_STATES,
    POSE,
    TWIST,
    CooperativePlant,
    Measurements,
    _mechanics_buffers,
)
from qbss_pin.simulation.bdf import CompiledBDF
from qbss_pin.simulation.kernels.loop import (
    APPLIED,
    COMMANDS,
    MECHANICS,
    RATES,
    TAU_D,
    loop_rate_into,
    plant_workspace,
)
from qbss_pin.simulation.kernels.stepping import (
    all_finite,
    axpy,
    euler_state,
    rk4_combine,
    state_extremes,
)
from qbss_pin.simulation.record_table import RecordTable
from qbss_pin.simulation.result import SimulationResult, package_versions
from qbss_pin.utils.overrides import uses_definitions_of

Array = NDArray[np.float64]

#: Continuous-mode solvers: ``BDF`` is qbss_pin's compiled port of SciPy's BDF, the others
#: are SciPy's classes (``scipy-BDF`` its BDF).
_METHODS = ("BDF", "scipy-BDF", "Radau", "LSODA", "RK45", "DOP853")
_IMPLICIT = ("BDF", "scipy-BDF", "Radau", "LSODA")

#: Growth rate [1/s] of the linearised one-sample map above which the sampled-data loop is
#: reported unstable (an e-fold in 0.1 s). Slower frozen-time growth (neutral adaptive
#: weights, slow modes of the nonlinear loop) is not a sampling problem and is not reported.
UNSTABLE_GROWTH_RATE = 10.0


class SampledDataWarning(UserWarning):
    """The sampled-data loop is predicted to be unstable at the chosen rate."""


class SensorNoiseWarning(UserWarning):
    """Sensor noise in continuous time: correct, but the solver crawls through its jumps."""


class CompiledLawWarning(UserWarning):
    """A controller's compiled right-hand side disagreed with its ``evaluate``; not used."""


_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass(frozen=True)
class DivergenceLimits:
    """Bounds beyond which a run is declared diverged.

    Attributes:
        max_object_speed: Largest object speed [m/s].
        max_angular_rate: Largest object angular rate [rad/s].
        max_current: Largest armature current [A].
        max_condition_number: Largest arm-Jacobian condition number (singularity guard).
        max_closure_residual: Largest loop-closure residual [m or rad].
        max_controller_state: Largest absolute controller state.
    """

    max_object_speed: float = 20.0
    max_angular_rate: float = 50.0
    max_current: float = 1000.0
    max_condition_number: float = 1e4
    max_closure_residual: float = 1e-9
    max_controller_state: float = 1e9


@dataclass(frozen=True)
class SimulationOptions:
    """How to run a simulation.

    Attributes:
        t_final: Horizon [s], > 0.
        mode: ``"continuous"`` or ``"sampled"``.
        rate: Controller rate [Hz] (sampled mode only, required there).
        method: Solver for continuous mode: ``BDF`` (default; SciPy's BDF with compiled
            step arithmetic, :mod:`qbss_pin.simulation.bdf`), ``scipy-BDF`` (SciPy's own), ``Radau``,
            ``LSODA``, or the explicit ``RK45``/``DOP853`` for non-stiff loops.
        rtol: Relative tolerance (continuous mode).
        atol: Absolute tolerance (continuous mode).
        max_step: Largest solver step [s] (continuous mode).
        min_step: Step size [s] below which the continuous-mode solver counts as stalled when
            it stays there for 50 accepted steps in a row (near a workspace boundary the
            steps would otherwise shrink without end); the run then stops with the reason.
        substep: Largest RK4 plant step between samples [s] (sampled mode).
        output_rate: Recording rate [Hz]; in sampled mode every k-th sample is recorded with
            k the nearest integer to ``rate / output_rate`` (at least 1).
        structured_jacobian: Give the implicit solvers the structured Jacobian (else SciPy
            estimates it by finite differences over every state).
        progress: Show a progress bar: ``None`` = only on a terminal and only for runs that
            last more than two seconds.
        limits: Divergence bounds.
    """

    t_final: float = 20.0
    mode: str = "continuous"
    rate: float | None = None
    method: str = "BDF"
    rtol: float = 1e-6
    atol: float = 1e-8
    max_step: float = 0.01
    min_step: float = 1e-10
    substep: float = 1e-3
    output_rate: float = 200.0
    structured_jacobian: bool = True
    progress: bool | None = None
    limits: DivergenceLimits = field(default_factory=DivergenceLimits)

    def __post_init__(self) -> None:
        """Validate the options (one place)."""

        def positive(name: str) -> None:
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (math.isfinite(value) and value > 0)
            ):
                raise ParameterError(
                    f"SimulationOptions.{name} = {value!r}: must be finite and > 0"
                )

        for name in ("t_final", "rtol", "atol", "max_step", "min_step", "substep", "output_rate"):
            positive(name)
        if self.mode not in ("continuous", "sampled"):
            raise ParameterError(
                f"SimulationOptions.mode = {self.mode!r}: valid modes are 'continuous', 'sampled'"
            )
        if self.mode == "sampled":
            if self.rate is None:
                raise ParameterError(
                    "SimulationOptions.rate is missing: sampled-data mode needs the controller "
                    "rate in Hz (e.g. rate=1000)"
                )
            positive("rate")
        if self.method not in _METHODS:
            raise ParameterError(
                f"SimulationOptions.method = {self.method!r}: valid methods are "
                f"{', '.join(_METHODS)}"
            )


class _Loop:
    """Plant + controller as one ODE, with recording and failure checks (internal)."""

    def __init__(self, plant: CooperativePlant, controller: Controller, options: SimulationOptions):
        self.plant = plant
        self.controller = controller
        self.options = options
        self.nz = controller.n_states
        self.n = N_STATES + self.nz
        self.last_failure: tuple[float, QbssPinError] | None = None
        self.last_nonfinite: tuple[float, str] | None = None
        self.smallest_step = math.inf
        self.n_rhs = 0
        self.n_jac = 0
        self.table = RecordTable(self.nz, controller.name, _expected_records(options))
        self._record_buffers = _mechanics_buffers()  # the table copies what it records
        # (t, Y, f) of the first evaluation at each of the last _RECENT_RHS times
        self._recent_rhs: deque[tuple[float, Array, Array]] = deque(maxlen=_RECENT_RHS)
        self._recent_t: float | None = None
        self._motor_table = plant._motor_table
        # the compiled path of the right-hand side (kernels.loop), when it reproduces this one
        law = self._law = self._compiled_law(plant, controller)
        self._law_rate = None if law is None else RATES[law.law]
        self._law_t: float | None = None
        # the first call checks the compiled law against the general path (_first_rate)
        self._rate = None if law is None else self._first_rate
        # the compiled path of a recorded sample, and the last one's (t, Y, dY/dt, v)
        self._record_signals = None if law is None else law.signals
        self._recorded_sample: tuple[float, Array, Array, Array] | None = None
        if law is not None:  # handles of the compiled path, looked up once
            self._law_workspace = law.workspace
            self._plant_workspace = plant_workspace(plant)
            self._scratch = plant._scratch
            self._velocity_block = plant._scratch.velocity.block
            self._chain_inputs = plant._chain_inputs
            ws = self._plant_workspace  # what a recorded sample reads after the rate call
            mechanics = ws[MECHANICS]  # tau, xdd_o, F, F_I
            self._recorded_outputs = (mechanics[6:9], ws[APPLIED], ws[COMMANDS], mechanics[0:6],
                                      ws[TAU_D], mechanics[9:15], mechanics[15:21])  # fmt: skip
            rows = law.reference
            self._law_reference = None if rows is None else (rows[0], rows[1], rows[2])
            self._write_disturbance = _disturbance_writer(plant, ws[TAU_D])
        self._share_samples = options.mode == "sampled"

    @staticmethod
    def _compiled_law(plant: CooperativePlant, controller: Controller) -> CompiledLaw | None:
        """The controller's :class:`CompiledLaw` when it equals the general path here, else None.

        It does when the sensors are ideal (the measurements are the true state), the plant is
        a :class:`CooperativePlant` whose mechanics, measurements, limit and disturbance are
        its own (no subclass overrides them) and the law kernel is one of :data:`RATES`; the
        controller checks its own side.
        """
        names = ("_mechanics", "_measure", "_loop_readings", "_chain_inputs", "saturate",
                 "disturbance_at")  # fmt: skip
        if plant.sensor_noise.enabled or not uses_definitions_of(plant, CooperativePlant, names):
            return None
        get_law = getattr(controller, "_loop_law", None)
        law = get_law() if get_law is not None else None
        return law if law is not None and law.law in RATES else None

    # ------------------------------------------------------------------ one evaluation
    def evaluate(self, t: float, y: Array, z: Array, scratch: bool = False):
        """Mechanics, measurements, commanded and applied voltages at (t, y, z).

        With ``scratch``, the mechanics and measurements live in the plant's scratch
        buffers, valid until the next scratch evaluation (for callers that keep none).
        """
        if scratch:
            mech, meas = self.plant._loop_readings(t, y)
        else:
            mech = self.plant.mechanics(t, y)
            meas = self.plant.measure(t, y, mech)
        v_cmd, dz = self.controller.evaluate(t, z, meas)
        return mech, meas, v_cmd, self.plant.saturate(v_cmd), dz

    def rhs(self, t: float, Y: Array) -> Array:
        """ODE right-hand side of plant + controller; NaN where the plant cannot be evaluated.

        With a :class:`CompiledLaw` (see :meth:`_compiled_law`), one compiled call after the
        Pinocchio calls; otherwise through the plant's and the controller's methods
        (:meth:`_evaluated_rate`). Both give the same numbers, bit for bit.
        """
        self.n_rhs += 1
        rate = self._rate
        if rate is None:
            out = self._evaluated_rate(t, Y)
        else:
            if t != self._law_t:  # values of time only: disturbance, reference, regressor
                self._at_new_time(t)
            try:
                M, h, bias1, bias2 = self._chain_inputs(Y, self._scratch)
            except (UnreachablePoseError, SingularConfigurationError) as exc:
                self.last_failure = (t, exc)
                out = np.full(self.n, np.nan)  # as the general path gives
            else:
                out = np.empty(self.n)
                total = rate(self._velocity_block, M, h, bias1, bias2, Y,
                             self._plant_workspace, self._law_workspace, out)  # fmt: skip
                if not math.isfinite(total):  # the general path names the non-finite quantity
                    out = self._evaluated_rate(t, Y)
        if t != self._recent_t:  # the first evaluation at a new time (see _rhs_at)
            self._recent_t = t
            self._recent_rhs.append((t, Y.copy(), out))
        return out

    def _first_rate(
        self, velocity: Array, M: Array, h: Array, bias1: Array, bias2: Array, Y: Array,
        plant_ws: Array, law_ws: Array, out: Array,
    ) -> float:  # fmt: skip
        """The law's ``rate``, checked once against :meth:`_evaluated_rate` at this state.

        They must agree bit for bit. Numba's cache does not notice when a kernel that a
        cached kernel calls changes in another file, so a stale ``__pycache__`` could give
        a compiled law with old physics; then this run takes the general path and says so.
        """
        rate = self._law_rate
        total = rate(velocity, M, h, bias1, bias2, Y, plant_ws, law_ws, out)
        t = self._law_t
        reference = self._evaluated_rate(t, Y)
        if np.array_equal(out, reference, equal_nan=True):
            self._rate = rate
            return total
        self._rate = None
        difference = float(np.nanmax(np.abs(out - reference), initial=0.0))
        warnings.warn(
            f"the compiled right-hand side of controller {self.controller.name!r} differs from "
            f"its evaluate() at t = {t:.6g} s (largest difference {difference:.3g}); this run "
            f"uses evaluate(). A stale Numba cache is the likely cause: delete the "
            f"__pycache__ folders of qbss_pin ({_PACKAGE_DIR}) and run again.",
            CompiledLawWarning,
            stacklevel=2,
        )
        out[:] = reference
        return float(reference.sum())

    def compiled_sample(self, t: float, Y: Array) -> tuple[Array, Array, Array] | None:
        """``(k1, v, dz)`` of a controller sample at ``(t, Y)`` through the compiled law.

        ``k1`` is the plant's ``dy/dt`` (12,), ``v`` the applied voltages (6,) [V] that the
        zero-order hold keeps over the sample, ``dz`` the controller's rate: bit for bit
        what the general path gives (``tests/test_loop_kernel.py``). None when this run has
        no compiled law (or dropped it at its first-call check), or when the rate is not
        finite: the general path then names the quantity. Raises as :meth:`evaluate` does
        at an unreachable or singular pose.

        A sample that was just recorded (:meth:`record` at this ``t`` and this very array
        ``Y``, which the engine does not change) takes the record's evaluation.
        """
        recorded, self._recorded_sample = self._recorded_sample, None
        if recorded is not None and recorded[0] == t and recorded[1] is Y:
            out, applied = recorded[2], recorded[3]
            return out[:N_STATES], applied, out[N_STATES:]
        out = self._compiled_rate(t, Y)
        if out is None:
            return None
        return out[:N_STATES], self._plant_workspace[APPLIED].copy(), out[N_STATES:]

    def _compiled_rate(self, t: float, Y: Array) -> Array | None:
        """``dY/dt`` at ``(t, Y)`` through the compiled law, its outputs left in the workspaces.

        None when this run has no compiled law (or dropped it at its first-call check), or
        when the rate is not finite. Raises ``UnreachablePoseError`` or
        ``SingularConfigurationError`` as the plant does. (:meth:`rhs` keeps its own copy of
        these lines: it is the solver's hot path, and it handles those errors otherwise.)
        """
        rate = self._rate
        if rate is None:
            return None
        if t != self._law_t:
            self._at_new_time(t)
        M, h, bias1, bias2 = self._chain_inputs(Y, self._scratch)
        out = np.empty(self.n)
        total = rate(self._velocity_block, M, h, bias1, bias2, Y, self._plant_workspace,
                     self._law_workspace, out)  # fmt: skip
        if self._rate is None or not math.isfinite(total):
            return None
        return out

    def _at_new_time(self, t: float) -> None:
        """Write the values of time only into the compiled path's workspaces."""
        self._write_disturbance(t)
        self._law.at_time(t)
        self._law_t = t

    def _evaluated_rate(self, t: float, Y: Array) -> Array:
        """The right-hand side through the plant's and the controller's methods."""
        y, z = Y[:N_STATES], Y[N_STATES:]
        try:
            mech, _, _, v, dz = self.evaluate(t, y, z, scratch=True)
        except (UnreachablePoseError, SingularConfigurationError) as exc:
            self.last_failure = (t, exc)
            return np.full(self.n, np.nan)
        out = np.empty(self.n)
        if (
            type(v) is np.ndarray
            and type(dz) is np.ndarray
            and v.dtype == np.float64
            and dz.dtype == np.float64
            and v.shape == (6,)
            and dz.shape == (self.nz,)
        ):  # one compiled call assembles [xd_o, xdd_o, dI/dt, dz/dt]
            total = loop_rate_into(y, mech.xdd_o, mech.qd, v, dz, self._motor_table, out)
        else:  # what a controller may also return: lists, other dtypes, a broadcast dz
            out[POSE] = y[TWIST]
            out[TWIST] = mech.xdd_o
            out[CURRENT] = self.plant.current_derivative(y, mech.qd, v)
            out[N_STATES:] = dz
            total = float(out.sum())
        if not math.isfinite(total):
            self.last_nonfinite = (t, _nonfinite_quantity(v, dz, mech.xdd_o, out))
        return out

    def _rhs_at(self, t: float, Y: Array) -> Array:
        """:meth:`rhs` at ``(t, Y)``, reusing a recent evaluation at that very point.

        BDF asks for the Jacobian at ``(t_new, y_predict)`` after a Newton iteration that
        started there: the first evaluation at ``t_new``, which :meth:`rhs` keeps (one copy
        of ``Y`` per new time, not per call; the iterations and the Jacobian's columns repeat
        the time). The right-hand side is a function of ``(t, Y)`` only, so a stored value
        is the one a new evaluation would give, bit for bit; any other point is evaluated.
        """
        for t_k, Y_k, f_k in reversed(self._recent_rhs):
            if t_k == t and np.array_equal(Y_k, Y):
                return f_k.copy()
        return self.rhs(t, Y)

    def jacobian(self, t: float, Y: Array) -> Array:
        """Structured Jacobian of :meth:`rhs` (see the module docstring)."""
        self.n_jac += 1
        n, nz = self.n, self.nz
        f0 = self._rhs_at(t, Y)
        J = np.zeros((n, n))
        eps = math.sqrt(np.finfo(float).eps)
        for k in range(CURRENT.start):  # pose and twist: the whole chain moves
            h = eps * max(abs(Y[k]), 1e-3)
            Yk = Y.copy()
            Yk[k] += h
            J[:, k] = (self.rhs(t, Yk) - f0) / h
        y, z = Y[:N_STATES], Y[N_STATES:]
        try:
            mech = self.plant.mechanics(t, y)
            dxdd_dI, dFI_dI = self.plant.current_sensitivity(y)
        except (UnreachablePoseError, SingularConfigurationError):
            for k in range(CURRENT.start, N_STATES):  # NaN columns, as the solver expects
                h = eps * max(abs(Y[k]), 1e-3)
                Yk = Y.copy()
                Yk[k] += h
                J[:, k] = (self.rhs(t, Yk) - f0) / h
            return J
        meas = self.plant.measure(t, y, mech)
        v0_cmd, dz0 = self.controller.evaluate(t, z, meas)
        limit = self.plant.voltage_limit
        active = np.ones(6) if limit is None else (np.abs(v0_cmd) < limit).astype(float)
        gain = active / self.plant.inductance  # d(dI/dt)/dv
        self._current_columns(t, Y, meas, v0_cmd, dz0, gain, dxdd_dI, dFI_dI, J)
        if nz:
            analytic = self.controller.state_jacobian(t, z, meas)
            if analytic is not None:
                dv_dz, dzdot_dz = analytic
                J[CURRENT, N_STATES:] = gain[:, None] * dv_dz
                J[N_STATES:, N_STATES:] = dzdot_dz
                return J
            for k in range(nz):
                h = eps * max(abs(z[k]), 1e-3)
                zk = z.copy()
                zk[k] += h
                vk, dzk = self.controller.evaluate(t, zk, meas)
                J[CURRENT, N_STATES + k] = gain * (vk - v0_cmd) / h
                J[N_STATES:, N_STATES + k] = (dzk - dz0) / h
        return J

    def _current_columns(
        self,
        t: float,
        Y: Array,
        meas: Measurements,
        v0_cmd: Array,
        dz0: Array,
        gain: Array,
        dxdd_dI: Array,
        dFI_dI: Array,
        J: Array,
    ) -> None:
        """The six current columns of :meth:`jacobian`, without a plant evaluation.

        The currents enter the plant linearly (``tau = K_t I``): ``dxdd_o/dI`` and
        ``dF_I/dI`` are exact (:meth:`CooperativePlant.current_sensitivity`), and
        ``L dI/dt = v - R I - K_e qd`` gives ``-R/L`` on the diagonal. Only the controller,
        which reads the currents and the wrist forces ``F_I``, is differenced: with the
        readings moved as one finite-difference step of the current would move them.
        """
        eps = _SQRT_EPS
        plant = self.plant
        J[TWIST, CURRENT] = dxdd_dI
        diagonal = -plant.resistance / plant.inductance
        z = Y[N_STATES:]
        evaluate = self.controller.evaluate
        t_m, x_o, xd_o, q, qd, F_I, currents0, J_arm = meas
        for j in range(6):
            k = CURRENT.start + j
            J[k, k] = diagonal[j]
            h = eps * max(abs(Y[k]), 1e-3)
            currents = currents0.copy()
            currents[j] += h
            moved = Measurements(t_m, x_o, xd_o, q, qd, F_I + h * dFI_dI[:, j], currents, J_arm)
            vk, dzk = evaluate(t, z, moved)
            J[CURRENT, k] += gain * (vk - v0_cmd) / h
            if self.nz:
                J[N_STATES:, k] = (dzk - dz0) / h

    # ------------------------------------------------------------------ recording
    def record(self, t: float, Y: Array) -> None:
        """Evaluate and store every recorded quantity at (t, Y); check the bounds.

        Through the compiled law when this run has one whose signals it can record
        (:attr:`CompiledLaw.signals`): the same numbers as the controller's and the plant's
        methods give, bit for bit (``tests/test_loop_kernel.py``), for less of the time.
        """
        self.check_state(t, Y)
        if not (self._record_signals is not None and self._compiled_record(t, Y)):
            self._evaluated_record(t, Y)

    def _evaluated_record(self, t: float, Y: Array) -> None:
        """:meth:`record` through the plant's and the controller's methods."""
        y, z = Y[:N_STATES], Y[N_STATES:]
        buffers = self._record_buffers
        try:
            mech = self.plant._mechanics(t, y, buffers)
            meas = self.plant._measure(t, y, mech, buffers.F_I)
            v_cmd, _, signals = self.controller.evaluate_recorded(t, z, meas)
            v = self.plant.saturate(v_cmd)
        except (UnreachablePoseError, SingularConfigurationError) as exc:
            raise _recording_failure(t, exc) from exc
        self._check_condition(t, condition_numbers(mech.J))
        closure = self.plant.cell.closure_residual(mech.q, y[POSE])
        self._check_closure(t, closure)
        # the true internal force (meas.F_I may be noisy); the table copies every value
        self.table.append(t, Y, mech.xdd_o, self.controller.reference(t), mech.q, mech.qd, v,
                          v_cmd, mech.tau, mech.tau_d, mech.F, buffers.F_I, closure,
                          signals)  # fmt: skip

    def _compiled_record(self, t: float, Y: Array) -> bool:
        """:meth:`record` through the compiled law; False (nothing stored) if it cannot.

        It cannot when the law was dropped at its first-call check or when the rate is not
        finite (the general path then records what the methods give). The evaluation is
        kept for the sampled-data loop's next sample at this very ``(t, Y)``
        (:meth:`compiled_sample`).
        """
        try:
            out = self._compiled_rate(t, Y)
        except (UnreachablePoseError, SingularConfigurationError) as exc:
            raise _recording_failure(t, exc) from exc
        if out is None:
            return False
        scratch = self._scratch
        self._check_condition(t, condition_numbers(scratch.velocity.J))
        closure = self.plant.cell.closure_residual(scratch.q, Y[POSE])
        self._check_closure(t, closure)
        xdd, applied, commands, tau, tau_d, F, F_I = self._recorded_outputs
        reference = self._law_reference or self.controller.reference(t)
        self.table._append(t, Y, xdd, reference, scratch.q, scratch.velocity.qd,
                           applied, commands, tau, tau_d, F, F_I, closure,
                           self._record_signals(t, Y))  # fmt: skip
        if self._share_samples:
            self._recorded_sample = (t, Y, out, applied.copy())
        return True

    def _check_closure(self, t: float, closure: float) -> None:
        """Raise LoopClosureError if the loop-closure residual is beyond the limit."""
        bound = self.options.limits.max_closure_residual
        if not closure <= bound:
            raise LoopClosureError(
                f"loop-closure residual {closure:.3g} exceeds {bound:.3g} at t = {t:.6g} s",
                t,
                "closure residual",
            )

    def _check_condition(self, t: float, cond: Array) -> None:
        """Raise SingularityError if an arm Jacobian's condition number is beyond the limit."""
        bound = self.options.limits.max_condition_number
        c1, c2 = cond.tolist()
        if not (c1 <= bound and c2 <= bound):
            arm = int(np.argmax(cond)) + 1
            raise SingularityError(
                f"arm {arm} is near a singular configuration at t = {t:.6g} s: Jacobian "
                f"condition number {np.max(cond):.3g} exceeds {bound:.3g}",
                t,
                f"arm {arm} Jacobian",
            )

    def check_reach(self, t: float, Y: Array) -> None:
        """Raise if the accepted state is out of an arm's reach or near a singularity.

        Called after every accepted solver step: near the workspace boundary an implicit
        solver would otherwise shrink its steps without end before reaching the next
        recorded sample.
        """
        cell = self.plant.cell
        try:
            q = cell.ik(Y[POSE])
        except UnreachablePoseError as exc:
            raise LoopClosureError(
                f"loop closure lost at t = {t:.6g} s: {exc}", t, f"arm {exc.arm} reach"
            ) from exc
        self._check_condition(t, cell.jacobian_condition_numbers(q))

    def check_state(self, t: float, Y: Array) -> None:
        """Raise if the state is non-finite or outside the divergence limits."""
        y = Y[:N_STATES]
        names = (("object pose", POSE), ("object twist", TWIST), ("currents", CURRENT))
        total, speed, angular_rate, current, controller_state = state_extremes(Y)
        if not math.isfinite(total):
            for name, sl in names:
                if not np.all(np.isfinite(y[sl])):
                    raise NonFiniteStateError(
                        f"the {name} became non-finite at t = {t:.6g} s", t, name
                    )
            raise NonFiniteStateError(
                f"the controller state became non-finite at t = {t:.6g} s", t, "controller state"
            )
        limits = self.options.limits
        if (
            speed <= limits.max_object_speed
            and angular_rate <= limits.max_angular_rate
            and current <= limits.max_current
            and controller_state <= limits.max_controller_state
        ):
            return
        checks = (
            (speed, limits.max_object_speed, "object speed", "m/s"),
            (angular_rate, limits.max_angular_rate, "object angular rate", "rad/s"),
            (current, limits.max_current, "currents", "A"),
            (controller_state, limits.max_controller_state, "controller state", ""),
        )
        for value, bound, name, unit in checks:
            if value > bound:
                raise DivergenceError(
                    f"diverged at t = {t:.6g} s: {name} reached {value:.4g} {unit}, beyond the "
                    f"limit {bound:.4g} {unit}".replace("  ", " "),
                    t,
                    name,
                )

    def result(self, metadata: dict[str, Any]) -> SimulationResult:
        """Assemble the recorded samples into a :class:`SimulationResult`."""
        arrays, states, signals = self.table.arrays()
        if len(self.table):
            arrays["q"] = np.unwrap(arrays["q"], axis=0)
        return SimulationResult(
            **arrays, controller_states=states, signals=signals, metadata=metadata
        )


def simulate(
    plant: CooperativePlant,
    controller: Controller,
    y0: Array,
    options: SimulationOptions | None = None,
    metadata: dict[str, Any] | None = None,
) -> SimulationResult:
    """Run ``plant`` under ``controller`` from the plant state ``y0``.

    Args:
        plant: The electrically driven cell.
        controller: The controller (its initial state comes from the first measurements).
        y0: Initial plant state (12,) (see :meth:`CooperativePlant.initial_state`).
        options: How to run (continuous by default).
        metadata: Extra JSON-serialisable metadata stored with the result (e.g. the scenario).

    Returns:
        The recorded run (``metadata["status"] == "completed"``).

    Raises:
        SimulationError: A specific subclass (non-finite state, divergence, loop closure,
            singularity, integrator failure) whose ``.result`` is the partial run, saveable,
            with ``metadata["status"] == "failed"`` and ``metadata["failure"]``.
    """
    options = options or SimulationOptions()
    y0 = np.asarray(y0, dtype=float)
    if y0.shape != (N_STATES,):
        raise ParameterError(f"y0 must be the plant state of shape ({N_STATES},), got {y0.shape}")
    loop = _Loop(plant, controller, options)
    mech0 = plant.mechanics(0.0, y0)
    z0 = np.asarray(controller.initial_state(plant.measure(0.0, y0, mech0)), dtype=float)
    if z0.shape != (loop.nz,):
        raise ParameterError(
            f"controller {controller.name!r} returned an initial state of shape {z0.shape}, "
            f"expected ({loop.nz},)"
        )
    Y0 = np.concatenate([y0, z0])
    meta: dict[str, Any] = {
        "controller": controller.name,
        "mode": options.mode,
        "options": asdict(options),
        "versions": package_versions(),
        "warnings": [],
        **(metadata or {}),
    }
    if options.mode == "sampled":
        assert options.rate is not None
        for message in sampled_data_warnings(plant, controller, Y0, options):
            meta["warnings"].append(message)
            warnings.warn(message, SampledDataWarning, stacklevel=2)
    elif plant.sensor_noise.enabled:
        message = continuous_noise_warning(plant.sensor_noise.rate, options.t_final)
        meta["warnings"].append(message)
        warnings.warn(message, SensorNoiseWarning, stacklevel=2)
    start = _time.perf_counter()
    progress = _Progress(options)
    try:
        if options.mode == "continuous":
            _run_continuous(loop, Y0, options, progress)
        else:
            _run_sampled(loop, Y0, options, progress)
    except SimulationError as exc:
        progress.close()
        meta.update(_finish(loop, start, "failed"))
        meta["failure"] = {
            "kind": exc.kind,
            "message": str(exc),
            "time_s": exc.time,
            "quantity": exc.quantity,
        }
        exc.result = loop.result(meta)
        raise
    progress.close()
    meta.update(_finish(loop, start, "completed"))
    return loop.result(meta)


def _finish(loop: _Loop, start: float, status: str) -> dict[str, Any]:
    return {
        "status": status,
        "wall_time_s": _time.perf_counter() - start,
        "rhs_evaluations": loop.n_rhs,
        "smallest_step_s": loop.smallest_step if math.isfinite(loop.smallest_step) else None,
        "jacobian_evaluations": loop.n_jac,
    }


def _run_continuous(
    loop: _Loop, Y0: Array, options: SimulationOptions, progress: _Progress
) -> None:
    t_final = options.t_final
    grid = np.linspace(0.0, t_final, round(t_final * options.output_rate) + 1)
    solver_class = _solver_class(options.method)
    kwargs: dict[str, Any] = {
        "rtol": options.rtol,
        "atol": options.atol,
        "max_step": options.max_step,
    }
    if options.method in _IMPLICIT and options.structured_jacobian:
        kwargs["jac"] = loop.jacobian
    solver = solver_class(loop.rhs, 0.0, Y0, t_final, **kwargs)
    loop.record(0.0, Y0)
    pending = _PendingRecords(loop)
    failure: SimulationError | None = None
    try:
        _integrate(loop, solver, grid, options, progress, pending)
    except SimulationError as exc:
        failure = exc
    # the samples before the failure first: one of them may fail earlier, and so stop the run
    pending.flush()
    if failure is not None:
        raise failure


class _PendingRecords:
    """Recorded samples of the continuous mode, evaluated in batches of :data:`_BATCH`.

    A record between solver steps costs more than the same record among others: the solver's
    and the record's code and data evict each other from the processor's caches. Taken in
    batches, the records and the steps each run warm (about a tenth of a run; see
    docs/performance.md). The results are the same: each sample is evaluated at its own
    ``(t, Y)``, in order, and a run that fails flushes the batch before it stops, so a failure
    at an earlier sample still stops the run there, with the same partial result.
    """

    def __init__(self, loop: _Loop) -> None:
        self.loop = loop
        self.samples: list[tuple[float, Array]] = []

    def add(self, t: float, Y: Array) -> None:
        """Record ``(t, Y)`` (``Y`` is kept, not copied) with the next batch."""
        self.samples.append((t, Y))
        if len(self.samples) >= _BATCH:
            self.flush()

    def flush(self) -> None:
        """Record the samples of this batch, in order (raises as :meth:`_Loop.record`)."""
        samples, self.samples = self.samples, []
        record = self.loop.record
        for t, Y in samples:
            record(t, Y)


#: Recorded samples per batch in continuous mode (0.5 s of a 200 Hz recording).
_BATCH = 100


def _integrate(
    loop: _Loop,
    solver: integrate.OdeSolver,
    grid: Array,
    options: SimulationOptions,
    progress: _Progress,
    pending: _PendingRecords,
) -> None:
    """Step ``solver`` to its end, checking each step; the output times go to ``pending``."""
    tiny_steps = 0
    next_index = 1
    while solver.status == "running":
        try:
            message = solver.step()
        except (ValueError, ZeroDivisionError, FloatingPointError, np.linalg.LinAlgError) as exc:
            # SciPy's LU refuses NaN Jacobians: report what became non-finite, and when.
            _raise_solver_failure(loop, solver.t, f"{type(exc).__name__}: {exc}")
        if solver.status == "failed":
            _raise_solver_failure(loop, solver.t, message)
        loop.check_state(solver.t, solver.y)
        loop.check_reach(solver.t, solver.y)
        tiny_steps = tiny_steps + 1 if solver.step_size < options.min_step else 0
        if solver.status == "running" and tiny_steps >= _STALLED_STEPS:
            _raise_stalled(loop, solver.t, solver.y, solver.step_size)
        loop.smallest_step = min(loop.smallest_step, solver.step_size or math.inf)
        if next_index < len(grid) and grid[next_index] <= solver.t:
            stop = next_index
            while stop < len(grid) and grid[stop] <= solver.t:
                stop += 1
            times = grid[next_index:stop]
            # one evaluation of the step's interpolant at all its output times, one row each
            dense = solver.dense_output()
            rows = dense.rows(times) if hasattr(dense, "rows") else dense(times).T
            for t_rec, Y_rec in zip(times, rows, strict=True):  # rows: a fresh array
                pending.add(float(t_rec), solver.y.copy() if t_rec == solver.t else Y_rec)
            next_index = stop
        progress.update(solver.t)


_NO_STATES = np.zeros(0)


def _disturbance_writer(plant: CooperativePlant, tau_d: Array) -> Callable[[float], None]:
    """``write(t)``: the plant's disturbance at ``t`` into ``tau_d`` (6,) [N m].

    Straight from the disturbance's ``write_into`` when it has one (the shipped ones do),
    else through :meth:`CooperativePlant.disturbance_at`.
    """
    into = getattr(plant.disturbance, "write_into", None)
    if into is not None:
        return lambda t: into(t, tau_d)

    def write(t: float) -> None:
        tau_d[:] = plant.disturbance_at(t)

    return write


def _recording_failure(
    t: float, exc: UnreachablePoseError | SingularConfigurationError
) -> SimulationError:
    """The run's error for a plant that cannot be evaluated at a recorded sample at ``t``."""
    if isinstance(exc, UnreachablePoseError):
        return LoopClosureError(
            f"loop closure lost at t = {t:.6g} s: {exc}", t, f"arm {exc.arm} reach"
        )
    return SingularityError(
        f"arm {exc.arm} reached a singular configuration at t = {t:.6g} s: {exc}",
        t,
        f"arm {exc.arm} Jacobian",
    )


def _expected_records(options: SimulationOptions) -> int:
    """Rows to reserve: the samples a run of ``options`` records, at most 8192 (it grows)."""
    if options.mode == "continuous" or options.rate is None:
        expected = options.t_final * options.output_rate + 1
    else:
        every = max(1, round(options.rate / options.output_rate))
        expected = options.t_final * options.rate / every + 2
    return int(min(expected, 8192))


def _solver_class(method: str) -> type[integrate.OdeSolver]:
    """The solver class of ``SimulationOptions.method``."""
    if method == "BDF":
        return CompiledBDF
    if method == "scipy-BDF":
        return integrate.BDF
    return getattr(integrate, method)


#: Consecutive accepted steps below ``min_step`` after which the solver counts as stalled.
_STALLED_STEPS = 50


def _raise_stalled(loop: _Loop, t: float, Y: Array, step: float) -> None:
    """Explain a stalled solver: an arm at the edge of its workspace, else the last failure."""
    cell = loop.plant.cell
    cond = cell.jacobian_condition_numbers(cell.ik(Y[POSE]))
    arm = int(np.argmax(cond)) + 1
    stalled = f"the {loop.options.method} solver's steps shrank to {step:.3g} s"
    if np.max(cond) > 100.0:
        raise SingularityError(
            f"arm {arm} is at the edge of its workspace at t = {t:.6g} s (Jacobian condition "
            f"number {np.max(cond):.3g}); {stalled}",
            t,
            f"arm {arm} Jacobian",
        )
    _raise_solver_failure(loop, t, stalled)


def _raise_solver_failure(loop: _Loop, t: float, message: str | None) -> None:
    """Raise the specific error behind a solver failure (the plant's, else the solver's).

    A plant failure or a non-finite derivative met at a trial state counts only if it is
    recent (within ten maximal steps of the failure): the solver recovers from earlier ones.
    """
    window = 10.0 * loop.options.max_step
    stopped = f"the {loop.options.method} solver stopped at t = {t:.6g} s: {message}"
    failure = (
        loop.last_failure if loop.last_failure and t - loop.last_failure[0] <= window else None
    )
    nonfinite = (
        loop.last_nonfinite
        if loop.last_nonfinite and t - loop.last_nonfinite[0] <= window
        else None
    )
    if failure is not None:
        t_fail, exc = failure
        if isinstance(exc, UnreachablePoseError):
            raise LoopClosureError(
                f"loop closure lost near t = {t_fail:.6g} s: {exc} ({stopped})",
                t_fail,
                f"arm {exc.arm} reach",
            )
        raise SingularityError(
            f"singular configuration near t = {t_fail:.6g} s: {exc} ({stopped})",
            t_fail,
            f"arm {exc.arm} Jacobian",
        )
    if nonfinite is not None:
        t_nan, quantity = nonfinite
        raise NonFiniteStateError(
            f"the {quantity} became non-finite at t = {t_nan:.6g} s ({stopped})", t_nan, quantity
        )
    raise IntegrationError(
        f"the {loop.options.method} solver failed at t = {t:.6g} s: {message}", t, "solver"
    )


#: Relative finite-difference step of the structured Jacobian.
_SQRT_EPS = math.sqrt(np.finfo(float).eps)

#: New times whose first right-hand side :meth:`_Loop._rhs_at` remembers.
_RECENT_RHS = 4


def _rk4_plant(
    plant: CooperativePlant, t: float, y: Array, v: Array, h: float, steps: int,
    k1_first: Array | None = None,
) -> Array:  # fmt: skip
    """Integrate the plant with voltages ``v`` held, ``steps`` RK4 steps of ``h`` [s].

    ``k1_first``, when given, is ``dy/dt`` at ``(t, y)`` (the first stage of the first step).
    """
    f = plant.state_derivative
    for step in range(steps):
        k1 = k1_first if step == 0 and k1_first is not None else f(t, y, v)
        k2 = f(t + 0.5 * h, axpy(0.5 * h, k1, y), v)
        k3 = f(t + 0.5 * h, axpy(0.5 * h, k2, y), v)
        k4 = f(t + h, axpy(h, k3, y), v)
        y = rk4_combine(y, h, k1, k2, k3, k4)
        t += h
    return y


def _nonfinite_quantity(v: Array, dz: Array, xdd: Array, out: Array) -> str:
    """Name the first non-finite quantity of one right-hand-side evaluation."""
    if not np.all(np.isfinite(v)):
        return "voltages (controller output)"
    if not np.all(np.isfinite(dz)):
        return "controller state derivative"
    if not np.all(np.isfinite(xdd)):
        return "object acceleration"
    return "current rates" if not np.all(np.isfinite(out[CURRENT])) else "state derivative"


def _sample_map(loop: _Loop, t: float, Y: Array, period: float, substeps: int) -> Array:
    """One controller period of the sampled loop: ZOH voltages, RK4 plant, Euler controller."""
    y, z = Y[:N_STATES], Y[N_STATES:]
    compiled = loop.compiled_sample(t, Y)
    if compiled is not None:  # the controller's law in one compiled call (bitwise the same)
        k1, v, dz = compiled
        y_next = _rk4_plant(loop.plant, t, y, v, period / substeps, substeps, k1)
        loop.n_rhs += 4 * substeps - 1
        return euler_state(y_next, z, period, dz)
    mech, _, _, v, dz = loop.evaluate(t, y, z, scratch=True)
    v = np.asarray(v, dtype=float)
    dz = np.asarray(dz, dtype=float)
    regular = v.ndim == 1 and dz.ndim == 1
    if not (all_finite(v, dz) if regular else np.all(np.isfinite(v)) and np.all(np.isfinite(dz))):
        quantity = (
            "voltages (controller output)"
            if not np.all(np.isfinite(v))
            else ("controller state derivative")
        )
        raise NonFiniteStateError(f"the {quantity} became non-finite at t = {t:.6g} s", t, quantity)
    # the first RK4 stage is dy/dt at (t, y), whose mechanics the measurements came from:
    # the same kernels on the same inputs as state_derivative, so bitwise the same k1
    k1 = None
    if regular and v.shape == (6,):
        k1 = np.empty(N_STATES)
        loop_rate_into(y, mech.xdd_o, mech.qd, v, _NO_STATES, loop._motor_table, k1)
    y_next = _rk4_plant(loop.plant, t, y, v, period / substeps, substeps, k1)
    loop.n_rhs += 4 * substeps - (k1 is not None)
    if dz.shape != z.shape:  # what NumPy broadcasting accepted (e.g. a scalar dz)
        return np.concatenate([y_next, z + period * dz])
    return euler_state(y_next, z, period, dz)


def _run_sampled(loop: _Loop, Y0: Array, options: SimulationOptions, progress: _Progress) -> None:
    assert options.rate is not None
    period = 1.0 / options.rate
    substeps = max(1, math.ceil(period / options.substep - 1e-9))
    n_samples = math.floor(options.t_final * options.rate + 1e-9)
    every = max(1, round(options.rate / options.output_rate))
    Y = Y0
    for k in range(n_samples + 1):
        t = k * period
        if k % every == 0 or k == n_samples:
            loop.record(t, Y)
        else:
            loop.check_state(t, Y)
        if k == n_samples:
            break
        try:
            Y = _sample_map(loop, t, Y, period, substeps)
        except UnreachablePoseError as exc:
            raise LoopClosureError(
                f"loop closure lost between t = {t:.6g} s and {t + period:.6g} s: {exc}",
                t,
                f"arm {exc.arm} reach",
            ) from exc
        except SingularConfigurationError as exc:
            raise SingularityError(
                f"singular configuration between t = {t:.6g} s and {t + period:.6g} s: {exc}",
                t,
                f"arm {exc.arm} Jacobian",
            ) from exc
        progress.update(t + period)
    # samples already include t_final when it is a multiple of the period


def sampled_loop_spectral_radius(
    plant: CooperativePlant,
    controller: Controller,
    Y0: Array,
    rate: float,
    substep: float = 2.5e-4,
    t: float = 0.0,
) -> float:
    """Spectral radius of the linearised one-sample map of the sampled-data loop at ``Y0``.

    Finite differences over every state of plant + controller of one controller period
    (zero-order-hold voltages, RK4 plant, forward-Euler controller). Above 1 the loop is
    unstable at ``rate`` [Hz] (frozen-time test at this state).
    """
    loop = _Loop(plant, controller, SimulationOptions(mode="sampled", rate=rate, substep=substep))
    period = 1.0 / rate
    substeps = max(1, math.ceil(period / substep - 1e-9))
    base = _sample_map(loop, t, Y0, period, substeps)
    n = len(Y0)
    Phi = np.empty((n, n))
    for k in range(n):
        h = 1e-7 * max(abs(Y0[k]), 1e-2)
        Yk = Y0.copy()
        Yk[k] += h
        Phi[:, k] = (_sample_map(loop, t, Yk, period, substeps) - base) / h
    return float(np.max(np.abs(np.linalg.eigvals(Phi))))


def continuous_noise_warning(noise_rate: float, t_final: float) -> str:
    """The warning for sensor noise in a continuous-time run (noise at ``noise_rate`` [Hz]).

    The noise is piecewise constant, so the right-hand side jumps at every new sample; the
    implicit solver has to cut its steps down at each jump (on the paper scenario with
    ``force_std = 0.1 N``: 19 s of wall time per simulated second on this 2-core machine,
    against 0.03 s without noise).
    """
    jumps = math.floor(t_final * noise_rate + 1e-9)
    return (
        f"sensor noise in continuous time: the readings jump {jumps} times in this run (a new "
        f"noise sample every {1e3 / noise_rate:.3g} ms), and the solver has to restart its "
        f"steps at each jump, so the run is much slower than without noise (about 20 s of wall "
        f"time per simulated second on a 2-core machine). A real controller sees this noise "
        f"once per sample: mode = 'sampled' with rate = {noise_rate:g} runs it that way"
    )


def sampled_data_warnings(
    plant: CooperativePlant, controller: Controller, Y0: Array, options: SimulationOptions
) -> list[str]:
    """Plain-language warnings when the sampled-data loop is predicted unstable."""
    assert options.rate is not None
    messages = list(controller.sampled_data_warnings(options.rate))
    radius = sampled_loop_spectral_radius(plant, controller, Y0, options.rate, options.substep)
    growth = math.log(radius) * options.rate  # [1/s]
    if growth > UNSTABLE_GROWTH_RATE:
        messages.append(
            f"the sampled-data loop at {options.rate:g} Hz is unstable with these gains: its "
            f"one-sample map linearised at the initial state has spectral radius {radius:.4g} "
            f"> 1, i.e. errors grow by a factor e every {1e3 / growth:.3g} ms (the internal-"
            f"force gain K_I or the adaptation gain is too large for this rate; lower them or "
            f"raise the rate)"
        )
    return messages


class _Progress:
    """A progress bar on stderr (only on a terminal, only for runs longer than 2 s)."""

    #: Wall time [s] before the bar appears (short runs show nothing).
    DELAY = 2.0

    def __init__(self, options: SimulationOptions) -> None:
        enabled = options.progress
        if enabled is None:
            enabled = sys.stderr.isatty()
        self.bar = None
        if enabled:
            from qbss_pin.utils.progress_bar import progress_bar

            self.bar = progress_bar(
                total=options.t_final,
                unit="s",
                unit_scale=False,
                desc="simulating",
                delay=self.DELAY,
                leave=False,
                bar_format=(
                    "{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s simulated "
                    "[{elapsed}<{remaining}]"
                ),
            )
        self.last = 0.0

    def update(self, t: float) -> None:
        if self.bar is not None and t - self.last >= 0.01 * self.bar.total:
            self.bar.update(t - self.last)
            self.last = t

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
