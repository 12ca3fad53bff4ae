"""Sampled data (what a real robot runs): the controller at a fixed rate, a zero-order hold.

The controller's states advance by forward Euler once per sample; the plant is integrated
between samples by fixed-step RK4 with steps of at most ``substep`` (the plant alone has
eigenvalues of a few hundred 1/s, well inside RK4's stability region). Before the run the
one-sample map of the whole loop is linearised at the initial state; a spectral radius above
1 means the gains are unstable at this rate, and the run says so up front
(:func:`sampled_data_warnings`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from qbss_pin.control.controller import Controller
from qbss_pin.errors import (
    LoopClosureError,
    NonFiniteStateError,
    SingularConfigurationError,
    SingularityError,
    UnreachablePoseError,
)
from qbss_pin.plant.cooperative_plant import (
    N_STATES,
    CooperativePlant,
)
from qbss_pin.simulation.kernels.loop import (
    loop_rate_into,
)
from qbss_pin.simulation.kernels.stepping import (
    all_finite,
    axpy,
    euler_state,
    rk4_combine,
)
from qbss_pin.simulation.loop import (
    _NO_STATES,
    _Loop,
)
from qbss_pin.simulation.options import (
    SimulationOptions,
)
from qbss_pin.simulation.progress import _Progress

Array = NDArray[np.float64]
#: Growth rate [1/s] of the linearised one-sample map above which the sampled-data loop is
#: reported unstable (an e-fold in 0.1 s). Slower frozen-time growth (neutral adaptive
#: weights, slow modes of the nonlinear loop) is not a sampling problem and is not reported.
UNSTABLE_GROWTH_RATE = 10.0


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
