"""The compiled closed-loop right-hand side: plant mechanics, a controller law, (17), dI/dt.

The engine's right-hand side of plant + controller is, in general, a chain of Python calls:
the plant's mechanics, its :class:`~qbss_pin.plant.measurements.Measurements`, the
controller's ``evaluate``, the voltage limit and the assembly of ``dY/dt``. Each link is
compiled, but the calls between them cost about as much as the Pinocchio calls themselves.

A controller shipped with the package also describes its law as a
:class:`~qbss_pin.control.compiled_law.CompiledLaw` whose law kernel is one of
:mod:`qbss_pin.control.kernels`. For each such kernel this module holds a ``rate``
(:data:`RATES`) that runs, in **one** compiled call after the Pinocchio calls, the plant's
mechanics (:func:`loop_mechanics`), the law, and the voltage map (17) with the limit and the
armature circuits (:func:`loop_assembly`), on two flat workspaces: the plant's
(:func:`plant_workspace`, laid out here) and the law's (laid out in
:mod:`qbss_pin.control.kernels`). It computes the same numbers in the same order as the chain
of calls, bit for bit (``tests/test_loop_kernel.py``); the engine uses it when the sensors are
ideal (the measurements are then the true state) and neither the controller nor the plant
overrides what the law reproduces. Any other controller, a noisy sensor or a subclass takes
the general path, unchanged.

Plant workspace layout (:func:`plant_workspace`): ``tau_d`` (6) at :data:`TAU_D`, the motor
table (4 x 6: ``K_t``, ``R``, ``L``, ``K_e``), the grasp offsets (2 x 2) [m], the voltage limit
[V] (``inf`` for none), then the outputs of the last ``rate`` call: the applied voltages (6)
[V] at :data:`APPLIED` (the sampled-data loop holds them over the sample), the mechanics
``tau, xdd_o, F, F_I`` (21) at :data:`MECHANICS` and the commanded voltages (6) [V] at
:data:`COMMANDS` (a recorded sample reads them), then the cell's kernel constants.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numpy.typing import NDArray

from qbss_pin.control.kernels import observer_loop_law, pid_loop_law, weight_state_loop_law
from qbss_pin.model.kernels import task_space_voltages_from_jacobians
from qbss_pin.plant.kernels import MECHANICS_BLOCK, plant_mechanics_into

if TYPE_CHECKING:
    from qbss_pin.plant.cooperative_plant import CooperativePlant

Array = NDArray[np.float64]

#: Slice of the disturbance torques ``tau_d(t)`` (6,) [N m] in the plant workspace.
TAU_D = slice(0, 6)
_MOTORS = 6  # (4, 6) motor table
_OFFSETS = 30  # (2, 2) grasp offsets [m]
_LIMIT = 34  # voltage limit [V]
_APPLIED = 35  # (6,) applied voltages [V] of the last ``rate`` call (an output)
#: Slice of the applied (limited) voltages (6,) [V] of the last ``rate`` call (an output).
APPLIED = slice(_APPLIED, _APPLIED + 6)
_MECHANICS = _APPLIED + 6  # tau (6), xdd_o (3), F (6), F_I (6) of the last ``rate`` call
#: Slice of the last ``rate`` call's mechanics (an output), laid out as the mechanics block
#: (:data:`~qbss_pin.plant.kernels.MECHANICS_BLOCK`): motor torques ``tau`` (6) [N m],
#: object acceleration ``xdd_o`` (3), grasp wrenches ``F`` (6) and their internal part
#: ``F_I`` (6) [N, N, N m].
MECHANICS = slice(_MECHANICS, _MECHANICS + MECHANICS_BLOCK)
_COMMANDS = _MECHANICS + MECHANICS_BLOCK
#: Slice of the commanded voltages (6,) [V] of the last ``rate`` call, before the limit.
COMMANDS = slice(_COMMANDS, _COMMANDS + 6)
_CONSTANTS = _COMMANDS + 6  # the cell's kernel constants (see closed_chain_acceleration)


def plant_workspace(plant: CooperativePlant) -> Array:
    """The plant workspace of ``plant`` (see the module docstring); ``tau_d`` zero for now.

    From the plant's motor table (``K_t`` [N m/A], ``R`` [ohm], ``L`` [H], ``K_e`` [V s/rad]),
    its cell's grasp offsets [m] and kernel constants, and its voltage limit [V].
    """
    limit = np.inf if plant.voltage_limit is None else float(plant.voltage_limit)
    outputs = np.zeros(6 + MECHANICS_BLOCK + 6)  # applied voltages, mechanics, commands
    return np.concatenate(
        [np.zeros(6), np.ravel(plant._motor_table), np.ravel(plant.cell.grasp_offsets), [limit],
         outputs, np.ravel(plant._constants)]
    )  # fmt: skip


@njit(cache=True)
def loop_mechanics(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    y: Array,
    plant_ws: Array,
) -> tuple[Array, Array]:  # pragma: no cover - compiled
    """The plant's mechanics at ``y``: ``plant_mechanics_block`` on the workspaces.

    Writes ``tau, xdd_o, F, F_I`` into ``plant_ws[MECHANICS]`` and returns the views
    ``(xdd_o, F_I)`` that the law reads.

    Args:
        velocity: The velocity block of the plant state.
        M: Joint-space inertia from ``crba``.
        h: Nonlinear effects ``C qd + G`` [N m].
        bias1: Classical acceleration (6,) of end effector 1 at ``qdd = 0``.
        bias2: Same for end effector 2.
        y: Starts with the plant state ``[x_o, xd_o, I]`` (12,).
        plant_ws: The plant workspace.

    Returns:
        ``xdd_o`` (3,) [m/s^2, m/s^2, rad/s^2] and the internal part ``F_I`` (6,) of the
        grasp wrenches [N, N, N m].
    """
    m = _MECHANICS
    tau, xdd = plant_ws[m : m + 6], plant_ws[m + 6 : m + 9]  # the mechanics block's layout
    F, F_I = plant_ws[m + 9 : m + 15], plant_ws[m + 15 : m + 21]
    plant_mechanics_into(
        velocity[18:36].reshape(2, 3, 3), velocity[36:54].reshape(2, 3, 3), velocity[54:60], M,
        h, bias1, bias2, velocity[60:64].reshape(2, 2), y[5], y[6:12], plant_ws[0:6],
        plant_ws[_CONSTANTS:], plant_ws[_MOTORS:_OFFSETS].reshape(4, 6), tau, xdd, F, F_I,
    )  # fmt: skip
    return xdd, F_I


@njit(cache=True)
def loop_assembly(
    velocity: Array, y: Array, plant_ws: Array, u: Array, F_Ic: Array, xdd: Array, out: Array
) -> float:  # pragma: no cover - compiled
    """Voltages (17), the voltage limit, ``dI/dt`` and the rest of ``dY/dt``; its sum.

    ``v = J_e^T (pinv(J_o^T) u + F_Ic)`` at the plant's Jacobians and orientation, clipped to
    the limit as ``numpy.clip`` clips (a NaN stays NaN), then ``L dI/dt = v - R I - K_e qd``.
    ``out[12:]`` holds the controller's ``dz/dt`` already (the law wrote it). The commanded
    voltages go to ``plant_ws[COMMANDS]``, the applied ones to ``plant_ws[APPLIED]``.

    Returns:
        A sum of ``out``, in four interleaved parts (non-finite when any entry is).
    """
    v = task_space_voltages_from_jacobians(
        velocity[0:18].reshape(2, 3, 3), y[2], plant_ws[_OFFSETS:_LIMIT].reshape(2, 2), u, F_Ic
    )
    limit = plant_ws[_LIMIT]
    motors = plant_ws[_MOTORS:_OFFSETS].reshape(4, 6)
    qd = velocity[54:60]
    for k in range(3):
        out[k] = y[3 + k]
        out[3 + k] = xdd[k]
    for k in range(6):
        vk = v[k]
        plant_ws[_COMMANDS + k] = vk
        if vk < -limit:
            vk = -limit
        elif vk > limit:
            vk = limit
        plant_ws[_APPLIED + k] = vk
        out[6 + k] = (vk - motors[1, k] * y[6 + k] - motors[3, k] * qd[k]) / motors[2, k]
    # four running sums, not one: only the finiteness is used, and a single chain of 100+
    # dependent additions would cost more than the rest of the assembly
    s0 = s1 = s2 = s3 = 0.0
    n = out.shape[0]
    k = 0
    while k + 4 <= n:
        s0 += out[k]
        s1 += out[k + 1]
        s2 += out[k + 2]
        s3 += out[k + 3]
        k += 4
    while k < n:
        s0 += out[k]
        k += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True)
def loop_rate_into(
    y: np.ndarray,
    xdd: np.ndarray,
    qd: np.ndarray,
    v: np.ndarray,
    dz: np.ndarray,
    motors: np.ndarray,
    out: np.ndarray,
) -> float:  # pragma: no cover - compiled
    """Assemble the closed-loop state derivative ``[xd_o, xdd_o, dI/dt, dz/dt]``.

    ``L dI/dt = v - R I - K_e qd`` (DESIGN section 2) for the applied voltages ``v``.

    Args:
        y: Plant state (12,) ``[x_o, xd_o, I]``.
        xdd: Object acceleration (3,) [m/s^2, m/s^2, rad/s^2].
        qd: Joint rates (6,) [rad/s].
        v: Applied voltages (6,) [V].
        dz: Controller state derivative (n,).
        motors: (4, 6) rows ``K_t`` [N m/A], ``R`` [ohm], ``L`` [H], ``K_e`` [V s/rad].
        out: Output (12 + n,).

    Returns:
        The sum of ``out`` (non-finite when any entry is).
    """
    for k in range(3):
        out[k] = y[3 + k]
        out[3 + k] = xdd[k]
    for k in range(6):
        out[6 + k] = (v[k] - motors[1, k] * y[6 + k] - motors[3, k] * qd[k]) / motors[2, k]
    for k in range(dz.shape[0]):
        out[12 + k] = dz[k]
    total = 0.0
    for k in range(out.shape[0]):
        total += out[k]
    return total


# ---------------------------------------------------------------------- the rates
# One per law kernel of qbss_pin.control.kernels: the mechanics, the law, the assembly.
# Each is ``rate(velocity, M, h, bias1, bias2, Y, plant_ws, law_ws, out) -> float``: it writes
# ``dY/dt`` into ``out`` and returns a sum of it (non-finite when any entry is); ``velocity``
# is the plant's velocity block (:data:`~qbss_pin.model.kernels.VELOCITY_BLOCK`), ``M, h,
# bias1, bias2`` the Pinocchio terms of the cell's chain terms, ``Y`` the loop state.


@njit(cache=True)
def weight_state_rate(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    Y: Array,
    plant_ws: Array,
    law_ws: Array,
    out: Array,
) -> float:  # pragma: no cover - compiled
    """Plant + ``full``/``full-filtered`` ``dY/dt`` in one call."""
    xdd, F_I = loop_mechanics(velocity, M, h, bias1, bias2, Y, plant_ws)
    u, F_Ic = weight_state_loop_law(Y, F_I, law_ws, out[12:])
    return loop_assembly(velocity, Y, plant_ws, u, F_Ic, xdd, out)  # fmt: skip


@njit(cache=True)
def observer_rate(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    Y: Array,
    plant_ws: Array,
    law_ws: Array,
    out: Array,
) -> float:  # pragma: no cover - compiled
    """Plant + ``observer`` ``dY/dt`` in one call."""
    xdd, F_I = loop_mechanics(velocity, M, h, bias1, bias2, Y, plant_ws)
    u, F_Ic = observer_loop_law(Y, F_I, law_ws, out[12:])
    return loop_assembly(velocity, Y, plant_ws, u, F_Ic, xdd, out)  # fmt: skip


@njit(cache=True)
def pid_rate(
    velocity: Array,
    M: Array,
    h: Array,
    bias1: Array,
    bias2: Array,
    Y: Array,
    plant_ws: Array,
    law_ws: Array,
    out: Array,
) -> float:  # pragma: no cover - compiled
    """Plant + task-space PID ``dY/dt`` in one call."""
    xdd, F_I = loop_mechanics(velocity, M, h, bias1, bias2, Y, plant_ws)
    u, F_Ic = pid_loop_law(Y, F_I, law_ws, out[12:])
    return loop_assembly(velocity, Y, plant_ws, u, F_Ic, xdd, out)  # fmt: skip


#: The rate of each law kernel the engine can run in one call (any other: the general path).
RATES: dict[Callable[..., object], Callable[..., float]] = {
    weight_state_loop_law: weight_state_rate,
    observer_loop_law: observer_rate,
    pid_loop_law: pid_rate,
}
