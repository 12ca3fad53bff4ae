"""A ready-to-edit cell file for a pair of one robot: ``qbss-pin robots NAME``.

:func:`cell_template` stands two copies of a robot's planar sub-chain face to face and
searches a small grid, in units of the chain's reach ``R``, for a layout in which the paper's
path (85), scaled to the robot, stays inside both arms' workspaces and joint limits: the
robots' distance, the height of the path, the elbow branch and whether the tools point at
the box (grasp angles 0 and pi) or down (both -pi/2). It returns the commented cell file
and the scenario keys that go with it (``trajectory.center``, ``trajectory.scale``).

The numbers are a starting point: the object mass, the motors and the controller's gains
are the DESIGN-section-3 style defaults of the shipped real-robot cells, to be edited and
checked with ``qbss-pin stability`` (docs/real-robots.md, worked example).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from qbss_pin.errors import JointLimitError, SubchainError, UnreachablePoseError
from qbss_pin.model.mount import StandingMount
from qbss_pin.model.robot_catalogue import planar_chains
from qbss_pin.model.robot_loading import load_robot
from qbss_pin.model.robot_registry import robot_files
from qbss_pin.model.subchain import PRESETS
from qbss_pin.model.subchain_arm import SubchainArm

#: Width in x of the paper's path (85) at scale 1 [m].
PAPER_PATH_WIDTH = 0.7817
#: Reach of the UR5 sub-chain to tool0 [m]: the shipped ur5-pair's path scale 0.3 is for it.
_UR5_REACH = 0.912
_SAMPLES = 90


@dataclass(frozen=True)
class CellTemplate:
    """A generated cell file and the scenario keys that go with it.

    Attributes:
        text: The commented cell file (TOML).
        center: Suggested ``trajectory.center`` [m].
        scale: Suggested ``trajectory.scale``.
        margin: Smallest distance of a joint to its position limits along the path [rad].
        condition: Largest arm-Jacobian condition number along the path.
    """

    text: str
    center: tuple[float, float]
    scale: float
    margin: float
    condition: float


def cell_template(
    name: str, joints: Sequence[str] | None = None, lock: Mapping[str, float] | None = None
) -> CellTemplate:
    """The cell file of two ``name`` robots facing each other (see the module docstring).

    Args:
        name: An example-robot-data short name.
        joints: The planar chain (default: the robot's preset, else its first qualifying
            triple).
        lock: Lock values [rad] by joint name (default: neutral).

    Raises:
        UnknownRobotError: Unknown robot (lists the available ones).
        SubchainError: The robot has no planar chain a standing robot can carry, or no
            layout of the grid keeps the path within reach and joint limits.
    """
    files = robot_files(name)
    robot = load_robot(files)
    triple, ee = _chain_of(files.name, joints)
    arms = {
        facing: SubchainArm(robot, StandingMount(0.0, 0.0, facing), triple, lock, ee, 1)
        for facing in ("+x", "-x")
    }
    left = arms["+x"]
    reach = float(sum(math.hypot(p[0], p[1]) for p in left.chain[1:]))
    height = float(left.chain[0][1])
    scale = round(0.3 * reach / _UR5_REACH, 2)
    length = round(0.33 * reach, 2)
    best: tuple[float, float, tuple] | None = None
    for elbow in (-1, 1):
        for psi in (0.0, -math.pi / 2):
            for a in (0.45, 0.55, 0.65, 0.75):
                for h in (0.05, 0.2, 0.35, 0.5):  # the box above the first joint
                    layout = (elbow, psi, round(a * reach, 2), round(height + h * reach, 2))
                    score = _score(arms, layout, length, scale)
                    if score is not None and (best is None or score[:2] > best[:2]):
                        best = (*score, layout)
    if best is None:
        raise SubchainError(
            f"robot {files.name!r}: no standing layout of the search grid keeps the scaled path "
            f"within reach and joint limits of {', '.join(left.joint_names)}; write the cell "
            "file by hand (docs/real-robots.md)"
        )
    margin, neg_cond, (elbow, psi, a, yc) = best
    text = _render(files.name, left, (a, yc), elbow, psi, length, (0.0, yc), scale)
    return CellTemplate(text, (0.0, yc), scale, min(margin, math.pi), -neg_cond)


def _chain_of(name: str, joints: Sequence[str] | None) -> tuple[tuple[str, str, str], str | None]:
    """The kept joints and the end-effector frame of the template."""
    chains = planar_chains(name)
    ee = chains.ee_frame
    if joints is not None:
        return (joints[0], joints[1], joints[2]), ee
    if name in PRESETS:
        return PRESETS[name], ee
    usable = [t for t, l3 in zip(chains.triples, chains.ee_lengths, strict=True) if l3 is not None]
    if not usable:
        found = "; ".join(", ".join(t.joints) for t in chains.triples) or "none"
        raise SubchainError(
            f"robot {name!r} has no planar chain a standing robot can carry to its "
            f"end-effector frame {ee!r} (qualifying triples: {found}); give the joints"
        )
    return usable[0].joints, ee


def _score(
    arms: dict[str, SubchainArm], layout: tuple, length: float, scale: float
) -> tuple[float, float] | None:
    """``(margin, -condition)`` of a layout, or ``None`` if the path leaves a workspace."""
    elbow, psi, a, yc = layout
    left, right = arms["+x"], arms["-x"]
    left.elbow, right.elbow = elbow, -elbow
    margin, cond = math.inf, 0.0
    t = np.linspace(0.0, 2.0 * math.pi, _SAMPLES)
    x_d = 0.5 * scale * np.cos(t + 4.0) / (1.0 + np.sin(t) ** 2)
    y_d = yc + 0.5 * scale * np.sin(t) * np.cos(t) / (1.0 + np.sin(t) ** 2)
    for x, y in zip(x_d, y_d, strict=True):
        for arm, base, grasp, angle in (
            (left, -a, x - length / 2, psi),
            (right, a, x + length / 2, math.pi - psi),
        ):
            try:
                q = arm.ik((grasp - base, y, angle))
                arm.check_limits(q)
            except (UnreachablePoseError, JointLimitError):
                return None
            margin = min(margin, float(np.min(np.minimum(q - arm.lower, arm.upper - q))))
            cond = max(cond, float(np.linalg.cond(_planar_jacobian(arm, q))))
    return min(margin, 1.0), -cond


def _planar_jacobian(arm: SubchainArm, q: np.ndarray) -> np.ndarray:
    """The planar Jacobian (3x3) of the arm's chain at ``q`` [rad] (closed form)."""
    points = [np.array(arm.chain[0][:2])]
    total = 0.0
    for k in range(3):
        total += arm.signs[k] * float(q[k])
        c, s = math.cos(total), math.sin(total)
        v = arm.chain[k + 1]
        points.append(points[-1] + np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]]))
    ee = points[3]
    J = np.empty((3, 3))
    for i in range(3):
        J[:, i] = arm.signs[i] * np.array([-(ee[1] - points[i][1]), ee[0] - points[i][0], 1.0])
    return J


def _render(
    name: str,
    arm: SubchainArm,
    mount: tuple[float, float],
    elbow: int,
    psi: float,
    length: float,
    center: tuple[float, float],
    scale: float,
) -> str:
    """The cell file text."""
    a, _ = mount
    joints = ", ".join(f'"{j}"' for j in arm.joint_names)
    locks = "\n".join(f"{k} = {v!r}" for k, v in arm.locked.items()) or "# (none)"
    ee = arm.subchain.ee_frame
    tool = "pointing at the box" if psi == 0.0 else "pointing down"
    width = PAPER_PATH_WIDTH * scale
    l1, l2, l3 = (math.hypot(p[0], p[1]) for p in arm.chain[1:])
    lo, hi = arm.lower, arm.upper
    limits = ", ".join(f"[{lo[k]:.4g}, {hi[k]:.4g}]" for k in range(3))
    psi2 = math.remainder(math.pi - psi, 2 * math.pi)  # the mirror image of arm 1's

    def arm_block(label: str, side: str, x: float, facing: str, branch: int) -> str:
        return f"""[{label}]                          # {side} arm
robot = "{name}"
joints = [{joints}]   # the planar chain, base to tip
ee_frame = "{ee}"
ee_axis = "auto"                # phi = in-plane direction of the ee frame's axis (z first)
{f"elbow = {branch}":<31} # IK branch: sign of sin(angle from link 1 to link 2)
meshes = "collision"            # viewer meshes: "collision" (small run.html) or "visual"

[{label}.lock]                     # locked joints [rad] (their neutral values, within limits)
{locks}

[{label}.mount]                    # the robot stands with its base z axis along the cell's +y
x = {x!r}
y = 0.0                         # floor height [m]
facing = "{facing}"
"""

    return f"""# Two {name} robots (example-robot-data) facing each other, generated by
# `qbss-pin robots {name}`: the planar chain {", ".join(arm.joint_names)}
# (in-plane links {l1:.4f}, {l2:.4f}, {l3:.4f} m; joint signs {arm.signs} facing +x; position
# limits {limits} rad), tools {tool}.
# The scaled path (85) stays within reach and joint limits at this layout; to run the paper's
# study on it, save this file as {name}-pair.toml and give a scenario these keys:
#   cell = "{name}-pair.toml"
#   [trajectory]
#   {f"center = [{center[0]!r}, {center[1]!r}]":<29} # [m]
#   {f"scale = {scale!r}":<29} # the path is {width:.3f} m wide in x
# e.g. qbss-pin run ur5-pair --set cell={name}-pair.toml --set "trajectory.center=[{center[0]!r}, \
{center[1]!r}]" --set trajectory.scale={scale!r}
# then check the gains with qbss-pin stability (docs/real-robots.md, worked example).
name = "{name}-pair"
description = "two {name} (example-robot-data) facing each other (generated by qbss-pin robots)"

{arm_block("arm1", "left", -a, "+x", elbow)}
{arm_block("arm2", "right", a, "-x", -elbow)}
[object]
mass = 1.0                      # [kg]: edit (within the robots' payload)
{f"size = [{length!r}, 0.05, 0.05]":<31} # box edges [m]; I_zz = m (a^2 + b^2) / 12

[grasp]
offsets = [[{-length / 2!r}, 0.0], [{length / 2!r}, 0.0]]   # grasp points in the object frame [m]
angles = [{psi!r}, {psi2!r}]   # ee orientation relative to the object [rad]

[motors]                        # one motor on all six joints (the shipped real-robot cells')
resistance = 0.8                # R [ohm]
inductance = 2.4e-3             # L [H]
back_emf_constant = 0.13        # K_b [V s/rad]
torque_constant = 0.13          # K_m [N m/A]
rotor_inertia = 1e-4            # J_m [kg m^2]
rotor_damping = 5e-4            # B_m [N m s/rad]
gear_ratio = 0.01               # r: a 100:1 reduction
# current_limit = 10.0          # I_max [A] of the drives (optional: none if omitted)
"""
