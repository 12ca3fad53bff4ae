"""A ready-to-edit spatial cell file for a pair of one robot: ``qbss-pin robots NAME --spatial``.

The sibling of :mod:`~qbss_pin.model.cell_template` for spatial cells
(:mod:`~qbss_pin.model.spatial_cell_description`). :func:`spatial_cell_template` checks that
the robot qualifies, stands two copies of it face to face across world ``y`` and searches a
short list of layouts for one in which the design path stays inside both workspaces.

**Qualifying robots.** The chain from the robot's root to its end-effector frame (the
registry's, or given) must be a serial chain of six or seven one-degree-of-freedom revolute
joints (Pinocchio's RX, RY, RZ or unaligned revolute, ``nq = 1``): six task axes need six
joints, and the spatial plant takes one self-motion coordinate per arm. A chain with fewer
revolute joints, with a prismatic or continuous (``nq = 2``) joint, or with more than seven
joints is refused with a :class:`~qbss_pin.errors.ModelError` that names the joints and
their types.

**Layout.** The shipped ``ur5-pair-spatial`` cell scaled by the robot's size ``s = L / L_UR5``,
``L`` the chain length (the sum of the distances between consecutive joint origins and on to
the end-effector frame, :func:`chain_length`): bases ``2 d`` apart across ``y`` (arm 1 at
``-d`` with its base x axis along ``+y``, arm 2 at ``+d`` turned by pi), a box of edges
``s (0.2, 0.3, 0.15)`` m at height ``h`` whose ``y`` ends are the grasps, with the UR5 box's
density (3 kg in 9 litres; halved until the holding torques at the nominal pose stay below
half of every joint's effort limit). The layouts are tried in order (:data:`LAYOUTS`:
``(d, h) / s`` and the grasp style: ``ends``, the tools' z axes pointing into the box along
``+-y``, as the UR5 pair's; ``top``, the tools pointing down, as the Panda pair's); the first
whose design path passes ``path_check`` is written. For the UR5 the first layout is the
shipped cell's, so the file describes the same cell.

**IK branch (the ``home`` seed).** Each arm's joints at the nominal pose are solved by the
cell's damped-least-squares IK (docs/spatial-cells-design.md, section 6) from the arm's
default home (the middle of each joint's limits, 0 for limits wider than +-pi): that
solution is the written ``home`` when the design path passes from it; otherwise the distinct
solutions reached from :data:`EXTRA_SEEDS` seeds of a fixed generator (``numpy`` seed 0,
uniform within the limits clipped to +-pi) are tried, best-conditioned at the nominal pose
first (:data:`BRANCHES_CHECKED` branches per layout in all). Both arms use the same seed
(the layout is symmetric under a half turn about ``z``).

**Self-motion joint** of a 7-joint arm: the joint whose column, removed, leaves the other six
best conditioned along the checked path (the spatial plant solves those six with it held).

**Motors**: the shipped real-robot cells' motor on every joint (the planar ``qbss-pin robots``
command's choice), to be edited with the robot's drive data.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from qbss_pin.errors import ModelError, UnreachablePoseError
from qbss_pin.model.robot_loading import frame_id, load_robot
from qbss_pin.model.spatial_arm import SpatialArm
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.model.spatial_cell_description import (
    SpatialCellDescription,
    spatial_cell_description_from_text,
)

#: Chain length of the UR5 to ``tool0`` [m] (:func:`chain_length`): the unit of the layouts.
UR5_CHAIN_LENGTH = 1.2396
#: The shipped UR5 pair's box: edges (x, y, z) [m] and mass [kg].
_UR5_BOX = (0.2, 0.3, 0.15)
_UR5_BOX_MASS = 3.0
#: Layouts tried in order: (half distance of the bases d, box height h) in units of
#: ``s = L / L_UR5`` [m], and the grasp style.
LAYOUTS: tuple[tuple[float, float, str], ...] = tuple(
    (d, h, style)
    for d, h in ((0.6, 0.45), (0.55, 0.45), (0.65, 0.45), (0.6, 0.35), (0.6, 0.55), (0.7, 0.5))
    for style in ("ends", "top")
)
#: Number of extra IK seeds tried when the default home's branch fails.
EXTRA_SEEDS = 24
#: Branches (the default home's first, then the best-conditioned) checked along the path.
BRANCHES_CHECKED = 2
#: ``object_M_ee`` rotations (roll, pitch, yaw) [rad] of arm 1 and arm 2 per grasp style.
_GRASP_RPY = {
    "ends": ((-math.pi / 2, 0.0, 0.0), (-math.pi / 2, 0.0, math.pi)),
    "top": ((math.pi, 0.0, math.pi / 2), (math.pi, 0.0, -math.pi / 2)),
}
_STYLE_TEXT = {
    "ends": "the tools' z axes pointing into the box at its -y and +y ends",
    "top": "the tools pointing down, at the box's -y and +y ends",
}
_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


@dataclass(frozen=True)
class PathSummary:
    """What a design-path check reports (the fields of ``check_spatial_path``'s result).

    Attributes:
        samples: Sampled poses.
        max_condition_number: Largest arm-Jacobian condition number along the path.
        min_limit_margin: Smallest distance of a joint from its limits [rad].
        max_joint_step: Largest joint change between consecutive samples [rad].
        max_closure: Largest grasp error of the IK solutions [m, rad].
        joints: The solutions (samples, n) [rad].
    """

    samples: int
    max_condition_number: float
    min_limit_margin: float
    max_joint_step: float
    max_closure: float
    joints: Any


#: ``path_check(cell, nominal_pose, scale, amplitude_factor, seed) -> PathSummary``; raises
#: :class:`~qbss_pin.errors.UnreachablePoseError` (or a subclass) when the path leaves a
#: workspace. ``scale`` is ``s`` (the path's amplitudes scale with the robot),
#: ``amplitude_factor`` 1 for the design path and 1.1 for the margin check.
PathCheck = Callable[[SpatialCell, pin.SE3, float, float, Any], Any]


@dataclass(frozen=True)
class SpatialCellTemplate:
    """A generated spatial cell file and what was checked.

    Attributes:
        text: The commented cell file (TOML).
        description: The file read back (:class:`SpatialCellDescription`).
        scale: ``s = L / L_UR5``: the layout's and the design path's scale.
        style: The grasp style (``"ends"`` or ``"top"``).
        check: The design path's check (:class:`PathSummary` or ``check_spatial_path``'s).
        larger: The same for the path 10 % larger.
        closure: The closure residual of ``home`` at the nominal pose [m, rad].
        holding_fraction: Largest holding torque at the nominal pose over its joint's
            effort limit.
        tried: Layouts tried before this one, each with why it failed.
    """

    text: str
    description: SpatialCellDescription
    scale: float
    style: str
    check: Any
    larger: Any
    closure: float
    holding_fraction: float
    tried: tuple[str, ...]


def qualifying_chain(
    robot: str | os.PathLike[str],
    ee_frame: str | None = None,
    package_dirs: Sequence[str | os.PathLike[str]] = (),
) -> tuple[str, str, tuple[str, ...]]:
    """``(robot name, ee frame, chain joints)`` if the robot qualifies for a spatial cell.

    Raises:
        ModelError: No end-effector frame, or the chain from the root to it is not six or
            seven one-degree-of-freedom revolute joints (the message names every joint on the
            chain with its type, and what qualifies).
        UnknownRobotError: An unknown short name.
    """
    loaded = load_robot(robot, package_dirs=package_dirs)
    model = loaded.model
    name = ee_frame if ee_frame is not None else loaded.default_ee_frame
    if name is None:
        name = _tip_frame(model)
    try:
        fid = frame_id(model, name)
    except KeyError:
        frames = ", ".join(f.name for f in model.frames)
        raise ModelError(
            f"robot {loaded.name!r}: end-effector frame {name!r} not found; frames: {frames}"
        ) from None
    chain = [j for j in model.supports[model.frames[fid].parentJoint] if j > 0]
    kinds = [(model.names[j], model.joints[j].shortname(), model.joints[j].nq) for j in chain]
    revolute = [k for k in kinds if k[1] in _REVOLUTE and k[2] == 1]
    listed = ", ".join(f"{n} ({_kind_label(s, nq)})" for n, s, nq in kinds) or "none"
    qualifies = (
        "a spatial cell needs a serial chain of six or seven one-degree-of-freedom revolute "
        "joints from the root to the end-effector frame (six task axes; one self-motion "
        "joint per arm at most)"
    )
    if len(revolute) != len(kinds):
        others = [n for n, s, nq in kinds if not (s in _REVOLUTE and nq == 1)]
        raise ModelError(
            f"robot {loaded.name!r} does not qualify: the chain to {name!r} has {len(kinds)} "
            f"joints, {len(revolute)} of them one-DoF revolute; {', '.join(others)} "
            f"{'is' if len(others) == 1 else 'are'} not ({listed}); {qualifies}"
        )
    if not 6 <= len(revolute) <= 7:
        raise ModelError(
            f"robot {loaded.name!r} does not qualify: the chain to {name!r} has "
            f"{len(revolute)} revolute joints ({listed}); {qualifies}"
        )
    return loaded.name, name, tuple(n for n, _, _ in kinds)


def chain_length(arm: SpatialArm) -> float:
    """``L`` [m]: the distances between consecutive joint origins and on to the ee frame."""
    model, data = arm.model, arm.data
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    points = [data.oMi[j].translation for j in range(1, model.njoints)]
    points.append(data.oMf[arm.ee_frame_id].translation)
    return float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(points)))


def approach_axis(arm: SpatialArm) -> np.ndarray:
    """The end-effector frame's axis (3,) that points away from the last joint (its tool axis).

    The signed coordinate axis closest to the direction from the last joint's origin to the
    end-effector frame, in that frame: ``z`` for a UR's ``tool0`` and a Panda's hand, ``x``
    for a Z1's ``gripperStator``; ``z`` when the two coincide (an xArm7's ``link_eef``).
    """
    model, data = arm.model, arm.data
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    ee = data.oMf[arm.ee_frame_id]
    away = -ee.actInv(data.oMi[model.njoints - 1].translation)
    if np.linalg.norm(away) < 1e-6:
        return np.array([0.0, 0.0, 1.0])
    k = int(np.argmax(np.abs(away)))
    out = np.zeros(3)
    out[k] = math.copysign(1.0, away[k])
    return out


def spatial_cell_template(
    robot: str | os.PathLike[str],
    path_check: PathCheck,
    ee_frame: str | None = None,
    package_dirs: Sequence[str | os.PathLike[str]] = (),
    condition_bound: float = 20.0,
    margin_bound: float = 0.2,
) -> SpatialCellTemplate:
    """The spatial cell file of two ``robot`` arms facing each other (see the module docstring).

    Args:
        robot: An example-robot-data short name or a URDF path.
        path_check: Solves the design path on a cell (see :data:`PathCheck`); the CLI passes
            :func:`~qbss_pin.studies.spatial_workspace_check.check_spatial_path` on the
            design's :class:`~qbss_pin.control.spatial_trajectories.SpatialLemniscate`.
        ee_frame: The grasp frame (default: the registry's, else the chain's last frame).
        package_dirs: Extra folders for ``package://`` URIs of a URDF given by path.
        condition_bound: Largest arm-Jacobian condition number accepted along the path.
        margin_bound: Smallest joint-limit margin accepted along the path [rad].

    Raises:
        ModelError: The robot does not qualify (:func:`qualifying_chain`), or no layout of
            :data:`LAYOUTS` keeps the design path within reach, limits and the bounds (the
            message lists each layout's reason).
    """
    name, ee, _ = qualifying_chain(robot, ee_frame, package_dirs)
    source = str(robot) if _is_path(robot) else None
    probe = SpatialArm(robot, ee_frame=ee, package_dirs=package_dirs)
    scale = round(chain_length(probe) / UR5_CHAIN_LENGTH, 2)
    approach = approach_axis(probe)
    tried: list[str] = []
    for d_unit, h_unit, style in LAYOUTS:
        d, h = round(d_unit * scale, 3), round(h_unit * scale, 3)
        label = f"{style}, bases +-{d:g} m, box at {h:g} m"
        size = tuple(round(e * scale, 3) for e in _UR5_BOX)
        mass = round(_UR5_BOX_MASS * scale**3, 2)
        layout = (name, source, ee, package_dirs, style, approach, d, h)
        text = _render(*layout, size, mass, None, None, scale)
        cell, described = _build(text)
        outcome = _choose_branch(cell, described, path_check, scale, condition_bound,
                                 margin_bound)  # fmt: skip
        if isinstance(outcome, str):
            tried.append(f"{label}: {outcome}")
            continue
        home, check = outcome
        smj = _self_motion_joint(cell, check)
        # the box's density, halved until the holding torques are below half the effort limits
        fraction = _holding_fraction(cell, described.nominal_pose, home)
        while fraction > 0.5 and mass > 0.01:
            mass = round(mass / 2, 3)
            text = _render(*layout, size, mass, None, None, scale)
            cell, described = _build(text)
            fraction = _holding_fraction(cell, described.nominal_pose, home)
        larger = path_check(cell, described.nominal_pose, scale, 1.1, home)
        arm_home = home[: cell.arm_sizes[0]]
        text = _render(*layout, size, mass, arm_home, smj, scale, check, larger)
        cell, described = _build(text)
        closure = cell.closure_residual(cell.ik(described.nominal_pose), described.nominal_pose)
        return SpatialCellTemplate(text, described, scale, style, check, larger, closure,
                                   fraction, tuple(tried))  # fmt: skip
    raise ModelError(
        f"robot {name!r}: no layout keeps the design path (scaled by {scale:g}) within reach, "
        f"joint limits, condition number <= {condition_bound:g} and limit margin >= "
        f"{margin_bound:g} rad; tried: " + "; ".join(tried) + "; write the cell file by hand "
        "(docs/spatial-cells.md)"
    )


# ---------------------------------------------------------------------- helpers
def _is_path(robot: str | os.PathLike[str]) -> bool:
    return not isinstance(robot, str) or robot.lower().endswith(".urdf")


def _kind_label(shortname: str, nq: int) -> str:
    if shortname in _REVOLUTE and nq == 1:
        return "revolute"
    if shortname.startswith("JointModelRUB"):
        return "continuous"
    if shortname.startswith("JointModelP"):
        return "prismatic"
    return shortname.removeprefix("JointModel")


def _tip_frame(model: pin.Model) -> str:
    """The last frame attached to the deepest joint (a URDF given by path has no registry)."""
    deepest = max(range(1, model.njoints), key=lambda j: len(model.supports[j]), default=0)
    if deepest == 0:
        raise ModelError("the robot has no joint: a spatial arm needs six or seven")
    on_it = [f.name for f in model.frames if f.parentJoint == deepest]
    return on_it[-1]


def _build(text: str) -> tuple[SpatialCell, SpatialCellDescription]:
    described = spatial_cell_description_from_text(text, "<generated>")
    return described.build(), described


def _choose_branch(
    cell: SpatialCell,
    described: SpatialCellDescription,
    path_check: PathCheck,
    scale: float,
    condition_bound: float,
    margin_bound: float,
) -> tuple[np.ndarray, Any] | str:
    """``(home (n,), check)`` of the first branch whose design path passes, or why none."""
    nominal = described.nominal_pose
    arm = cell.arms[0]
    seeds = [arm.home]
    lo, hi = np.maximum(arm.lower, -math.pi), np.minimum(arm.upper, math.pi)
    extra = np.random.default_rng(0).uniform(lo, hi, size=(EXTRA_SEEDS, arm.nq))
    solutions: list[tuple[float, np.ndarray]] = []
    reasons: list[str] = []
    for k, seed in enumerate([*seeds, *extra]):
        try:
            q = cell.ik(nominal, seed=np.concatenate([seed, seed]))
        except UnreachablePoseError as exc:
            if k == 0:
                reasons.append(f"arm {exc.arm} misses the nominal pose from its default home")
            continue
        if any(np.abs(q - other).max() < 1e-6 for _, other in solutions):
            continue
        cond = max(float(np.linalg.cond(J)) for J in cell.arm_jacobians(q))
        solutions.append((cond if k else -math.inf, q))  # the default home's first
    if not solutions:
        return reasons[0] if reasons else "the nominal pose is out of reach"
    for _, q in sorted(solutions, key=lambda s: s[0])[:BRANCHES_CHECKED]:
        try:
            check = path_check(cell, nominal, scale, 1.0, q)
        except UnreachablePoseError as exc:
            reasons.append(f"the path leaves arm {exc.arm}'s workspace{_when(exc)}")
            continue
        if check.max_condition_number > condition_bound:
            reasons.append(f"condition number {check.max_condition_number:.3g}")
        elif check.min_limit_margin < margin_bound:
            reasons.append(f"limit margin {check.min_limit_margin:.3g} rad")
        elif check.max_joint_step > 0.5:
            reasons.append(f"a branch change (joint step {check.max_joint_step:.3g} rad)")
        else:
            try:
                path_check(cell, nominal, scale, 1.1, q)
            except UnreachablePoseError as exc:
                reasons.append(f"the path 10 % larger leaves arm {exc.arm}'s workspace{_when(exc)}")
                continue
            return q, check
    return "; ".join(dict.fromkeys(reasons))  # each reason once


def _grasp_rpy(style: str, approach: np.ndarray) -> tuple[tuple[float, ...], ...]:
    """``object_M_ee`` rotations (rpy) of both arms for the tool axis ``approach``.

    The tool axis goes where a tool ``z`` axis goes in :data:`_GRASP_RPY` (unchanged for a
    ``z`` tool axis).
    """
    rpy = _GRASP_RPY[style]
    if approach[2] == 1.0:
        return rpy
    axis = np.cross(approach, [0.0, 0.0, 1.0])  # the turn carrying the tool axis onto z
    turn = pin.exp3(math.pi * np.array([1.0, 0.0, 0.0])) if np.linalg.norm(axis) < 1e-12 else (
        pin.exp3(axis / np.linalg.norm(axis) * math.acos(float(approach[2]))))  # fmt: skip
    out = []
    for r in rpy:
        R = np.array(pin.rpy.rpyToMatrix(*r)) @ turn
        out.append(tuple(float(v) for v in pin.rpy.matrixToRpy(R)))
    return tuple(out)


def _when(exc: UnreachablePoseError) -> str:
    time = getattr(exc, "time", None)
    return "" if time is None else f" at t = {time:.3g} s"


def _self_motion_joint(cell: SpatialCell, check: Any) -> str | None:
    """A 7-joint arm's self-motion joint (see the module docstring), else ``None``."""
    arm = cell.arms[0]
    if arm.nq != 7:
        return None
    worst = np.zeros(arm.nq)
    for q in np.asarray(check.joints):
        J = cell.arm_jacobians(q)[0]
        for j in range(arm.nq):
            worst[j] = max(worst[j], float(np.linalg.cond(np.delete(J, j, axis=1))))
    return arm.joint_names[int(np.argmin(worst))]


def _holding_fraction(cell: SpatialCell, nominal: pin.SE3, q: np.ndarray) -> float:
    limit = np.concatenate([a.effort_limit for a in cell.arms])
    tau = np.abs(cell.holding_torques(nominal, q))
    finite = np.isfinite(limit) & (limit > 0)
    return float(np.max(tau[finite] / limit[finite])) if finite.any() else 0.0


def _render(
    name: str,
    source: str | None,
    ee: str,
    package_dirs: Sequence[str | os.PathLike[str]],
    style: str,
    approach: np.ndarray,
    d: float,
    h: float,
    size: tuple[float, ...],
    mass: float,
    home: np.ndarray | None,
    smj: str | None,
    scale: float,
    check: Any = None,
    larger: Any = None,
) -> str:
    """The cell file text (``home`` ``None``: the default home, for the search)."""
    half = size[1] / 2
    r1, r2 = _grasp_rpy(style, approach)
    robot_key = f'urdf = "{_posix(source)}"' if source is not None else f'robot = "{name}"'
    dirs = ", ".join(f'"{_posix(p)}"' for p in package_dirs)
    home_line = "" if home is None else f"home = [{', '.join(repr(float(v)) for v in home)}]\n"
    smj_line = "" if smj is None else f'self_motion_joint = "{smj}"\n'
    checked = ""
    if check is not None:
        checked = (
            f"# Checked (qbss-pin robots {name} --spatial): the design path (the lemniscate (85)\n"
            f"# with amplitudes {0.15 * scale:.3g} m in the plane through the nominal pose tilted\n"
            "# 0.5 rad about x, turns of +-15 deg about the box's x and y axes), one period\n"
            f"# every 0.05 s by the closed-chain IK from home: {check.samples} poses, condition\n"
            f"# numbers <= {check.max_condition_number:.3g}, joints >= "
            f"{check.min_limit_margin:.3g} rad inside their limits,\n# largest joint step "
            f"{check.max_joint_step:.3g} rad; the path 10 % larger: condition numbers <= "
            f"{larger.max_condition_number:.3g},\n# joints >= {larger.min_limit_margin:.3g} rad "
            "inside their limits.\n"
        )

    def arm_block(label: str, side: str, y: float, yaw: float, rpy: tuple, gy: float) -> str:
        return (
            f"[{label}]                          # {side}\n"
            f"{robot_key}\n"
            f'ee_frame = "{ee}"\n'
            f"{home_line}{smj_line}"
            'meshes = "collision"            # viewer: "collision" (small run.html) or "visual"\n'
            f"base = {{ xyz = [0.0, {y!r}, 0.0], rpy = [0.0, 0.0, {yaw!r}] }}   # world_M_root\n"
            f"grasp = {{ xyz = [0.0, {gy!r}, 0.0], rpy = [{rpy[0]!r}, {rpy[1]!r}, {rpy[2]!r}] }}"
            "   # object_M_ee\n"
        )

    top = f"package_dirs = [{dirs}]\n" if dirs else ""
    return (
        f"# Two {name} arms facing each other across y, holding a box at its ends, generated by\n"
        f"# `qbss-pin robots {name} --spatial`: the layout of the shipped ur5-pair-spatial scaled\n"
        f"# by s = {scale:g}, the chain length over the UR5's; {_STYLE_TEXT[style]}.\n"
        "# World z up. home is the IK seed, so the branch: the solution at the nominal pose\n"
        "# (docs/spatial-cells.md, making a cell). Edit the object and the motors, then check.\n"
        f"{checked}"
        f'name = "{name}-pair-spatial"\n'
        f'description = "two {name} facing each other across y, {style} grasp '
        '(generated by qbss-pin robots --spatial)"\n'
        f"{top}\n"
        + arm_block("arm1", "arm 1, its base x axis along world +y", -d, math.pi / 2, r1, -half)
        + "\n"
        + arm_block(
            "arm2", "the same robot across, turned by pi about z", d, -math.pi / 2, r2, half
        )
        + "\n[object]\n"
        + f"{f'mass = {mass!r}':<31} # [kg]: edit (within the robots' payload)\n"
        + f"size = [{size[0]!r}, {size[1]!r}, {size[2]!r}]"
        + "   # box edges x, y, z [m]; the solid box's inertia\n"
        + f"pose = {{ xyz = [0.0, 0.0, {h!r}], rpy = [0.0, 0.0, 0.0] }}"
        + "   # nominal pose: the path's centre\n"
        + "\n[motors]                        # one motor on every joint (as the shipped cells)\n"
        "resistance = 0.8                # R [ohm]\n"
        "inductance = 2.4e-3             # L [H]\n"
        "back_emf_constant = 0.13        # K_b [V s/rad]\n"
        "torque_constant = 0.13          # K_m [N m/A]\n"
        "rotor_inertia = 1e-4            # J_m [kg m^2]: 1 kg m^2 reflected at the joint\n"
        "rotor_damping = 5e-4            # B_m [N m s/rad]: 5 N m s/rad at the joint\n"
        "gear_ratio = 0.01               # r: a 100:1 reduction\n"
    )


def _posix(path: str | os.PathLike[str]) -> str:
    """``path`` absolute, with forward slashes (TOML strings, any platform)."""
    return os.path.abspath(os.fspath(path)).replace(os.sep, "/")
