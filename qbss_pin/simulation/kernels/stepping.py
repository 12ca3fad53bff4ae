"""The compiled pieces of the engine's stepping: RK4 stages, the Euler controller, checks.

Each reproduces the NumPy expression in its docstring bit for bit (same operations in the same
order), so that the sampled-data loop and the bound checks give the same numbers as the
NumPy code they replace.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from qbss_pin.model.kernels import closed_chain_ik_into
from qbss_pin.plant.kernels import paper_disturbance_into, plant_state_rate_block
from qbss_pin.simulation.kernels.loop import loop_rate_into

Array = NDArray[np.float64]


@njit(cache=True)
def axpy(a: float, x: Array, y: Array) -> Array:  # pragma: no cover - compiled
    """``y + a x``: an RK4 stage state (as NumPy's ``y + a * x``, bitwise)."""
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = y[i] + a * x[i]
    return out


@njit(cache=True)
def rk4_combine(
    y: Array, h: float, k1: Array, k2: Array, k3: Array, k4: Array
) -> Array:  # pragma: no cover - compiled
    """``y + (h / 6) (k1 + 2 k2 + 2 k3 + k4)``, evaluated in NumPy's order (bitwise)."""
    c = h / 6.0
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = y[i] + c * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return out


@njit(cache=True)
def euler_state(
    y_next: Array, z: Array, period: float, dz: Array
) -> Array:  # pragma: no cover - compiled
    """``[y_next, z + period dz]``: the next loop state of one sample (Euler controller)."""
    n = y_next.shape[0]
    out = np.empty(n + z.shape[0])
    out[:n] = y_next
    for i in range(z.shape[0]):
        out[n + i] = z[i] + period * dz[i]
    return out


@njit(cache=True)
def all_finite(a: Array, b: Array) -> bool:  # pragma: no cover - compiled
    """Whether every entry of ``a`` and ``b`` is finite."""
    for i in range(a.shape[0]):
        if not np.isfinite(a[i]):
            return False
    for i in range(b.shape[0]):
        if not np.isfinite(b[i]):
            return False
    return True


@njit(cache=True)
def state_extremes(Y: Array) -> tuple[float, float, float, float, float]:  # pragma: no cover
    """What :meth:`_Loop.check_state` bounds, in one pass over the state ``Y``.

    Returns:
        ``(sum of Y, object speed [m/s], |omega| [rad/s], max |I| [A], max |z|)``; the sum
        is non-finite when any entry is.
    """
    total = 0.0
    for k in range(Y.shape[0]):
        total += Y[k]
    current = 0.0
    for k in range(6, 12):
        current = max(current, abs(Y[k]))
    controller_state = 0.0
    for k in range(12, Y.shape[0]):
        controller_state = max(controller_state, abs(Y[k]))
    return total, np.hypot(Y[3], Y[4]), abs(Y[5]), current, controller_state


@njit(cache=True)
def state_within(Y: Array, bounds: Array) -> bool:  # pragma: no cover - compiled
    """Whether :meth:`_Loop.check_state` passes ``Y``: finite and within ``bounds``.

    ``bounds`` (4,): the largest object speed [m/s], angular rate [rad/s], current [A] and
    controller state, compared as the check compares :func:`state_extremes`' values.
    """
    total, speed, angular_rate, current, controller_state = state_extremes(Y)
    return (
        np.isfinite(total)
        and speed <= bounds[0]
        and angular_rate <= bounds[1]
        and current <= bounds[2]
        and controller_state <= bounds[3]
    )


# ---------------------------------------------------------------------- RK4 of the plant
# The plant's RK4 step under held voltages (sampled data), one compiled call per stage after
# its Pinocchio calls: the stage's dy/dt (the plant's own kernel), the next stage state (as
# ``axpy``) or the combination (as ``rk4_combine``), and the inverse kinematics of the state
# the next Pinocchio calls read. Bit for bit ``sampled._rk4_plant`` on
# ``CooperativePlant.state_derivative``, with three calls fewer per stage.
#
# Workspace layout (``rk4_workspace``): the step h [s] (1), the columns of the IK table (1),
# the state at the start of the step ``y`` (12), the stage state (12), the stages k1..k4
# (4 x 12), the held voltages (6) [V], the joint angles of the stage state (6) [rad] (what
# Pinocchio reads), the IK's elbow cosines (2), the motor table (4 x 6), then the IK table
# (2 x columns) and the cell's kernel constants.
RK4_Y = 2
RK4_STAGE = RK4_Y + 12
RK4_K = RK4_STAGE + 12
RK4_V = RK4_K + 48
RK4_Q = RK4_V + 6
_RK4_COS = RK4_Q + 6
_RK4_MOTORS = _RK4_COS + 2
_RK4_IK = _RK4_MOTORS + 24


def rk4_workspace(motors: Array, ik_table: Array, constants: Array) -> Array:
    """A plant RK4 workspace (layout above) for a plant's motor table, IK table and constants."""
    header = np.zeros(_RK4_MOTORS)
    header[1] = ik_table.shape[1]
    return np.concatenate([header, np.ravel(motors), np.ravel(ik_table), np.ravel(constants)])


@njit(cache=True)
def _rk4_stage_ik(ws: Array) -> bool:  # pragma: no cover - compiled
    """The inverse kinematics of the stage state into the joint angles; whether both reach."""
    columns = int(ws[1])
    table = ws[_RK4_IK : _RK4_IK + 2 * columns].reshape(2, columns)
    return closed_chain_ik_into(
        ws[RK4_STAGE : RK4_STAGE + 12], table, ws[RK4_Q : RK4_Q + 6], ws[_RK4_COS : _RK4_COS + 2]
    )


@njit(cache=True)
def rk4_start(
    y: Array, k1: Array, qd: Array, v: Array, h: float, ws: Array
) -> bool:  # pragma: no cover - compiled
    """Start an RK4 step at ``y`` whose first stage ``k1`` (12,) is known; stage 2's state.

    With ``qd`` (6,) [rad/s] given (not empty), ``k1``'s current rates are those of the
    voltages ``v`` (``loop_rate_into`` at the joint rates ``qd`` of ``y``, as the delayed
    loop replaces them); otherwise ``k1`` is taken as it is. Then the stage state
    ``y + (h / 2) k1`` (as ``axpy``) and its IK.

    Returns:
        Whether both arms reach the stage state.
    """
    ws[0] = h
    for i in range(12):
        ws[RK4_Y + i] = y[i]
        ws[RK4_K + i] = k1[i]
    for i in range(6):
        ws[RK4_V + i] = v[i]
    k = ws[RK4_K : RK4_K + 12]
    if qd.shape[0]:
        motors = ws[_RK4_MOTORS:_RK4_IK].reshape(4, 6)
        loop_rate_into(ws[RK4_Y : RK4_Y + 12], k[3:6], qd, ws[RK4_V : RK4_V + 6], np.empty(0),
                       motors, k)  # fmt: skip
    a = 0.5 * h
    for i in range(12):
        ws[RK4_STAGE + i] = ws[RK4_Y + i] + a * k[i]
    return _rk4_stage_ik(ws)


@njit(cache=True)
def rk4_stage(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    tau_d: Array,
    ws: Array,
    stage: int,
) -> bool:  # pragma: no cover - compiled
    """One RK4 stage of the plant at the stage state, from its Pinocchio terms.

    ``k_(stage + 1) = dy/dt`` at the stage state (``plant_state_rate_block``, the held
    voltages, ``tau_d`` (6,) [N m] at the stage's time); then, for ``stage`` 0 and 1, the
    stage state ``y + (h / 2) k`` and for 2 ``y + h k`` (as ``axpy``); for 3 and 4 the step
    ``y + (h / 6) (k1 + 2 k2 + 2 k3 + k4)`` (as ``rk4_combine``) into ``y``, and for 3 (another
    step follows) the stage state set to it. The IK of the new stage state follows (not for 4).

    Args:
        velocity: The velocity block of the stage state.
        M: Joint-space inertia from ``crba``.
        h: Nonlinear effects ``C qd + G`` [N m].
        bias1: Classical acceleration (6,) of end effector 1 at ``qdd = 0``.
        bias2: Same for end effector 2.
        tau_d: Disturbance torques (6,) [N m] at the stage's time.
        ws: The RK4 workspace.
        stage: 0-3 as above; 4 is stage 3 of the last step.

    Returns:
        Whether both arms reach the new stage state (true for 4).
    """
    s = 3 if stage == 4 else stage
    k = ws[RK4_K + 12 * s : RK4_K + 12 * s + 12]
    columns = int(ws[1])
    constants = ws[_RK4_IK + 2 * columns :]
    motors = ws[_RK4_MOTORS:_RK4_IK].reshape(4, 6)
    plant_state_rate_block(velocity, M, h, bias1, bias2, ws[RK4_STAGE : RK4_STAGE + 12],
                           ws[RK4_V : RK4_V + 6], tau_d, constants, motors, k)  # fmt: skip
    step = ws[0]
    if s < 3:
        a = step if s == 2 else 0.5 * step
        for i in range(12):
            ws[RK4_STAGE + i] = ws[RK4_Y + i] + a * k[i]
        return _rk4_stage_ik(ws)
    c = step / 6.0
    for i in range(12):
        y_i = ws[RK4_Y + i] + c * (
            ws[RK4_K + i] + 2.0 * ws[RK4_K + 12 + i] + 2.0 * ws[RK4_K + 24 + i] + k[i]
        )
        ws[RK4_Y + i] = y_i
        ws[RK4_STAGE + i] = y_i
    if stage == 4:
        return True
    return _rk4_stage_ik(ws)


@njit(cache=True)
def rk4_last_stage(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    tau_d: Array,
    ws: Array,
    z: Array,
    period: float,
    dz: Array,
    out: Array,
) -> None:  # pragma: no cover - compiled
    """:func:`rk4_stage` 4 (the last stage of the last step), then ``euler_state`` into ``out``.

    ``out`` (12 + n,) receives ``[y_next, z + period dz]``: the next loop state of a sample
    (the plant by RK4, the controller's states ``z`` (n,) by forward Euler).
    """
    rk4_stage(velocity, M, h, bias1, bias2, tau_d, ws, 4)
    for i in range(12):
        out[i] = ws[RK4_Y + i]
    for i in range(z.shape[0]):
        out[12 + i] = z[i] + period * dz[i]


@njit(cache=True)
def rk4_paper_stage(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    tau_d: Array,
    ws: Array,
    stage: int,
    t: float,
    scale: float,
) -> bool:  # pragma: no cover - compiled
    """:func:`rk4_stage` after writing the paper's disturbance (84) at ``t`` into ``tau_d``.

    ``scale`` is the disturbance's; the same ``paper_disturbance_into`` its ``write_into``
    calls, in the stage's compiled call instead of one of its own.
    """
    paper_disturbance_into(t, scale, tau_d)
    return rk4_stage(velocity, M, h, bias1, bias2, tau_d, ws, stage)


@njit(cache=True)
def rk4_paper_last_stage(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    tau_d: Array,
    ws: Array,
    t: float,
    scale: float,
    z: Array,
    period: float,
    dz: Array,
    out: Array,
) -> None:  # pragma: no cover - compiled
    """:func:`rk4_last_stage` after writing the paper's disturbance (84) at ``t`` (as above)."""
    paper_disturbance_into(t, scale, tau_d)
    rk4_last_stage(velocity, M, h, bias1, bias2, tau_d, ws, z, period, dz, out)
