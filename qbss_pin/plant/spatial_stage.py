"""One RK4 stage of the spatial plant in one compiled call (the sampled loop's hot path).

:func:`spatial_rk4_stage` evaluates what :meth:`SpatialPlant.state_derivative
<qbss_pin.plant.spatial_plant.SpatialPlant.state_derivative>` gives at a stage state under held
voltages, through the same kernels in the same order, and the next stage's state:

- the disturbance (84) at the stage time, the pattern repeated along each arm and scaled
  (:meth:`PaperDisturbance._pattern_into <qbss_pin.plant.disturbance.PaperDisturbance>`),
  or the torques given;
- ``tau_net = K_t I - tau_d`` and the mechanics
  (:func:`~qbss_pin.model.spatial_kernels.spatial_mechanics`: warm-started IK, joint rates,
  the closed-chain dynamics);
- ``dy/dt`` (:func:`~qbss_pin.model.spatial_kernels.spatial_state_rate`: the pose rate, the
  quaternion rate, ``Vdot``, the self-motion rates and ``(v - R I - K_e qd) / L``);
- the next stage state ``y0 + c dy/dt`` (NumPy's ``y0 + c * dy``, bitwise).

Each step is the expression of the Python path it replaces, operation for operation, so a
stage gives the numbers of ``state_derivative`` and the loop's ``axpy`` bit for bit (tested).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from qbss_pin.model.spatial_kernels import I_AT, OK, spatial_mechanics, spatial_state_rate
from qbss_pin.plant.kernels import paper_pattern_into

__all__ = ["paper_pattern_into", "spatial_mechanics_at", "spatial_rk4_stage"]


@njit(cache=True)
def spatial_mechanics_at(
    t: float,
    y: np.ndarray,
    pattern: bool,
    arm_joints: np.ndarray,
    scales: np.ndarray,
    tau_d: np.ndarray,
    torque_per_ampere: np.ndarray,
    seed: np.ndarray,
    chain: np.ndarray,
    frames: np.ndarray,
    grasps: np.ndarray,
    limits: np.ndarray,
    inertias: np.ndarray,
    reflected: np.ndarray,
    layout: np.ndarray,
    parameters: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    work: np.ndarray,
    dynamics: np.ndarray,
    tau: np.ndarray,
    tau_net: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """The disturbance at ``t`` [s], the motor torques and the mechanics of ``y``: one call.

    The first half of :func:`spatial_rk4_stage` (its arguments): ``tau = K_t I`` into ``tau``
    (n,) [N m], ``tau_net = tau - tau_d`` and
    :func:`~qbss_pin.model.spatial_kernels.spatial_mechanics`, what the plant's
    ``_fast_mechanics`` computes with NumPy between its kernels, bitwise. ``tau`` may be
    ``tau_net`` itself (the stage keeps only ``tau_net``).

    Returns:
        The mechanics' status (:data:`~qbss_pin.model.spatial_kernels.OK` or why not).
    """
    if pattern:
        paper_pattern_into(t, arm_joints, scales, tau_d)
    i_at = layout[I_AT]
    for k in range(q.shape[0]):
        torque = torque_per_ampere[k] * y[i_at + k]
        tau[k] = torque
        tau_net[k] = torque - tau_d[k]
    return spatial_mechanics(y, seed, tau_net, chain, frames, grasps, limits, inertias,
                             reflected, layout, parameters, q, qd, work, dynamics)  # fmt: skip


@njit(cache=True)
def spatial_rk4_stage(
    t: float,
    y: np.ndarray,
    v: np.ndarray,
    c: float,
    y0: np.ndarray,
    pattern: bool,
    arm_joints: np.ndarray,
    scales: np.ndarray,
    tau_d: np.ndarray,
    torque_per_ampere: np.ndarray,
    seed: np.ndarray,
    chain: np.ndarray,
    frames: np.ndarray,
    grasps: np.ndarray,
    limits: np.ndarray,
    inertias: np.ndarray,
    reflected: np.ndarray,
    layout: np.ndarray,
    parameters: np.ndarray,
    motors: np.ndarray,
    self_motion: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    work: np.ndarray,
    dynamics: np.ndarray,
    tau_net: np.ndarray,
    dy: np.ndarray,
    y_next: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """``dy/dt`` at the stage state ``y`` and time ``t`` [s], and ``y0 + c dy/dt``.

    Args:
        t: The stage time [s].
        y: The stage state (the plant's layout).
        v: The applied voltages (n,) [V] (the drives' voltages: saturated, no current band).
        c: The next stage's step [s] (``h/2``, ``h``; any value for the last stage).
        y0: The step's initial state.
        pattern: Whether to write the disturbance (84) pattern into ``tau_d``
            (:func:`paper_pattern_into` with ``arm_joints`` and ``scales``); otherwise
            ``tau_d`` is the disturbance at ``t`` as given.
        arm_joints: Joints of arm 1 and arm 2 (2,).
        scales: The pattern's scale per joint (n,).
        tau_d: In/out: the disturbance torques (n,) [N m].
        torque_per_ampere: ``K_t`` per joint (n,) [N m/A].
        seed: The IK's warm start (n,) [rad].
        chain: The joints' table (:func:`~qbss_pin.model.spatial_fast_path.chain_table`).
        frames: The end-effector frames' placements in their joints (2, 12).
        grasps: The grasp placements (2, 12).
        limits: The joint limits (2, n) [rad].
        inertias: The bodies' table (:func:`~qbss_pin.model.spatial_fast_path.inertia_table`).
        reflected: The motors' reflected inertia and damping (2, n).
        layout: The state layout (:func:`~qbss_pin.model.spatial_kernels.spatial_joint_state`).
        parameters: The IK's and the object's parameters (the fast path's).
        motors: Rows ``R`` [ohm], ``L`` [H], ``K_e`` [V s/rad] (3, n).
        self_motion: Indices (r,) in ``q`` of the self-motion joints.
        q: Out: the joint angles (n,) [rad] (the fast path's buffer).
        qd: Out: the joint rates (n,) [rad/s].
        work: Out: the joint-state block (the fast path's).
        dynamics: Out: the dynamics block (``Vdot``, ``F``, ``F_I``, ``qdd``).
        tau_net: Out: ``K_t I - tau_d`` (n,) [N m].
        dy: Out: ``dy/dt``.
        y_next: Out: ``y0 + c dy/dt``.

    Returns:
        :data:`~qbss_pin.model.spatial_kernels.OK`, or the mechanics' status for the Python
        path (``dy`` and ``y_next`` are then undefined).
    """
    status = spatial_mechanics_at(
        t, y, pattern, arm_joints, scales, tau_d, torque_per_ampere, seed, chain, frames, grasps,
        limits, inertias, reflected, layout, parameters, q, qd, work, dynamics, tau_net, tau_net,
    )  # fmt: skip
    if status != OK:
        return status
    spatial_state_rate(y, dynamics, qd, v, motors, self_motion, layout, dy)
    for i in range(y.shape[0]):
        y_next[i] = y0[i] + c * dy[i]
    return OK


@njit(cache=True)
def spatial_rk4_step(
    t: float,
    y: np.ndarray,
    k1: np.ndarray,
    v: np.ndarray,
    h: float,
    arm_joints: np.ndarray,
    scales: np.ndarray,
    tau_d: np.ndarray,
    torque_per_ampere: np.ndarray,
    seed: np.ndarray,
    chain: np.ndarray,
    frames: np.ndarray,
    grasps: np.ndarray,
    limits: np.ndarray,
    inertias: np.ndarray,
    reflected: np.ndarray,
    layout: np.ndarray,
    parameters: np.ndarray,
    motors: np.ndarray,
    self_motion: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    work: np.ndarray,
    dynamics: np.ndarray,
    tau_net: np.ndarray,
    y_next: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """One RK4 step of ``h`` [s] from ``(t, y)`` given its first stage ``k1``: three stages.

    What the sampled loop computes stage by stage, bit for bit: ``y2 = y + (h/2) k1``
    (its ``axpy``), :func:`spatial_rk4_stage` at ``(t + h/2, y2)``, ``(t + h/2, y3)`` and
    ``(t + h, y4)``, each warm-started from the last one's joint angles (the first from
    ``seed``), the disturbance (84) at each stage time (:func:`paper_pattern_into` with
    ``arm_joints`` and ``scales``; ``tau_d`` is its buffer), and ``y_next = y + (h/6) (k1 +
    2 k2 + 2 k3 + k4)`` (its ``rk4_combine``). The other arguments are
    :func:`spatial_rk4_stage`'s; ``q`` holds the last stage's joint angles.

    Returns:
        :data:`~qbss_pin.model.spatial_kernels.OK`, or a stage's status (the caller then
        takes the stages one by one, from ``seed`` again; ``y_next`` is undefined).
    """
    n = y.shape[0]
    half = 0.5 * h
    k2, k3, k4 = np.empty(n), np.empty(n), np.empty(n)
    y2, y3, y4, last = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        y2[i] = y[i] + half * k1[i]
    stages = ((t + half, y2, half, k2, y3), (t + half, y3, h, k3, y4), (t + h, y4, h, k4, last))
    for s, y_s, c, k, y_after in stages:
        status = spatial_rk4_stage(
            s, y_s, v, c, y, True, arm_joints, scales, tau_d, torque_per_ampere, seed, chain,
            frames, grasps, limits, inertias, reflected, layout, parameters, motors,
            self_motion, q, qd, work, dynamics, tau_net, k, y_after,
        )  # fmt: skip
        if status != OK:
            return status
        seed = q  # the next stage starts from this one's solution (read before it is written)
    c6 = h / 6.0
    for i in range(n):
        y_next[i] = y[i] + c6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return OK
