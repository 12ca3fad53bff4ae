"""Before a run: both arms reach the initial pose and the whole path, within their joint limits.

Every sampled desired pose is solved with the closed-chain IK; each joint angle (the
equivalent within the joint's wrap window, which lies inside its position limits when they
allow: :func:`~qbss_pin.model.planar_arm.wrap_centre`) must be within the URDF's position
limits, and a path that comes close to a singular configuration is warned about.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qbss_pin.control.trajectories import Trajectory
from qbss_pin.errors import JointLimitError, ParameterError, UnreachablePoseError, WorkspaceError
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.studies.builders import build_cell, build_trajectory
from qbss_pin.studies.scenario import Scenario
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]


class NearSingularPathWarning(UserWarning):
    """The desired path passes close to a singular arm configuration."""


#: Sampling step of the workspace check along the desired path [s].
WORKSPACE_CHECK_STEP = 0.01


#: Jacobian condition number above which the workspace check warns.
CONDITION_WARNING = 1e3


@dataclass(frozen=True)
class WorkspaceCheck:
    """Result of :func:`check_workspace`.

    Attributes:
        samples: Number of path samples checked.
        max_condition_number: Largest arm-Jacobian condition number along the path.
        worst_time: Time of that largest condition number [s].
        worst_arm: Arm (1 or 2) with that largest condition number.
    """

    samples: int
    max_condition_number: float
    worst_time: float
    worst_arm: int


@checked_arguments
def check_workspace(
    scenario: Scenario,
    cell: CooperativeCell | None = None,
    step: float = WORKSPACE_CHECK_STEP,
    condition_warning: float = CONDITION_WARNING,
) -> WorkspaceCheck:
    """Check, before a run, that both arms reach the initial pose and the whole desired path.

    The initial pose ``x_d(0) + initial_offset`` and the desired pose every ``step`` seconds
    over ``[0, horizon]`` are solved with the closed-chain IK; a
    :class:`NearSingularPathWarning` is issued if an arm Jacobian's condition number exceeds
    ``condition_warning`` at a sample.

    Args:
        scenario: The study settings (trajectory, offset, horizon, cell).
        cell: The cell (built from the scenario if omitted).
        step: Sampling step along the path [s].
        condition_warning: Condition number above which to warn (dimensionless).

    Returns:
        A :class:`WorkspaceCheck`: the samples checked, the largest arm-Jacobian condition
        number, its time [s] and its arm.

    Raises:
        UnreachablePoseError: The initial object pose is out of reach (names the arm and the
            shortfall [m]).
        WorkspaceError: The desired path leaves a workspace; names the first unreachable
            sampled time [s], the arm and the shortfall [m].
        JointLimitError: The initial pose or the path needs a joint outside its position
            limits; names the arm, the joint, the first sampled time [s], the value and the
            limit [rad].

    Examples:
        >>> import qbss_pin as qp
        >>> check = qp.check_workspace(qp.load_scenario("paper"))
        >>> check.samples, round(check.max_condition_number, 1), check.worst_arm
        (2001, 4.8, 1)
    """
    for name, value in (("step", step), ("condition_warning", condition_warning)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f"{name} = {value!r} is invalid: a finite number > 0")
    cell = cell if cell is not None else build_cell(scenario)
    trajectory = build_trajectory(scenario)
    offset = np.array(scenario.trajectory.initial_offset)
    x0 = trajectory.evaluate(0.0)[0] + offset
    try:
        q0 = cell.ik(x0)
    except UnreachablePoseError as exc:
        raise UnreachablePoseError(
            f"initial object pose ({x0[0]:.4g}, {x0[1]:.4g}, {x0[2]:.4g}) = x_d(0) + "
            f"trajectory.initial_offset is unreachable for arm {exc.arm} by "
            f"{exc.shortfall:.3g} m; move the arm's base, change the offset or the cell "
            f"({exc})",
            arm=exc.arm,
            shortfall=exc.shortfall,
        ) from exc
    _check_joint_limits(
        cell, q0, None, f"the initial object pose ({x0[0]:.4g}, {x0[1]:.4g}, {x0[2]:.4g})"
    )
    horizon = scenario.simulation.horizon
    times = np.arange(0.0, horizon + 0.5 * step, step)
    poses = _path_poses(trajectory, times)
    joints = np.zeros((len(times), 6))
    reached, unreachable = 0, None  # samples solved; the first unreachable one's error
    while reached < len(times) and unreachable is None:
        rows, k = cell.ik_rows(poses[reached:])
        joints[reached : reached + k] = rows[:k]
        reached += k
        if reached < len(times):
            try:  # the reference solver decides, and names the arm and the shortfall
                joints[reached] = cell.ik(poses[reached])
                reached += 1
            except UnreachablePoseError as exc:
                unreachable = exc

    def where(k: int) -> str:
        x_d = poses[k]
        return (
            f"the desired path ({scenario.trajectory.name}) first at t = {times[k]:.3f} s "
            f"(x_d = ({x_d[0]:.4g}, {x_d[1]:.4g}, {x_d[2]:.4g}))"
        )

    outside = _first_outside_limits(cell, joints[:reached])  # an earlier sample fails first
    if outside is not None:
        _check_joint_limits(cell, joints[outside], float(times[outside]), where(outside))
    if unreachable is not None:
        t, x_d, exc = float(times[reached]), poses[reached], unreachable
        raise WorkspaceError(
            f"the desired path ({scenario.trajectory.name}) leaves the workspace of arm "
            f"{exc.arm} first at t = {t:.3f} s (x_d = ({x_d[0]:.4g}, {x_d[1]:.4g}, "
            f"{x_d[2]:.4g})), out of reach by {exc.shortfall:.3g} m; the cell "
            f"{scenario.cell!r} does not cover the path ({exc})",
            arm=exc.arm,
            shortfall=exc.shortfall,
            time=t,
        ) from exc
    kappa = cell.jacobian_condition_number_rows(joints)  # (samples, arm)
    k, arm = np.unravel_index(int(np.argmax(np.nan_to_num(kappa, nan=-np.inf))), kappa.shape)
    worst = (float(kappa[k, arm]), float(times[k]), int(arm) + 1)  # first sample, first arm
    if worst[0] > condition_warning:
        warnings.warn(
            f"the desired path brings arm {worst[2]} close to a singular configuration: "
            f"Jacobian condition number {worst[0]:.3g} at t = {worst[1]:.3f} s (warning "
            f"above {condition_warning:g}); expect large joint rates and voltages",
            NearSingularPathWarning,
            stacklevel=2,
        )
    return WorkspaceCheck(len(times), worst[0], worst[1], worst[2])


def _path_poses(trajectory: Trajectory, times: Array) -> Array:
    """The desired poses (n, 3) at ``times`` [s]: at once where the path can (``write_rows``)."""
    write_rows = getattr(trajectory, "write_rows", None)
    if write_rows is None:  # a user's path: its own evaluate, time by time
        return np.array([trajectory.evaluate(float(t))[0] for t in times]).reshape(-1, 3)
    rows = np.empty((len(times), 3, 3))
    write_rows(times, rows)
    return rows[:, 0].copy()


def _first_outside_limits(cell: CooperativeCell, joints: np.ndarray) -> int | None:
    """Row of ``joints`` (samples, 6) [rad] where an arm first leaves a joint limit, or ``None``.

    The batch form of :meth:`~qbss_pin.model.planar_arm.PlanarArm.limit_violation`.
    """
    inside = np.ones(len(joints), dtype=bool)
    for i, arm in enumerate(cell.arms):
        inside &= arm.within_limits(joints[:, 3 * i : 3 * i + 3])
    rows = np.flatnonzero(~inside)
    return int(rows[0]) if len(rows) else None


def _check_joint_limits(cell: CooperativeCell, q: np.ndarray, t: float | None, what: str) -> None:
    """Raise :class:`JointLimitError` (with the time ``t`` [s]) if ``q`` leaves a joint limit."""
    for i, arm in enumerate(cell.arms):
        if arm.limit_violation(q[3 * i : 3 * i + 3]) is None:
            continue
        try:
            arm.check_limits(q[3 * i : 3 * i + 3], arm_label=i + 1, what=what)
        except JointLimitError as exc:
            raise JointLimitError(
                f"{exc}; move the path (trajectory.center, trajectory.scale), the mount or the "
                "elbow branch",
                arm=exc.arm,
                joint=exc.joint,
                value=exc.value,
                lower=exc.lower,
                upper=exc.upper,
                time=t,
            ) from None
