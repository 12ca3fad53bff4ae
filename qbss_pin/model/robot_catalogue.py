"""Which installed example-robot-data robots contain a planar 3R chain, and what it looks like.

:func:`planar_chains` loads one robot (no meshes) and lists its joint triples with parallel
axes that a standing robot can carry in the cell plane (common axis horizontal in the root
frame, in-plane links 1 and 2 of at least 5 cm); :func:`catalogue` does it for every
installed robot of the registry. ``qbss-pin robots`` prints both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from qbss_pin.errors import ModelError
from qbss_pin.model.parallel_triples import TripleCandidate, find_parallel_triples
from qbss_pin.model.robot_joints import set_joint
from qbss_pin.model.robot_loading import frame_id, load_robot, snap_right_angles
from qbss_pin.model.robot_registry import REGISTRY, available_robots, robot_files


@dataclass
class RobotChains:
    """The planar 3R chains of one robot.

    Attributes:
        name: Registry short name.
        urdf: The URDF file.
        kind: Registry kind (``arm``, ``humanoid``, ...).
        n_joints: Number of joints of the robot.
        triples: Qualifying triples a standing robot can mount (see the module docstring).
        ee_lengths: In-plane length from the third joint to the registry's end-effector
            frame for each triple [m] (``None`` if that frame is not moved by the triple).
        ee_frame: The registry's end-effector frame, or ``None``.
        snapped: Placements snapped to exact right angles before the search.
        error: Why the robot could not be loaded, or ``None``.
    """

    name: str
    urdf: Path
    kind: str
    n_joints: int = 0
    triples: list[TripleCandidate] = field(default_factory=list)
    ee_lengths: list[float | None] = field(default_factory=list)
    ee_frame: str | None = None
    snapped: int = 0
    error: str | None = None


def planar_chains(name: str) -> RobotChains:
    """The planar 3R chains of the installed robot ``name`` (see the module docstring).

    Every joint outside a triple is locked at its neutral value projected onto its limits;
    a triple is listed with the joints to lock and their values, and those between its first
    and third joint whose value matters (``TripleCandidate.sensitive``).

    Raises:
        UnknownRobotError: ``name`` is not an installed robot (lists the available ones).
    """
    files = robot_files(name)
    out = RobotChains(files.name, files.urdf, files.kind, ee_frame=files.ee_frame)
    try:
        model = load_robot(files).model
    except ModelError as exc:
        out.error = str(exc)
        return out
    out.n_joints = model.njoints - 1
    found = [t for t in find_parallel_triples(model) if t.usable]
    if not found and not files.snap:  # rounded right angles in the URDF? (xArm7, iCub)
        snapped = model.copy()
        count = snap_right_angles(snapped)
        again = [t for t in find_parallel_triples(snapped) if t.usable] if count else []
        if again:
            found, model, out.snapped = again, snapped, count
    out.triples = found
    out.ee_lengths = [_ee_length(model, t, files.ee_frame) for t in found]
    return out


def catalogue(kinds: tuple[str, ...] | None = ("arm",)) -> list[RobotChains]:
    """:func:`planar_chains` of every installed registry robot of the given kinds (all: None).

    Robots that share one URDF file are scanned once, under their first name.
    """
    seen: set[Path] = set()
    out = []
    for name in available_robots():
        entry = REGISTRY[name]
        if kinds is not None and entry.kind not in kinds:
            continue
        chains = planar_chains(name)
        if chains.urdf in seen:
            continue
        seen.add(chains.urdf)
        out.append(chains)
    return out


def _ee_length(model: pin.Model, triple: TripleCandidate, ee: str | None) -> float | None:
    """In-plane distance from the third joint to the frame ``ee`` (kept joints at 0) [m]."""
    if ee is None or not model.existFrame(ee):
        return None
    j3 = model.getJointId(triple.joints[2])
    fid = frame_id(model, ee)
    if j3 not in model.supports[model.frames[fid].parentJoint]:
        return None
    q = pin.neutral(model)
    for joint, value in triple.locked.items():
        set_joint(model, q, model.getJointId(joint), value)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    axis = np.asarray(triple.axis)
    d = data.oMf[fid].translation - data.oMi[j3].translation
    return float(np.linalg.norm(d - (d @ axis) * axis))
