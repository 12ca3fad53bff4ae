"""Sampled data (what a real robot runs): the controller at a fixed rate, a zero-order hold.

The controller's states advance by forward Euler once per sample; the plant is integrated
between samples by fixed-step RK4 with steps of at most ``substep`` (the plant alone has
eigenvalues of a few hundred 1/s, well inside RK4's stability region). Before the run the
one-sample map of the whole loop is linearised at the initial state; a spectral radius above
1 means the gains are unstable at this rate, and the run says so up front
(:func:`sampled_data_warnings`).

With a computation delay of ``d = delay_samples`` periods the voltages computed from the
samples at step ``k`` reach the motors at step ``k + d``: a first-in first-out queue of ``d``
held voltage vectors, filled at the start with the voltages that hold the initial currents
(:meth:`~qbss_pin.plant.cooperative_plant.CooperativePlant.holding_voltages`). Those ``6 d``
held voltages are states of the sampled loop, and the one-sample map
(:func:`one_sample_jacobian`) includes them.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from qbss_pin.control.controller import Controller
from qbss_pin.errors import (
    LoopClosureError,
    NonFiniteStateError,
    ParameterError,
    SingularConfigurationError,
    SingularityError,
    UnreachablePoseError,
)
from qbss_pin.model.kernels import velocity_buffers
from qbss_pin.plant.cooperative_plant import (
    N_STATES,
    CooperativePlant,
    disturbance_writer,
    lean_chain_terms,
    paper_disturbance_scale,
)
from qbss_pin.simulation.kernels.loop import (
    loop_rate_into,
)
from qbss_pin.simulation.kernels.stepping import (
    RK4_Q,
    RK4_STAGE,
    RK4_Y,
    all_finite,
    axpy,
    euler_state,
    rk4_combine,
    rk4_last_stage,
    rk4_paper_last_stage,
    rk4_paper_stage,
    rk4_stage,
    rk4_start,
    rk4_workspace,
    state_within,
)
from qbss_pin.simulation.loop import (
    _NO_STATES,
    _Loop,
)
from qbss_pin.simulation.options import (
    SimulationOptions,
)
from qbss_pin.simulation.progress import _Progress
from qbss_pin.utils.overrides import uses_definitions_of

Array = NDArray[np.float64]
#: Growth rate [1/s] of the linearised one-sample map above which the sampled-data loop is
#: reported unstable (an e-fold in 1 s, a factor e^20 over the 20 s study). The neutral
#: adaptive weights give growth rates of about 1e-2 1/s in the finite-difference map and are
#: not reported; the observer's adaptive loop with one sample of delay at a gain just too
#: large grows at 3-6 1/s and is.
UNSTABLE_GROWTH_RATE = 1.0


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


class _PlantRK4:
    """The plant's RK4 under held voltages, one compiled call per stage: :func:`_rk4_plant`.

    Each stage is the Pinocchio calls of the stage state (the cell's chain terms) and one
    call of :func:`~qbss_pin.simulation.kernels.stepping.rk4_stage`, which computes the
    stage's ``dy/dt`` with the plant's kernel, the next stage state and its inverse
    kinematics; the state, the stages and the joint angles stay in one workspace. The same
    operations in the same order as :func:`_rk4_plant` on
    :meth:`~qbss_pin.plant.cooperative_plant.CooperativePlant.state_derivative`: bitwise
    the same states, and the same errors at an unreachable or singular stage state.
    For a plant whose :meth:`usable` is false (a subclass that changes its dynamics, or
    motor current limits, which clip the voltages at each stage) the engine keeps
    :func:`_rk4_plant`.
    """

    def __init__(self, plant: CooperativePlant) -> None:
        ws = self._ws = rk4_workspace(plant._motor_table, plant._ik_table, plant._constants)
        self._y = ws[RK4_Y : RK4_Y + 12]
        self._stage_state = ws[RK4_STAGE : RK4_STAGE + 12]
        self._q = ws[RK4_Q : RK4_Q + 6]
        self._velocity = velocity_buffers()
        # the cell's chain terms into this stepper's velocity buffers, handles bound once
        self._terms = lean_chain_terms(plant.cell, self._velocity)
        self._ik = plant.cell.ik
        self._disturbance_at = plant.disturbance_at
        # the shipped disturbances write tau_d(t) into an array: the values __call__ returns
        self._write_disturbance = disturbance_writer(plant.disturbance)
        self._tau_d = np.zeros(6)

    @staticmethod
    def usable(plant: CooperativePlant) -> bool:
        """Whether this stepper reproduces :func:`_rk4_plant` for ``plant``."""
        names = ("state_derivative", "disturbance_at", "drive_voltages")
        return (
            uses_definitions_of(plant, CooperativePlant, names)
            and not any(name in vars(plant) for name in names)
            and plant._current_band is None
        )

    def integrate(
        self, t: float, y: Array, v: Array, h: float, steps: int, k1_first: Array,
        qd: Array = _NO_STATES, euler: tuple[Array, float, Array] | None = None,
    ) -> Array:  # fmt: skip
        """:func:`_rk4_plant`: ``steps`` RK4 steps of ``h`` [s] from ``(t, y)`` under ``v`` [V].

        ``k1_first`` is ``dy/dt`` at ``(t, y)`` (the first stage of the first step); with
        ``qd`` (6,) [rad/s] (the joint rates of ``y``) its current rates are first replaced
        by those of ``v``. ``euler = (z, period, dz)``: the controller's states, the period
        [s] and their rates, advanced by forward Euler in the last stage's call.

        Returns:
            With ``euler``, the next loop state ``[y_next, z + period dz]`` (a new array, as
            ``euler_state`` gives); otherwise the plant state after the steps (12,), a view of
            the workspace, valid until the next call.
        """
        ws = self._ws
        reached, first = rk4_start(y, k1_first, qd, v, h, ws), 1
        stage_state, q, velocity = self._stage_state, self._q, self._velocity
        block = velocity.block
        terms, write, tau_d = self._terms, self._write_disturbance, self._tau_d
        if steps == 1 and write is not None and euler is not None:  # 1 kHz: stages 2-4, unrolled
            if not reached:  # raises UnreachablePoseError naming the arm and the shortfall
                self._ik(stage_state[0:3])
            M, nle, bias1, bias2 = terms(q, stage_state)
            write(t + 0.5 * h, tau_d)
            if not rk4_stage(block, M, nle, bias1, bias2, tau_d, ws, 1):
                self._ik(stage_state[0:3])
            M, nle, bias1, bias2 = terms(q, stage_state)  # the same time
            if not rk4_stage(block, M, nle, bias1, bias2, tau_d, ws, 2):
                self._ik(stage_state[0:3])
            M, nle, bias1, bias2 = terms(q, stage_state)
            write(t + h, tau_d)
            z, period, dz = euler
            out = np.empty(N_STATES + len(z))
            rk4_last_stage(block, M, nle, bias1, bias2, tau_d, ws, z, period, dz, out)
            return out
        for step in range(steps):
            last = step == steps - 1
            for stage in range(first, 4):
                if not reached:  # raises UnreachablePoseError naming the arm and the shortfall
                    self._ik(stage_state[0:3])
                M, nle, bias1, bias2 = terms(q, stage_state)
                at = t if stage == 0 else (t + 0.5 * h if stage < 3 else t + h)
                if write is None:
                    tau_d = self._disturbance_at(at)
                elif stage != 2:  # stage 2 shares stage 1's time
                    write(at, tau_d)
                if last and stage == 3:
                    if euler is None:
                        rk4_stage(block, M, nle, bias1, bias2, tau_d, ws, 4)
                        return self._y
                    z, period, dz = euler
                    out = np.empty(N_STATES + len(z))
                    rk4_last_stage(block, M, nle, bias1, bias2, tau_d, ws, z, period, dz, out)
                    return out
                reached = rk4_stage(block, M, nle, bias1, bias2, tau_d, ws, stage)
            first = 0
            t += h
        raise AssertionError("unreachable: steps >= 1")  # pragma: no cover


def _plant_rk4(loop: _Loop) -> _PlantRK4 | None:
    """The loop's :class:`_PlantRK4` (made at its first use), or None if it cannot be used."""
    stepper = loop._plant_rk4
    if stepper is None:
        stepper = loop._plant_rk4 = _PlantRK4(loop.plant) if _PlantRK4.usable(loop.plant) else False
    return stepper or None


def _compiled_sampler(
    loop: _Loop, period: float
) -> Callable[[float, Array, Array | None], tuple[Array, Array] | None] | None:
    """``sample(t, Y, held)``: :func:`_sample_step` at one RK4 step per period, calls bound once.

    The compiled law's sample (:meth:`_Loop.compiled_sample`) and the plant's RK4
    (:meth:`_PlantRK4.integrate`, its unrolled branch) in one Python frame, with every
    handle looked up when the run starts: the same calls on the same arrays in the same
    order, so bitwise the same ``(Y_next, v)``.
    ``sample`` returns None where :func:`_sample_step` would take the general path (the law
    dropped at its first-call check, a non-finite rate); the caller then calls it. None (no
    sampler) when the run has no compiled law or the plant needs the general RK4.
    """
    stepper = _plant_rk4(loop) if loop._law is not None else None
    if stepper is None or stepper._write_disturbance is None:
        return None
    compiled_sample, qd_now = loop.compiled_sample, loop._scratch.velocity.qd
    ws, stage_state, q_stage = stepper._ws, stepper._stage_state, stepper._q
    stage_block, stage_terms = stepper._velocity.block, stepper._terms
    write, tau_d, stage_ik = stepper._write_disturbance, stepper._tau_d, stepper._ik
    h = period / 1  # integrate's h at one step per period
    n = loop.n
    # the paper's (84): written by the stages' compiled calls (what write would write)
    scale = paper_disturbance_scale(loop.plant.disturbance)

    def sample(t: float, Y: Array, held: Array | None) -> tuple[Array, Array] | None:
        compiled = compiled_sample(t, Y)
        if compiled is None:
            return None
        k1, v, dz = compiled
        # _PlantRK4.integrate, one step: the first stage is the sample's (with a delay, its
        # current rates under the held voltages at the joint rates of (t, Y))
        if held is None:
            reached = rk4_start(Y, k1, _NO_STATES, v, h, ws)
        else:  # the compiled sample left the joint rates at (t, Y) in the plant's scratch
            reached = rk4_start(Y, k1, qd_now, held, h, ws)
        if not reached:
            stage_ik(stage_state[0:3])
        M, nle, bias1, bias2 = stage_terms(q_stage, stage_state)
        if scale is None:
            write(t + 0.5 * h, tau_d)
            reached = rk4_stage(stage_block, M, nle, bias1, bias2, tau_d, ws, 1)
        else:  # the paper's (84) at t + h / 2 in the stage's call
            reached = rk4_paper_stage(stage_block, M, nle, bias1, bias2, tau_d, ws, 1,
                                      t + 0.5 * h, scale)  # fmt: skip
        if not reached:
            stage_ik(stage_state[0:3])
        M, nle, bias1, bias2 = stage_terms(q_stage, stage_state)  # the same time
        if not rk4_stage(stage_block, M, nle, bias1, bias2, tau_d, ws, 2):
            stage_ik(stage_state[0:3])
        M, nle, bias1, bias2 = stage_terms(q_stage, stage_state)
        Y_next = np.empty(n)
        if scale is None:
            write(t + h, tau_d)
            rk4_last_stage(stage_block, M, nle, bias1, bias2, tau_d, ws, Y[N_STATES:], period,
                           dz, Y_next)  # fmt: skip
        else:
            rk4_paper_last_stage(stage_block, M, nle, bias1, bias2, tau_d, ws, t + h, scale,
                                 Y[N_STATES:], period, dz, Y_next)  # fmt: skip
        loop.n_rhs += 3
        return Y_next, v

    return sample


def _sample_map(loop: _Loop, t: float, Y: Array, period: float, substeps: int) -> Array:
    """One controller period of the sampled loop: ZOH voltages, RK4 plant, Euler controller."""
    return _sample_step(loop, t, Y, period, substeps)[0]


def _sample_step(
    loop: _Loop, t: float, Y: Array, period: float, substeps: int, held: Array | None = None
) -> tuple[Array, Array]:
    """One controller period: ``(Y_next, v)``, ``v`` the voltages computed at this sample.

    ``v`` (6,) [V] is the controller's output within the voltage limit, a new array (the
    delay queue keeps it). The plant is driven
    over the period by ``held`` (the voltages computed ``delay_samples`` periods ago) when
    given, else by ``v`` (no delay).
    """
    y, z = Y[:N_STATES], Y[N_STATES:]
    compiled = loop.compiled_sample(t, Y)
    if compiled is not None:  # the controller's law in one compiled call (bitwise the same)
        k1, v, dz = compiled
        stepper = _plant_rk4(loop)
        if stepper is not None:  # the same numbers, in fewer calls
            # with a delay, dI/dt under the held voltages at the joint rates the compiled
            # call left in the plant's scratch (as below)
            qd = _NO_STATES if held is None else loop._scratch.velocity.qd
            v_plant = v if held is None else held
            Y_next = stepper.integrate(t, y, v_plant, period / substeps, substeps, k1, qd,
                                       (z, period, dz))  # fmt: skip
            loop.n_rhs += 4 * substeps - 1
            return Y_next, v
        if held is not None:  # dI/dt under the held voltages, as the general path gives it
            k1 = k1.copy()
            # the compiled call left the joint rates at (t, y) in the plant's scratch
            loop_rate_into(y, k1[3:6], loop._scratch.velocity.qd, held, _NO_STATES,
                           loop._motor_table, k1)  # fmt: skip
            v_plant = held
        else:
            v_plant = v
        y_next = _rk4_plant(loop.plant, t, y, v_plant, period / substeps, substeps, k1)
        loop.n_rhs += 4 * substeps - 1
        return euler_state(y_next, z, period, dz), v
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
    v_plant = v if held is None else held
    # the first RK4 stage is dy/dt at (t, y), whose mechanics the measurements came from:
    # the same kernels on the same inputs as state_derivative, so bitwise the same k1
    k1 = None
    if regular and v.shape == (6,):
        k1 = np.empty(N_STATES)
        drive = loop.plant.drive_voltages(v_plant, mech.qd)  # the current limits
        loop_rate_into(y, mech.xdd_o, mech.qd, drive, _NO_STATES, loop._motor_table, k1)
    stepper = _plant_rk4(loop) if k1 is not None else None
    if stepper is not None:
        y_next = stepper.integrate(t, y, v_plant, period / substeps, substeps, k1)
    else:
        y_next = _rk4_plant(loop.plant, t, y, v_plant, period / substeps, substeps, k1)
    loop.n_rhs += 4 * substeps - (k1 is not None)
    if dz.shape != z.shape:  # what NumPy broadcasting accepted (e.g. a scalar dz)
        return np.concatenate([y_next, z + period * dz]), np.array(v, dtype=float)
    return euler_state(y_next, z, period, dz), np.array(v, dtype=float)  # v may be reused


def _run_sampled(loop: _Loop, Y0: Array, options: SimulationOptions, progress: _Progress) -> None:
    assert options.rate is not None
    period = 1.0 / options.rate
    substeps = max(1, math.ceil(period / options.substep - 1e-9))
    n_samples = math.floor(options.t_final * options.rate + 1e-9)
    every = max(1, round(options.rate / options.output_rate))
    delay = options.delay_samples
    # the voltages on their way to the motors: v_(k-d), ..., v_(k-1) (oldest first)
    queue = deque([loop.plant.holding_voltages(Y0[:N_STATES])] * delay) if delay else None
    sampler = _compiled_sampler(loop, period) if substeps == 1 else None
    bounds = loop._state_bounds
    Y = Y0
    for k in range(n_samples + 1):
        t = k * period
        held = queue[0] if queue else None
        if k % every == 0 or k == n_samples:
            loop.record(t, Y, held)
        elif not state_within(Y, bounds):  # loop.check_state's common case
            loop.check_state(t, Y)
        if k == n_samples:
            break
        try:
            if sampler is not None:
                step = sampler(t, Y, held)
                Y, v = step if step is not None else _sample_step(loop, t, Y, period, 1, held)
                if queue is not None:
                    queue.popleft()
                    queue.append(v)  # a new array
            elif queue is None:
                Y = _sample_map(loop, t, Y, period, substeps)
            else:
                Y, v = _sample_step(loop, t, Y, period, substeps, held)
                queue.popleft()
                queue.append(v)  # a new array (_sample_step)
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


def one_sample_jacobian(
    plant: CooperativePlant,
    controller: Controller,
    Y0: Array,
    rate: float,
    delay_samples: int = 0,
    substep: float = 2.5e-4,
    t: float = 0.0,
    held: Array | None = None,
) -> Array:
    """Jacobian ``Phi`` of the sampled-data loop's one-sample map at ``Y0`` (and the queue).

    The map takes the loop state ``X_k = [Y_k, u_1, ..., u_d]`` to ``X_(k+1)``: ``Y`` the
    plant and controller states (``12 + n_z``), ``u_1 ... u_d`` (6 each, [V]) the voltages
    computed ``d, ..., 1`` periods ago and not yet applied (``d = delay_samples``). Over one
    period the motors get ``u_1`` (``v_k``, the voltages computed from ``Y_k``, when ``d =
    0``) by zero-order hold, the plant moves by RK4, the controller's states by forward
    Euler, and the queue shifts: ``u_j <- u_(j+1)``, ``u_d <- v_k``. ``Phi`` is its forward
    finite-difference Jacobian, ``(12 + n_z + 6 d)`` square; an eigenvalue outside the unit
    circle is a mode that grows from sample to sample (frozen-time test at this state).

    Args:
        plant: The plant.
        controller: The controller.
        Y0: Loop state (plant state, then the controller's) at which to linearise.
        rate: Controller rate [Hz], > 0.
        delay_samples: Computation delay ``d`` [controller periods], an integer >= 0.
        substep: Largest RK4 plant step within a period [s].
        t: Time of the sample [s].
        held: The queued voltages ``(d, 6)`` [V] (oldest first) at the linearisation point;
            ``None``: every one equal to ``v_k`` at ``Y0`` (the queue of a loop that holds
            its voltages), so the delay-free and the delayed maps share their operating point.

    Returns:
        ``Phi`` (n, n), ``n = 12 + n_z + 6 d``; ``Phi[:m, :m]`` (``m = 12 + n_z``) is the map
        of the loop states, the last ``6 d`` rows and columns the queue.

    Raises:
        ParameterError: ``rate`` or ``delay_samples`` out of range, ``held`` of the wrong
            shape.
    """
    options = SimulationOptions(mode="sampled", rate=rate, substep=substep,
                                delay_samples=delay_samples)  # fmt: skip
    loop = _Loop(plant, controller, options)
    period = 1.0 / rate
    substeps = max(1, math.ceil(period / substep - 1e-9))
    Y0 = np.asarray(Y0, dtype=float)
    m, d = len(Y0), delay_samples
    if d == 0:
        base = _sample_map(loop, t, Y0, period, substeps)
        Phi = np.empty((m, m))
        for k in range(m):
            h = 1e-7 * max(abs(Y0[k]), 1e-2)
            Yk = Y0.copy()
            Yk[k] += h
            Phi[:, k] = (_sample_map(loop, t, Yk, period, substeps) - base) / h
        return Phi
    if held is None:
        _, v0 = _sample_step(loop, t, Y0, period, substeps)
        queue = np.tile(np.asarray(v0, dtype=float), (d, 1))
    else:
        queue = np.array(held, dtype=float)
        if queue.shape != (d, 6):
            raise ParameterError(
                f"held has shape {queue.shape}: expected ({d}, 6), the {d} queued voltage "
                "vectors [V], oldest first"
            )

    def step(X: Array) -> Array:
        Y_next, v = _sample_step(loop, t, X[:m], period, substeps, X[m : m + 6])
        return np.concatenate([Y_next, X[m + 6 :], np.asarray(v, dtype=float)])

    X0 = np.concatenate([Y0, queue.ravel()])
    n = len(X0)
    base = step(X0)
    Phi = np.empty((n, n))
    for k in range(n):
        h = 1e-7 * max(abs(X0[k]), 1e-2)
        Xk = X0.copy()
        Xk[k] += h
        Phi[:, k] = (step(Xk) - base) / h
    return Phi


def sampled_loop_spectral_radius(
    plant: CooperativePlant,
    controller: Controller,
    Y0: Array,
    rate: float,
    substep: float = 2.5e-4,
    t: float = 0.0,
    delay_samples: int = 0,
) -> float:
    """Spectral radius of the linearised one-sample map of the sampled-data loop at ``Y0``.

    Finite differences over every state of plant + controller of one controller period
    (zero-order-hold voltages, RK4 plant, forward-Euler controller) and, with a delay of
    ``delay_samples`` periods, over the queued voltages too (:func:`one_sample_jacobian`).
    Above 1 the loop is unstable at ``rate`` [Hz] (frozen-time test at this state).
    """
    Phi = one_sample_jacobian(plant, controller, Y0, rate, delay_samples, substep, t)
    return float(np.max(np.abs(np.linalg.eigvals(Phi))))


def sampled_data_warnings(
    plant: CooperativePlant, controller: Controller, Y0: Array, options: SimulationOptions
) -> list[str]:
    """Plain-language warnings when the sampled-data loop is predicted unstable."""
    assert options.rate is not None
    messages = list(controller.sampled_data_warnings(options.rate))
    delay = options.delay_samples
    radius = sampled_loop_spectral_radius(plant, controller, Y0, options.rate, options.substep,
                                          delay_samples=delay)  # fmt: skip
    growth = math.log(radius) * options.rate  # [1/s]
    if growth > UNSTABLE_GROWTH_RATE:
        where = f"{options.rate:g} Hz" + (f" with {delay} sample(s) of delay" if delay else "")
        messages.append(
            f"the sampled-data loop at {where} is unstable with these gains: its "
            f"one-sample map linearised at the initial state has spectral radius {radius:.4g} "
            f"> 1, i.e. errors grow by a factor e every {1e3 / growth:.3g} ms (the internal-"
            f"force gain K_I or the adaptation gain is too large for this rate; lower them or "
            f"raise the rate)"
        )
    return messages
