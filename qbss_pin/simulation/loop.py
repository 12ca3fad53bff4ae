"""Plant + controller as one ODE: the right-hand side, its Jacobian, the records, the checks.

The right-hand side takes the compiled fast path (:mod:`qbss_pin.simulation.kernels.loop`)
when the controller hands a :class:`~qbss_pin.control.compiled_law.CompiledLaw` the engine
can fuse with the plant, checked bit for bit against the general path at its first call;
otherwise it calls the plant's mechanics and measurements and the controller's ``evaluate``.

The implicit solvers' Jacobian is structured: finite differences over the 6 pose and twist
states (each a full right-hand side); the 6 current columns exact for the plant (the
currents enter only through ``tau = K_t I`` and ``-R I / L``, linearly) with the controller
differenced in its readings of the currents and wrist forces; and the controller states only
through the controller (the plant depends on them only through the voltages, and
``dI/dt = (v - R I - K_e qd) / L`` is linear in ``v``), or the controller's own analytic
Jacobian when it has one.

Every recorded sample is checked: a non-finite state, a bound of
:class:`~qbss_pin.simulation.options.DivergenceLimits`, loss of loop closure or a singular
arm stops the run with a specific :class:`~qbss_pin.errors.SimulationError`.
"""

from __future__ import annotations

import math
import os
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qbss_pin.control.compiled_law import CompiledLaw
from qbss_pin.control.controller import Controller
from qbss_pin.errors import (
    DivergenceError,
    LoopClosureError,
    NonFiniteStateError,
    QbssPinError,
    SimulationError,
    SingularConfigurationError,
    SingularityError,
    UnreachablePoseError,
)
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.kernels import closed_chain_ik_into, closure_errors, condition_numbers
from qbss_pin.model.planar import wrap_angle
from qbss_pin.plant.cooperative_plant import (
    CURRENT,
    N_STATES,
    POSE,
    TWIST,
    CooperativePlant,
    _mechanics_buffers,
    disturbance_writer,
    lean_chain_terms,
)
from qbss_pin.plant.measurements import Measurements
from qbss_pin.simulation.kernels.loop import (
    APPLIED,
    COMMANDS,
    MECHANICS,
    RATES,
    TAU_D,
    loop_rate_into,
    plant_workspace,
)
from qbss_pin.simulation.kernels.record import unwrap_rows
from qbss_pin.simulation.kernels.stepping import (
    state_extremes,
    state_within,
)
from qbss_pin.simulation.options import (
    CompiledLawWarning,
    SimulationOptions,
)
from qbss_pin.simulation.record_table import RecordTable
from qbss_pin.simulation.result import SimulationResult
from qbss_pin.utils.overrides import uses_definitions_of

Array = NDArray[np.float64]
_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


_NO_STATES = np.zeros(0)


#: Relative finite-difference step of the structured Jacobian.
_SQRT_EPS = math.sqrt(np.finfo(float).eps)


#: New times whose first right-hand side :meth:`_Loop._rhs_at` remembers.
_RECENT_RHS = 4


def controller_columns(
    controller: Controller,
    t: float,
    z: Array,
    meas: Any,
    v0: Array,
    dz0: Array,
    gain: Array,
    J: Array,
    current: slice,
    eps: float,
) -> None:
    """The controller's columns of a loop Jacobian ``J``, its states last, in place.

    From the controller's ``state_jacobian`` when it has one, else forward differences of
    ``evaluate`` (step ``eps max(|z_k|, 1e-3)``): the current rows get ``gain dv/dz``
    (``gain`` = d(dI/dt)/dv, zero for a saturated drive), the state rows ``d(dz/dt)/dz``.
    Shared by the planar and the spatial loop.

    Args:
        controller: The loop's controller.
        t: Time [s].
        z: Its state (n,).
        meas: The readings at ``t``.
        v0: Its voltages there [V].
        dz0: Its state rate there.
        gain: d(dI/dt)/dv per motor [A/(V s)].
        J: The Jacobian; its last ``n`` rows and columns are the controller's.
        current: The current rows of ``J``.
        eps: Relative step of the differences.
    """
    first = J.shape[1] - z.shape[0]
    analytic = controller.state_jacobian(t, z, meas)
    if analytic is not None:
        dv_dz, dzdot_dz = analytic
        J[current, first:] = gain[:, None] * dv_dz
        J[first:, first:] = dzdot_dz
        return
    for k in range(z.shape[0]):
        h = eps * max(abs(z[k]), 1e-3)
        zk = z.copy()
        zk[k] += h
        vk, dzk = controller.evaluate(t, zk, meas)
        J[current, first + k] = gain * (np.asarray(vk) - v0) / h
        J[first:, first + k] = (np.asarray(dzk) - dz0) / h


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
            self._ik_table = plant._ik_table
            self._terms = lean_chain_terms(plant.cell, plant._scratch.velocity)
            self._closure_after_rate = _closure_after_chain_terms(plant.cell)
            ws = self._plant_workspace  # what a recorded sample reads after the rate call
            mechanics = ws[MECHANICS]  # tau, xdd_o, F, F_I
            self._recorded_outputs = (mechanics[6:9], ws[APPLIED], ws[COMMANDS], mechanics[0:6],
                                      ws[TAU_D], mechanics[9:15], mechanics[15:21])  # fmt: skip
            rows = law.reference
            self._law_reference = None if rows is None else (rows[0], rows[1], rows[2])
            self._write_disturbance = _disturbance_writer(plant, ws[TAU_D])
        self._share_samples = options.mode == "sampled"
        limits = options.limits  # frozen: the bounds of check_state, as one array
        bounds = (limits.max_object_speed, limits.max_angular_rate, limits.max_current,
                  limits.max_controller_state)  # fmt: skip
        self._state_bounds = np.array(bounds, dtype=float)
        #: The sampled loop's plant RK4 (``sampled._PlantRK4``), made at its first sample;
        #: False when the plant needs the general one.
        self._plant_rk4: Any = None

    @staticmethod
    def _compiled_law(plant: CooperativePlant, controller: Controller) -> CompiledLaw | None:
        """The controller's :class:`CompiledLaw` when it equals the general path here, else None.

        It does when the sensors are ideal (the measurements are the true state: no noise,
        bias or quantisation), the motors have no current limits (the drives' voltages then
        depend on the state, :meth:`CooperativePlant.drive_voltages`, which the law kernels do
        not model), the plant is a :class:`CooperativePlant` whose mechanics, measurements,
        limit and disturbance are its own (no subclass overrides them) and the law kernel is
        one of :data:`RATES`; the controller checks its own side.
        """
        names = ("_mechanics", "_measure", "_loop_readings", "_chain_inputs", "saturate",
                 "disturbance_at", "drive_voltages")  # fmt: skip
        if (
            plant.sensor_noise.enabled
            or getattr(plant, "current_limits", None) is not None
            or not uses_definitions_of(plant, CooperativePlant, names)
        ):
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
        # CooperativePlant._chain_inputs (which the compiled law requires), handles bound once
        scratch = self._scratch
        if not closed_chain_ik_into(Y, self._ik_table, scratch.q, scratch.cos_beta):  # Y[:3]
            self.plant.cell.ik(Y[POSE])  # raises UnreachablePoseError naming the arm
        M, h, bias1, bias2 = self._terms(scratch.q, Y)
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
        v = self.plant.drive_voltages(v, mech.qd)  # v itself without current limits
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
        if self.plant.current_limits is not None:  # a drive at its current limit ignores v
            v0 = self.plant.saturate(v0_cmd)
            active = active * (self.plant.drive_voltages(v0, mech.qd) == v0)
        gain = active / self.plant.inductance  # d(dI/dt)/dv
        self._current_columns(t, Y, meas, v0_cmd, dz0, gain, dxdd_dI, dFI_dI, J)
        if nz:
            controller_columns(self.controller, t, z, meas, v0_cmd, dz0, gain, J, CURRENT, eps)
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
    def record(self, t: float, Y: Array, held: Array | None = None) -> None:
        """Evaluate and store every recorded quantity at (t, Y); check the bounds.

        Through the compiled law when this run has one whose signals it can record
        (:attr:`CompiledLaw.signals`): the same numbers as the controller's and the plant's
        methods give, bit for bit (``tests/test_loop_kernel.py``), for less of the time.

        ``held``, when given, are the voltages (6,) [V] the motors get at this sample instead
        of the ones computed from it (a sampled loop with a computation delay): they are
        recorded as the applied ``voltages``; ``voltage_commands`` stays the controller's
        output at this sample.
        """
        self.check_state(t, Y)
        if not (self._record_signals is not None and self._compiled_record(t, Y, held)):
            self._evaluated_record(t, Y, held)

    def _evaluated_record(self, t: float, Y: Array, held: Array | None = None) -> None:
        """:meth:`record` through the plant's and the controller's methods."""
        y, z = Y[:N_STATES], Y[N_STATES:]
        buffers = self._record_buffers
        try:
            mech = self.plant._mechanics(t, y, buffers)
            meas = self.plant._measure(t, y, mech, buffers.F_I)
            v_cmd, _, signals = self.controller.evaluate_recorded(t, z, meas)
            v = self.plant.saturate(v_cmd) if held is None else held
            v = self.plant.drive_voltages(v, mech.qd)  # what the motors get
        except (UnreachablePoseError, SingularConfigurationError) as exc:
            raise _recording_failure(t, exc) from exc
        self._check_condition(t, condition_numbers(mech.J))
        closure = self.plant.cell.closure_residual(mech.q, y[POSE])
        self._check_closure(t, closure)
        # the true internal force (meas.F_I may be noisy); the table copies every value
        self.table.append(t, Y, mech.xdd_o, self.controller.reference(t), mech.q, mech.qd, v,
                          v_cmd, mech.tau, mech.tau_d, mech.F, buffers.F_I, closure,
                          signals)  # fmt: skip

    def _compiled_record(self, t: float, Y: Array, held: Array | None = None) -> bool:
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
        closure = self._closure_after_rate(scratch.q, Y[POSE])
        self._check_closure(t, closure)
        xdd, applied, commands, tau, tau_d, F, F_I = self._recorded_outputs
        reference = self._law_reference or self.controller.reference(t)
        self.table._append(t, Y, xdd, reference, scratch.q, scratch.velocity.qd,
                           applied if held is None else held, commands, tau, tau_d, F, F_I,
                           closure, self._record_signals(t, Y))  # fmt: skip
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
        if state_within(Y, self._state_bounds):  # the common case, in one compiled call
            return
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
            arrays["q"] = unwrap_rows(arrays["q"])  # numpy.unwrap(q, axis=0)
        return SimulationResult(
            **arrays, controller_states=states, signals=signals, metadata=metadata
        )


def _disturbance_writer(plant: CooperativePlant, tau_d: Array) -> Callable[[float], None]:
    """``write(t)``: the plant's disturbance at ``t`` into ``tau_d`` (6,) [N m].

    Straight from the disturbance's ``write_into`` when it has one (the shipped ones do),
    else through :meth:`CooperativePlant.disturbance_at`.
    """
    into = disturbance_writer(plant.disturbance)
    if into is not None:
        return lambda t: into(t, tau_d)

    def write(t: float) -> None:
        tau_d[:] = plant.disturbance_at(t)

    return write


def _closure_after_chain_terms(cell: CooperativeCell) -> Callable[[Array, Array], float]:
    """``closure(q, x_o)``: :meth:`CooperativeCell.closure_residual` after chain terms at ``q``.

    The chain terms' Pinocchio calls at ``q`` leave the joint placements of ``q`` in the
    cell's data (each of them computes them the same way), so the end-effector placements
    need only ``updateFramePlacement``, not the forward kinematics of every joint and frame
    again: the same numbers. A cell whose class changes ``closure_residual`` gets its own.
    """
    if type(cell).closure_residual is not CooperativeCell.closure_residual:
        return cell.closure_residual
    model, data = cell.model, cell.data
    f1, f2 = cell.ee_frame_ids
    offsets, angles = cell.grasp_offsets, cell._grasp_angle_array
    update, wrap = pin.updateFramePlacement, wrap_angle

    def closure(q: Array, x_o: Array) -> float:
        T1, T2 = update(model, data, f1).homogeneous, update(model, data, f2).homogeneous
        distance, angle1, angle2 = closure_errors(T1, T2, x_o, offsets, angles)
        return max(distance, abs(wrap(angle1)), abs(wrap(angle2)))

    return closure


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


def _nonfinite_quantity(v: Array, dz: Array, xdd: Array, out: Array) -> str:
    """Name the first non-finite quantity of one right-hand-side evaluation."""
    if not np.all(np.isfinite(v)):
        return "voltages (controller output)"
    if not np.all(np.isfinite(dz)):
        return "controller state derivative"
    if not np.all(np.isfinite(xdd)):
        return "object acceleration"
    return "current rates" if not np.all(np.isfinite(out[CURRENT])) else "state derivative"
