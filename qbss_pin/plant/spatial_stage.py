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

import math

import numpy as np
from numba import njit

from qbss_pin.model.spatial_kernels import I_AT, OK, spatial_mechanics, spatial_state_rate


@njit(cache=True)
def paper_pattern_into(
    t: float, arm_joints: np.ndarray, scales: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """(84) repeated along each arm, times the per-joint scales, into ``out`` (n,) [N m].

    ``[0.4 cos 2t, 0.1 sin t + cos 2t, 0.2 sin t]`` on joints ``0, 1, 2, 3, ...`` of each arm
    (joint ``j`` takes entry ``j mod 3``), each times ``scales[k]``: what
    ``PaperDisturbance._pattern_into`` computes, bitwise.
    """
    s, c2 = math.sin(t), math.cos(2.0 * t)
    k = 0
    for arm in range(arm_joints.shape[0]):
        for j in range(arm_joints[arm]):
            r = j % 3
            if r == 0:
                signal = 0.4 * c2
            elif r == 1:
                signal = 0.1 * s + c2
            else:
                signal = 0.2 * s
            out[k] = signal * scales[k]
            k += 1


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
    if pattern:
        paper_pattern_into(t, arm_joints, scales, tau_d)
    i_at = layout[I_AT]
    for k in range(q.shape[0]):
        tau_net[k] = torque_per_ampere[k] * y[i_at + k] - tau_d[k]
    status = spatial_mechanics(y, seed, tau_net, chain, frames, grasps, limits, inertias,
                               reflected, layout, parameters, q, qd, work, dynamics)  # fmt: skip
    if status != OK:
        return status
    spatial_state_rate(y, dynamics, qd, v, motors, self_motion, layout, dy)
    for i in range(y.shape[0]):
        y_next[i] = y0[i] + c * dy[i]
    return OK
