"""A planar 3R sub-chain of a spatial robot: three revolute joints kept, every other locked.

:class:`Subchain` locks every joint but the three kept ones with ``pin.buildReducedModel``
(the locked links' inertias merge into their parents, their meshes stay attached), and
checks that

- the kept joints are one-DoF revolute joints on one serial chain, base to tip;
- every locked value lies within its joint's position limits;
- the kept axes stay parallel or antiparallel at the zero and several random configurations
  of the kept joints (an antiparallel axis is a joint that turns the other way: its sign is
  -1, it is not refused);
- the end-effector frame is moved by the third kept joint.

Everything here is in the robot's root frame; :mod:`~qbss_pin.model.mount` places it in the
cell and :class:`~qbss_pin.model.subchain_arm.SubchainArm` makes it an arm of the cell.
Units: angles [rad], lengths [m], joint rates [rad/s], torques [N m].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from qbss_pin.errors import (
    EndEffectorError,
    LockOutOfLimitsError,
    NonParallelAxesError,
    NotRevoluteError,
    NotSerialError,
    SubchainError,
)
from qbss_pin.model.parallel_triples import find_parallel_triples
from qbss_pin.model.robot_joints import (
    angles_to_first,
    get_joint,
    is_one_dof,
    is_revolute,
    joint_axes,
    joint_id,
    joint_kind,
    neutral_lock_value,
    position_limits,
    sample_joint,
    set_joint,
)
from qbss_pin.model.robot_loading import LoadedRobot, frame_id

Array = NDArray[np.float64]

#: Known planar sub-chains: robot -> kept joints, base to tip (the others locked, at neutral
#: unless the cell file says otherwise). UR: the three pitch joints about the base y axis;
#: Panda and xArm7: joints 2, 4, 6 (3 and 5 must stay at 0 or pi for them to be parallel).
PRESETS: dict[str, tuple[str, str, str]] = {
    **{
        name: ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint")
        for name in (
            "ur3",
            "ur3_gripper",
            "ur3_limited",
            "ur5",
            "ur5_gripper",
            "ur5_limited",
            "ur10",
            "ur10_limited",
        )
    },
    "panda": ("panda_joint2", "panda_joint4", "panda_joint6"),
    "panda_collision": ("panda_joint2", "panda_joint4", "panda_joint6"),
    "xarm7": ("joint2", "joint4", "joint6"),
    "z1": ("joint2", "joint3", "joint4"),
    "so100": ("shoulder_lift", "elbow_flex", "wrist_flex"),
    "so101": ("shoulder_lift", "elbow_flex", "wrist_flex"),
}


@dataclass(frozen=True)
class AxisCheck:
    """Result of the parallel-axes check of a sub-chain.

    Attributes:
        axis: Unit axis (3,) of the first kept joint in the root frame, kept joints at 0:
            the common axis.
        signs: Direction of each kept axis relative to :attr:`axis` (+1 or -1).
        max_angles: Largest angle between the first axis and the second / third over the
            tested configurations [rad].
        n_configurations: Number of kept-joint configurations tested (zero included).
    """

    axis: Array
    signs: tuple[int, int, int]
    max_angles: tuple[float, float]
    n_configurations: int


class Subchain:
    """Three kept revolute joints of a robot, every other joint locked (root frame).

    Args:
        robot: The loaded robot (its geometry, if loaded, is reduced too).
        joints: Names of the three kept joints, base to tip on one serial chain; default:
            the robot's entry in :data:`PRESETS`.
        ee_frame: End-effector frame; default: the robot's registry frame.
        lock: Lock values [rad or m] of locked joints by name; the others are locked at
            their neutral value projected onto their limits.
        n_checks: Random kept-joint configurations of the parallel-axes check.
        tolerance: Largest accepted angle between kept axes [rad].
        seed: Seed of the random check configurations.

    Attributes:
        model: Reduced model (nv = 3; nq = 3 unless a kept joint is continuous), root frame,
            Pinocchio's default gravity (the mount sets the cell's).
        geometry: Reduced geometry models by kind (those the robot was loaded with).
        joints: The kept joints' names in the model (see ``LoadedRobot.renamed_joints``).
        full_ids: Kept joint ids in the unreduced model.
        locked: Locked one-DoF joints -> values [rad or m].
        q_lock: Unreduced configuration with the locked values and the kept joints at 0.
        ee_frame_id, full_ee_frame_id: End-effector frame id in the reduced / unreduced model.
        axis_check: The parallel-axes check result (common axis, signs relative to joint 1).
        lower, upper: Position limits (3,) of the kept joints [rad] (+-inf if continuous).
        velocity_limit: (3,) [rad/s]; effort_limit: (3,) [N m], from the URDF.

    Raises:
        UnknownJointError, NotRevoluteError, NotSerialError, NonParallelAxesError,
        LockOutOfLimitsError, EndEffectorError, SubchainError: see their docstrings; every
        message names the joints, values and limits involved and what would be valid.
    """

    def __init__(
        self,
        robot: LoadedRobot,
        joints: Sequence[str] | None = None,
        ee_frame: str | None = None,
        lock: Mapping[str, float] | None = None,
        n_checks: int = 8,
        tolerance: float = 1e-9,
        seed: int = 0,
    ) -> None:
        full = robot.model
        if joints is None:
            if robot.name not in PRESETS:
                self.robot = robot
                raise SubchainError(
                    f"robot {robot.name!r} has no preset planar chain: give its three joints "
                    f"(triples with parallel axes, others at neutral: {_triples_hint(robot, {})})"
                )
            joints = PRESETS[robot.name]
        if len(joints) != 3 or not all(isinstance(j, str) for j in joints):
            raise SubchainError(
                f"robot {robot.name!r}: a planar chain keeps exactly three joints (names, base "
                f"to tip), got {list(joints)}"
            )
        names = [robot.joint_name(name) for name in joints]
        locks = {robot.joint_name(name): float(value) for name, value in (lock or {}).items()}
        ids = tuple(joint_id(full, name, robot.name) for name in names)
        revolute = [full.names[k] for k in range(1, full.njoints) if is_revolute(full, k)]
        for name, j in zip(names, ids, strict=True):
            if not is_revolute(full, j):
                raise NotRevoluteError(
                    f"robot {robot.name!r}: joint {name!r} is {joint_kind(full, j)}, not a "
                    f"one-DoF revolute joint; revolute joints of the robot: {', '.join(revolute)}"
                )
        _check_serial(full, ids, robot.name)
        ee = ee_frame or robot.default_ee_frame
        if ee is None:
            raise EndEffectorError(
                f"robot {robot.name!r} has no default end-effector frame: give ee_frame "
                f"(frames moved by {names[2]!r}: {', '.join(_frames_moved_by(full, ids[2]))})"
            )
        self.robot = robot
        self.joints: tuple[str, str, str] = (names[0], names[1], names[2])
        self.ee_frame = ee
        self.n_checks, self.tolerance, self.seed = n_checks, tolerance, seed
        self.full_ids: tuple[int, int, int] = (ids[0], ids[1], ids[2])
        self.full_ee_frame_id = _check_ee_frame(full, ids[2], ee, robot.name)
        self.locked, self.q_lock = _lock_configuration(full, ids, locks, robot.name)
        locked_ids = [j for j in range(1, full.njoints) if j not in ids]
        kinds = list(robot.geometry)
        if kinds:
            reduced, geometries = pin.buildReducedModel(
                full, [robot.geometry[k] for k in kinds], locked_ids, self.q_lock
            )
            self.geometry: dict[str, pin.GeometryModel] = dict(zip(kinds, geometries, strict=True))
        else:
            reduced = pin.buildReducedModel(full, locked_ids, self.q_lock)
            self.geometry = {}
        self.model: pin.Model = reduced
        self.ee_frame_id = frame_id(reduced, ee)
        self.lower = np.array([position_limits(full, j)[0] for j in ids])
        self.upper = np.array([position_limits(full, j)[1] for j in ids])
        self.velocity_limit = np.array([full.velocityLimit[full.joints[j].idx_v] for j in ids])
        self.effort_limit = np.array([full.effortLimit[full.joints[j].idx_v] for j in ids])
        self.axis_check = self._check_axes()

    # -------------------------------------------------------------- configurations
    def urdf_joint_names(self) -> tuple[str, str, str]:
        """The kept joints' names as the URDF writes them."""
        a, b, c = (self.robot.urdf_joint_name(n) for n in self.joints)
        return a, b, c

    def reduced_configuration(self, q: ArrayLike) -> Array:
        """Reduced-model configuration for kept joint angles ``q`` (3,) [rad]."""
        angles = np.asarray(q, dtype=float).reshape(3)
        if self.model.nq == 3:
            return angles.copy()
        out = pin.neutral(self.model)
        for k in range(3):
            set_joint(self.model, out, k + 1, float(angles[k]))
        return out

    def angles(self, q_reduced: ArrayLike) -> Array:
        """Kept joint angles (3,) [rad] of a reduced-model configuration."""
        qr = np.asarray(q_reduced, dtype=float)
        return np.array([get_joint(self.model, qr, k + 1) for k in range(3)])

    def full_configuration(self, q: ArrayLike) -> Array:
        """Unreduced configuration: locked joints at their values, kept joints at ``q`` [rad]."""
        angles = np.asarray(q, dtype=float).reshape(3)
        out = self.q_lock.copy()
        for j, value in zip(self.full_ids, angles, strict=True):
            set_joint(self.robot.model, out, j, float(value))
        return out

    @property
    def full_v_indices(self) -> NDArray[np.int64]:
        """Velocity indices (3,) of the kept joints in the unreduced model."""
        return np.array([self.robot.model.joints[j].idx_v for j in self.full_ids])

    def random_configuration(self, rng: np.random.Generator) -> Array:
        """Random kept joint angles (3,) [rad], uniform within the position limits.

        Limits wider than +-2 pi, or absent (continuous joints), are sampled in [-pi, pi].
        """
        return np.array(
            [sample_joint(rng, lo, hi) for lo, hi in zip(self.lower, self.upper, strict=True)]
        )

    # -------------------------------------------------------------- checks
    def _check_axes(self) -> AxisCheck:
        model = self.model
        data = model.createData()
        rng = np.random.default_rng(self.seed)
        samples = [np.zeros(3)] + [self.random_configuration(rng) for _ in range(self.n_checks)]
        worst = np.zeros(2)
        signs0 = np.ones(3, dtype=int)
        axis0 = np.zeros(3)
        for k, sample in enumerate(samples):
            axes = joint_axes(model, data, self.reduced_configuration(sample), (1, 2, 3))
            angles, signs = angles_to_first(axes)
            if k == 0:
                signs0, axis0 = signs, axes[0]
            worst = np.maximum(worst, angles[1:])
            if np.any(signs != signs0):
                worst[:] = np.maximum(worst, math.pi / 2)
        if worst.max() > self.tolerance:
            self._raise_not_parallel(worst)
        return AxisCheck(
            axis=axis0,
            signs=(int(signs0[0]), int(signs0[1]), int(signs0[2])),
            max_angles=(float(worst[0]), float(worst[1])),
            n_configurations=len(samples),
        )

    def _raise_not_parallel(self, worst: Array) -> None:
        j1, j2, j3 = self.urdf_joint_names()
        locks = ", ".join(
            f"{self.robot.urdf_joint_name(k)} = {v:.6g}" for k, v in self.locked.items()
        )
        raise NonParallelAxesError(
            f"robot {self.robot.name!r}: the axes of {j1!r}, {j2!r}, {j3!r} are not parallel "
            f"with {locks or 'no joint'} locked: the angle between {j1!r} and {j2!r} reaches "
            f"{math.degrees(worst[0]):.4g} deg, between {j1!r} and {j3!r} "
            f"{math.degrees(worst[1]):.4g} deg over {self.n_checks + 1} configurations "
            f"(tolerance {self.tolerance:g} rad). Joint triples that qualify with the same "
            f"locks (others at neutral): {_triples_hint(self.robot, self.locked)}"
        )


def _triples_hint(robot: LoadedRobot, locked: Mapping[str, float]) -> str:
    """The qualifying triples of ``robot`` as text (for error messages)."""
    found = find_parallel_triples(robot.model, lock=locked)
    shown = [t for t in found if not t.degenerate]
    if not shown:
        return "none"
    return "; ".join(
        "(" + ", ".join(robot.urdf_joint_name(n) for n in t.joints) + ")" for t in shown
    )


def _check_serial(model: pin.Model, ids: Sequence[int], robot: str) -> None:
    names = [model.names[j] for j in ids]
    if len(set(ids)) != 3:
        raise NotSerialError(f"robot {robot!r}: the three kept joints must differ, got {names}")
    j1, j2, j3 = ids
    if j1 in model.supports[j2] and j2 in model.supports[j3]:
        return
    ordered = sorted(ids)
    if ordered[0] in model.supports[ordered[1]] and ordered[1] in model.supports[ordered[2]]:
        hint = "order them base to tip: " + ", ".join(model.names[j] for j in ordered)
    else:
        hint = "they lie on different branches of the kinematic tree"
    raise NotSerialError(
        f"robot {robot!r}: joints {names} are not one serial chain from base to tip; {hint}"
    )


def _frames_moved_by(model: pin.Model, joint: int) -> list[str]:
    return [
        f.name
        for f in model.frames
        if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)
        and joint in model.supports[f.parentJoint]
    ]


def _check_ee_frame(model: pin.Model, j3: int, ee: str, robot: str) -> int:
    """Id of the end-effector frame in the unreduced model, checked to be moved by ``j3``."""
    moved = ", ".join(_frames_moved_by(model, j3))
    if not model.existFrame(ee):
        raise EndEffectorError(
            f"robot {robot!r} has no frame {ee!r}; frames moved by {model.names[j3]!r}: {moved}"
        )
    fid = frame_id(model, ee)
    parent = model.frames[fid].parentJoint
    if j3 not in model.supports[parent]:
        raise EndEffectorError(
            f"robot {robot!r}: frame {ee!r} is attached to joint {model.names[parent]!r}, which "
            f"the third kept joint {model.names[j3]!r} does not move; frames it moves: {moved}"
        )
    return fid


def _lock_configuration(
    model: pin.Model, kept: Sequence[int], lock: dict[str, float], robot: str
) -> tuple[dict[str, float], Array]:
    """Lock values by name and the unreduced configuration (kept joints at 0)."""
    for name in lock:
        j = joint_id(model, name, robot)
        if j in kept:
            raise SubchainError(
                f"robot {robot!r}: joint {name!r} is one of the three kept joints, it cannot be "
                "locked; lock only the others"
            )
    q = pin.neutral(model)
    values: dict[str, float] = {}
    for j in range(1, model.njoints):
        name = model.names[j]
        if j in kept:
            set_joint(model, q, j, 0.0)
            continue
        if not is_one_dof(model, j):
            if name in lock:
                raise SubchainError(
                    f"robot {robot!r}: joint {name!r} ({joint_kind(model, j)}) has "
                    f"{model.joints[j].nq} coordinates; it is locked at its neutral "
                    "configuration, not at a value"
                )
            continue
        value = lock[name] if name in lock else neutral_lock_value(model, j)
        lower, upper = position_limits(model, j)
        if not math.isfinite(value) or not lower <= value <= upper:
            unit = "rad" if is_revolute(model, j) else "m"
            raise LockOutOfLimitsError(
                f"robot {robot!r}: lock value {value:.6g} {unit} of joint {name!r} is outside "
                f"its position limits [{lower:.6g}, {upper:.6g}] {unit}"
            )
        set_joint(model, q, j, value)
        values[name] = value
    return values, q
