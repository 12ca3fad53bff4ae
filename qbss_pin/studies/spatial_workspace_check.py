"""Before a spatial run: both arms follow the SE(3) path, within limits, away from singularities.

The sibling of :mod:`~qbss_pin.studies.workspace_check` for
:class:`~qbss_pin.model.spatial_cell.SpatialCell`. The desired pose every ``step`` seconds is
solved with the closed-chain IK by continuation: the first from the seed (the arms' homes
unless given), each next one from the previous solution, so the branch cannot switch silently
(docs/spatial-cells-design.md, section 6). A joint step larger than ``jump_limit`` between
consecutive samples is a branch change and is warned about (:class:`BranchChangeWarning`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qbss_pin.control.spatial_trajectories import SpatialTrajectory
from qbss_pin.errors import ParameterError, UnreachablePoseError, WorkspaceError
from qbss_pin.model.spatial_arm import pose_placement
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.utils.arguments import checked_arguments

Array = NDArray[np.float64]

#: Largest joint step between consecutive samples that is not a branch change [rad].
BRANCH_JUMP_LIMIT = 0.5


class BranchChangeWarning(UserWarning):
    """The IK continuation jumped between samples: the path crosses to another branch."""


@dataclass(frozen=True)
class SpatialPathCheck:
    """Result of :func:`check_spatial_path`.

    Attributes:
        samples: Number of sampled poses.
        max_condition_number: Largest condition number of an arm's end-effector Jacobian
            (6 x n_i, world-aligned, [m/rad] and [1] mixed) along the path.
        worst_time: Time of that condition number [s]; worst_arm: its arm (1 or 2).
        min_limit_margin: Smallest distance of a joint from its position limits [rad].
        max_joint_step: Largest joint change between consecutive samples [rad].
        max_closure: Largest grasp error of the solutions [m, rad].
        joints: The solutions (samples, n) [rad].
    """

    samples: int
    max_condition_number: float
    worst_time: float
    worst_arm: int
    min_limit_margin: float
    max_joint_step: float
    max_closure: float
    joints: Array


@checked_arguments
def check_spatial_path(
    cell: SpatialCell,
    path: SpatialTrajectory,
    horizon: float,
    step: float = 0.01,
    seed: ArrayLike | None = None,
    jump_limit: float = BRANCH_JUMP_LIMIT,
) -> SpatialPathCheck:
    """Solve the closed-chain IK along ``path`` over ``[0, horizon]`` by continuation.

    Args:
        cell: The spatial cell.
        path: A desired path: ``evaluate(t) -> (pose (7,), twist (6,), twist rate (6,))``
            (:class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate`).
        horizon: Duration checked [s], > 0.
        step: Sampling step [s], > 0.
        seed: IK seed of the first sample (n,) [rad]; default the arms' homes.
        jump_limit: Joint step between samples above which a :class:`BranchChangeWarning`
            is issued [rad], > 0 (``inf``: never).

    Raises:
        ArgumentTypeError: An argument of the wrong type.
        ParameterError: ``horizon``, ``step`` or ``jump_limit`` not > 0, or a ``seed`` not
            of ``cell.nq`` finite angles.
        WorkspaceError: A sampled pose is out of reach within the joint limits (names the
            arm, the time [s] and the remaining error).

    Examples:
        >>> from qbss_pin.control.spatial_trajectories import SpatialLemniscate
        >>> from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
        >>> from qbss_pin.studies.spatial_workspace_check import check_spatial_path
        >>> described = load_spatial_cell_description("ur5-pair-spatial")
        >>> centre = described.nominal_pose.translation
        >>> path = SpatialLemniscate(center=tuple(centre), plane_rotation=(0.5, 0.0, 0.0))
        >>> check = check_spatial_path(described.build(), path, horizon=1.0, step=0.1)
        >>> check.samples, bool(check.max_condition_number < 10)
        (11, True)
    """
    if not (np.isfinite(horizon) and horizon > 0 and np.isfinite(step) and step > 0):
        raise ParameterError(f"horizon = {horizon!r} and step = {step!r} [s] must be > 0")
    if not jump_limit > 0:  # NaN and -inf fail too
        raise ParameterError(f"jump_limit = {jump_limit!r} [rad] must be > 0 (inf: never warn)")
    q = None if seed is None else np.asarray(seed, dtype=float)
    if q is not None and (q.shape != (cell.nq,) or not np.all(np.isfinite(q))):
        raise ParameterError(
            f"seed must be {cell.nq} finite joint angles [rad] (one per joint of the cell), "
            f"got shape {q.shape}"
        )
    times = np.arange(0.0, horizon + 0.5 * step, step)
    joints = np.empty((len(times), cell.nq))
    worst = (0.0, 0.0, 1)
    margin, jump, closure = np.inf, 0.0, 0.0
    for k, t in enumerate(times):
        target = pose_placement(path.evaluate(float(t))[0])
        try:
            q_next = cell.ik(target, seed=q)
        except UnreachablePoseError as exc:
            raise WorkspaceError(
                f"the desired path leaves arm {exc.arm}'s workspace at t = {t:.4g} s ({exc})",
                arm=exc.arm,
                shortfall=exc.shortfall,
                time=float(t),
            ) from exc
        if q is not None and k > 0:
            change = float(np.abs(q_next - q).max())
            if change > jump_limit:
                warnings.warn(
                    f"the IK continuation jumped by {change:.3g} rad at t = {t:.4g} s: the path "
                    "crosses to another branch",
                    BranchChangeWarning,
                    stacklevel=2,
                )
            jump = max(jump, change)
        q = q_next
        joints[k] = q
        for i, J in enumerate(cell.arm_jacobians(q), start=1):
            cond = float(np.linalg.cond(J))
            if cond > worst[0]:
                worst = (cond, float(t), i)
        margin = min(margin, float(np.min(np.minimum(q - cell.lower, cell.upper - q))))
        closure = max(closure, cell.closure_residual(q, target))
    return SpatialPathCheck(len(times), worst[0], worst[1], worst[2], margin, jump, closure, joints)
