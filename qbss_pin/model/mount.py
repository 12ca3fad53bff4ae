"""Where a spatial robot stands in the cell: the mount of a planar sub-chain.

Cell frame (DESIGN section 2): x to the right, y up, z out of the plane, gravity
``(0, -g, 0)``. A *standing* robot (its root z axis up) is mounted with

- its root z axis along the cell's +y;
- its sub-chain's common axis (the first kept joint's axis) along the cell's +z or -z;
- its root origin at ``(x, y)`` in the plane (where it stands: ``y`` is the height of the
  floor or pedestal top), shifted along the plane normal so that the end-effector frame's
  origin lies in ``z = 0``, the plane in which the object moves (offsets along the axis, as
  the UR shoulder and elbow offsets, then only matter for the picture).

*Facing* ``+x`` (``-x``) means: with the kept joints at zero (locked joints at their
values) the end effector lies on the +x (-x) side of joint 1's axis. For a UR5 and a Panda
this is the robot's root +x direction (the UR5 arm lies stretched along root +x; the Panda's
hand is 0.088 m forward of its column).

For a standing robot the two choices are coupled: once root z is up, the only freedom left
is a turn about the vertical, and the two turns that put the common axis on the plane normal
differ by a half turn, which flips both the facing and the direction of the common axis. So
the facing decides whether the common axis points along cell +z or -z; a joint whose axis
points along -z turns clockwise seen from +z: its joint sign in the planar model is -1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from qbss_pin.errors import MountError
from qbss_pin.model.subchain import Subchain

#: Smallest horizontal distance between the end effector and joint 1 that defines a facing [m].
_FACING_MIN = 1e-6
#: Values of the ``facing`` cell key and their sign along the cell x axis.
FACINGS = {"+x": 1, "-x": -1}


@dataclass(frozen=True)
class StandingMount:
    """Where a standing robot is placed in the cell and which way it faces.

    Attributes:
        x: Cell x of the root origin [m].
        y: Cell y of the root origin (height of the floor or pedestal top) [m].
        facing: ``"+x"`` (reaches towards +x) or ``"-x"``; see the module docstring.

    Raises:
        MountError: ``facing`` is not ``"+x"`` or ``"-x"``, or the position is not finite.
    """

    x: float = 0.0
    y: float = 0.0
    facing: str = "+x"

    def __post_init__(self) -> None:
        """Validate the facing and the position."""
        if self.facing not in FACINGS:
            raise MountError(
                f"mount facing = {self.facing!r} is invalid: use '+x' (the robot reaches "
                "towards +x) or '-x'"
            )
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise MountError(f"mount position ({self.x}, {self.y}) [m] must be finite")

    @property
    def sign(self) -> int:
        """+1 for ``"+x"``, -1 for ``"-x"``."""
        return FACINGS[self.facing]


def standing_root_placement(
    subchain: Subchain, mount: StandingMount, max_tilt: float = 1e-4
) -> pin.SE3:
    """Placement ``cell_M_root`` of the robot's root frame for a standing mount.

    The first kept joint's axis is put exactly on the plane normal (so the planar model is
    exact); the root z axis goes to the cell's +y up to the axis' tilt out of the root's
    horizontal plane (URDFs with rounded angles: the SO-101's 2.7e-6 rad).

    Args:
        subchain: The sub-chain (its reduced model, in the root frame).
        mount: Position and facing.
        max_tilt: Largest accepted angle between the common axis and the root's horizontal
            plane [rad].

    Raises:
        MountError: The common axis is not horizontal in the root frame (a standing robot
            cannot put it on the plane normal), or the end effector is on joint 1's axis with
            the kept joints at zero (the facing is undefined).
    """
    axis = np.asarray(subchain.axis_check.axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    up = np.array([0.0, 0.0, 1.0])
    vertical = float(axis @ up)
    tilt = math.asin(min(1.0, abs(vertical)))
    name = subchain.robot.name
    if tilt > max_tilt:
        raise MountError(
            f"robot {name!r}: the common axis of {', '.join(subchain.urdf_joint_names())} is "
            f"{np.round(axis, 9).tolist()} in the root frame, {math.degrees(tilt):.6g} deg out "
            "of the horizontal plane: a standing robot cannot put it along the plane normal; "
            "choose joints whose axes are horizontal (qbss-pin robots lists them)"
        )
    cell_up = up - vertical * axis  # root z made exactly perpendicular to the axis
    cell_up /= np.linalg.norm(cell_up)
    forward = np.cross(cell_up, axis)  # horizontal, perpendicular to the axis
    model = subchain.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, subchain.reduced_configuration(np.zeros(3)))
    p_ee = data.oMf[subchain.ee_frame_id].translation.copy()
    ahead = float(forward @ (p_ee - data.oMi[1].translation))
    if abs(ahead) < _FACING_MIN:
        raise MountError(
            f"robot {name!r}: with the kept joints at zero the end effector is "
            f"{abs(ahead):.3g} m from joint 1's vertical plane: the facing is undefined"
        )
    axis_sign = mount.sign * (1 if ahead > 0.0 else -1)
    # rows: the cell's x, y, z axes expressed in the root frame (x = y cross z)
    rotation = np.vstack([axis_sign * forward, cell_up, axis_sign * axis])
    z_shift = -float(rotation[2] @ p_ee)
    return pin.SE3(rotation, np.array([mount.x, mount.y, z_shift]))
