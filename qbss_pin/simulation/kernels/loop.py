"""The compiled closed-loop right-hand side: plant mechanics, a controller law, (17), dI/dt.

The engine's right-hand side of plant + controller is, in general, a chain of Python calls:
the plant's mechanics, its :class:`~qbss_pin.plant.cooperative_plant.Measurements`, the controller's
``evaluate``, the voltage limit and the assembly of ``dY/dt``. Each link is compiled, but
the calls between them cost about as much as the Pinocchio calls themselves.

A controller shipped with the package also offers its law as a :class:`LoopLaw`: a compiled
``rate`` function that runs the plant's mechanics after the Pinocchio calls
(:func:`loop_mechanics`), the law and the voltage map (17) with the limit and the armature
circuits (:func:`loop_assembly`) in **one** call, on two flat workspaces (the plant's,
:func:`plant_workspace`, and the law's). It computes the same numbers in the same order as
the chain of calls, bit for bit (``tests/test_loop_kernel.py``); the engine uses it when the
sensors are ideal (the measurements are then the true state) and neither the controller nor
the plant overrides what the law reproduces. Any other controller, a noisy sensor or a
subclass takes the general path, unchanged.

Plant workspace layout (:func:`plant_workspace`): ``tau_d`` (6) at :data:`TAU_D`, the motor
table (4 x 6: ``K_t``, ``R``, ``L``, ``K_e``), the grasp offsets (2 x 2) [m], the voltage limit
[V] (``inf`` for none), then the outputs of the last ``rate`` call: the applied voltages (6)
[V] at :data:`APPLIED` (the sampled-data loop holds them over the sample), the mechanics
``tau, xdd_o, F, F_I`` (21) at :data:`MECHANICS` and the commanded voltages (6) [V] at
:data:`COMMANDS` (a recorded sample reads them), then the cell's kernel constants.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from qbss_pin.approximation.regressor import Regressor
from qbss_pin.model.kernels import (
    MECHANICS_BLOCK,
    plant_mechanics_into,
    task_space_voltages_from_jacobians,
)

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
#: (:data:`~qbss_pin.model.kernels.MECHANICS_BLOCK`): motor torques ``tau`` (6) [N m],
#: object acceleration ``xdd_o`` (3), grasp wrenches ``F`` (6) and their internal part
#: ``F_I`` (6) [N, N, N m].
MECHANICS = slice(_MECHANICS, _MECHANICS + MECHANICS_BLOCK)
_COMMANDS = _MECHANICS + MECHANICS_BLOCK
#: Slice of the commanded voltages (6,) [V] of the last ``rate`` call, before the limit.
COMMANDS = slice(_COMMANDS, _COMMANDS + 6)
_CONSTANTS = _COMMANDS + 6  # the cell's kernel constants (see closed_chain_acceleration)


class LoopLaw(NamedTuple):
    """A controller law the engine can run inside one compiled right-hand side.

    Attributes:
        rate: Compiled ``rate(velocity, M, h, bias1, bias2, Y, plant_ws, law_ws, out) ->
            float``: writes ``dY/dt`` of plant + controller into ``out`` and returns a sum of
            it (non-finite when any entry is). ``velocity`` is the plant's velocity block
            (:data:`~qbss_pin.model.kernels.VELOCITY_BLOCK`), ``M, h, bias1, bias2``
            the Pinocchio terms of :meth:`~qbss_pin.CooperativeCell.chain_terms`, ``Y`` the
            loop state ``[y (12), z]``.
        workspace: The law's parameters and time-dependent values (``law_ws``), read when
            the run starts; the engine passes it to ``rate``.
        at_time: Writes the values that depend on time only (reference, regressor) for
            ``t`` [s] into ``workspace``; the engine calls it at each new time.
        signals: ``signals(t, Y)``: the controller's recorded signals (what its
            ``evaluate_recorded`` returns) after a ``rate`` call at ``(t, Y)``, from the
            law's outputs in ``workspace`` (arrays may be views of it: the engine copies
            them). ``None`` when the controller records through its own methods (a subclass
            overrides them); the engine then records through ``evaluate_recorded``.
        reference: A (3, 3) view of ``workspace`` whose rows are the controller's
            ``reference(t)`` (``x_d``, ``xd_d``, ``xdd_d``) at the last ``at_time``, which a
            recorded sample reads; ``None``: the engine calls ``reference(t)``.
    """

    rate: Callable[..., float]
    workspace: Array
    at_time: Callable[[float], None]
    signals: Callable[[float, Array], dict[str, Array]] | None = None
    reference: Array | None = None


def plant_workspace(
    motors: Array, grasp_offsets: Array, voltage_limit: float | None, constants: Array
) -> Array:
    """The plant workspace (see the module docstring); ``tau_d`` zero until the first time.

    Args:
        motors: (4, 6) rows ``K_t`` [N m/A], ``R`` [ohm], ``L`` [H], ``K_e`` [V s/rad].
        grasp_offsets: (2, 2) grasp offsets ``r_i`` in the object frame [m].
        voltage_limit: Largest voltage magnitude [V], or ``None``.
        constants: The cell's kernel constants.
    """
    limit = np.inf if voltage_limit is None else float(voltage_limit)
    outputs = np.zeros(6 + MECHANICS_BLOCK + 6)  # applied voltages, mechanics, commands
    return np.concatenate(
        [np.zeros(6), np.ravel(motors), np.ravel(grasp_offsets), [limit], outputs,
         np.ravel(constants)]
    )  # fmt: skip


def reference_writer(controller: object, workspace: Array) -> tuple[Callable[[float], None], Array]:
    """``at_time``'s first part, ``controller.reference(t)`` into ``workspace[0:9]``.

    Returns:
        ``(write, rows)``: ``write(t)`` and the (3, 3) view ``rows`` it writes (``x_d``,
        ``xd_d``, ``xdd_d``), the :attr:`LoopLaw.reference` of the law. ``write`` goes
        straight through the trajectory's ``write_into`` (the shipped paths have one) when
        the controller's ``reference`` is the base one, ``trajectory.evaluate(t)`` (the
        caller checks); otherwise through ``reference``.
    """
    into = getattr(getattr(controller, "trajectory", None), "write_into", None)
    rows = workspace[0:9].reshape(3, 3)
    if into is not None:
        return (lambda t: into(t, rows)), rows
    reference = controller.reference  # type: ignore[attr-defined]

    def write(t: float) -> None:
        x_d, xd_d, xdd_d = reference(t)
        rows[0], rows[1], rows[2] = x_d, xd_d, xdd_d

    return write, rows


def regressor_writer(regressor: object) -> Callable[[float, Array, Array], None]:
    """``at_time``'s second part: ``write(t, Z, Z_dot)``, the regressor at ``t`` into them.

    The regressor's ``write_into`` when it is a :class:`~qbss_pin.approximation.regressor.Regressor` with
    its own ``evaluate`` (whose time and phase inputs are ``write_into``); otherwise through
    ``evaluate(t, 0, 0)``. For the time and phase inputs (the compiled laws' domain).
    """
    if uses_definitions_of(regressor, Regressor, ("evaluate", "write_into", "_time_input")):
        return regressor.write_into  # type: ignore[attr-defined]
    zeros = np.zeros(3)

    def write(t: float, Z: Array, Z_dot: Array) -> None:
        Z[:], Z_dot[:] = regressor.evaluate(t, zeros, zeros)  # type: ignore[attr-defined]

    return write


def uses_definitions_of(obj: object, owner: type, names: tuple[str, ...]) -> bool:
    """True when ``type(obj)`` uses ``owner``'s own ``names`` (no subclass overrides them)."""
    cls = type(obj)
    return isinstance(obj, owner) and all(getattr(cls, n) is getattr(owner, n) for n in names)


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
