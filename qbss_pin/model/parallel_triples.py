"""Search a robot for planar 3R sub-chains: revolute joint triples with parallel axes.

A spatial arm whose three chosen revolute joints have parallel (or antiparallel) axes once
the other joints are held fixed is exactly a planar 3R arm (DESIGN section 10).
:func:`find_parallel_triples` lists every such triple of a model with every other joint
locked at its neutral value (projected onto its limits); ``qbss-pin robots`` prints them for
the installed example-robot-data robots, and the sub-chain's error for non-parallel joints
names them as the valid choices.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qbss_pin.model.robot_joints import (
    angles_to_first,
    is_one_dof,
    is_revolute,
    joint_axes,
    neutral_lock_value,
    position_limits,
    sample_joint,
    set_joint,
)

Array = NDArray[np.float64]

#: Shortest in-plane link 1 and 2 of a triple worth mounting [m] (hides finger joints).
MIN_LINK_LENGTH = 0.05
#: Largest tilt of the common axis out of the root's horizontal plane for a standing mount [rad].
HORIZONTAL_TOLERANCE = 1e-4


@dataclass(frozen=True)
class TripleCandidate:
    """A qualifying triple found by :func:`find_parallel_triples`.

    Attributes:
        joints: Names of the three revolute joints, base to tip.
        signs: Axis direction of each joint relative to the first's (+1 parallel, -1 anti).
        lengths: In-plane distances joint 1 -> joint 2 and joint 2 -> joint 3 [m] (kept
            joints at 0, others at their lock values).
        locked: Joints to lock and their values [rad or m] (every other one-DoF joint).
        sensitive: Locked joints between the first and the third kept joint whose value
            matters: with random values for them the axes are no longer parallel. Empty if
            parallelism holds whatever they are locked at.
        max_angle: Largest angle between the first axis and another [rad] over the test
            configurations.
        axis: Unit axis of the first joint in the root frame (kept joints at 0). A standing
            mount needs it horizontal (``axis[2]`` about 0); a vertical axis is a SCARA-like
            arm moving in the horizontal plane.
    """

    joints: tuple[str, str, str]
    signs: tuple[int, int, int]
    lengths: tuple[float, float]
    locked: dict[str, float]
    sensitive: tuple[str, ...]
    max_angle: float
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def horizontal(self) -> bool:
        """Whether the common axis is horizontal in the root frame (a standing mount works)."""
        return abs(self.axis[2]) < HORIZONTAL_TOLERANCE

    @property
    def degenerate(self) -> bool:
        """Whether two consecutive kept axes coincide (an in-plane link under 1 mm)."""
        return min(self.lengths) < 1e-3

    @property
    def usable(self) -> bool:
        """A triple worth mounting standing: horizontal axis, links 1 and 2 >= 5 cm."""
        return self.horizontal and min(self.lengths) >= MIN_LINK_LENGTH


def find_parallel_triples(
    model: pin.Model,
    n_configurations: int = 4,
    tolerance: float = 1e-9,
    seed: int = 0,
    lock: Mapping[str, float] | None = None,
) -> list[TripleCandidate]:
    """Every triple of revolute joints, base to tip on one serial chain, with parallel axes.

    Every other one-DoF joint is locked at ``lock[name]`` or at its neutral value projected
    onto its limits; a triple qualifies if its three axes are parallel or antiparallel at
    ``q_kept = 0`` and at ``n_configurations`` random configurations of the kept joints
    within their limits. For each qualifying triple, the locked joints between the first and
    third kept joint are then given random values, to report which must keep their value.

    Args:
        model: The robot model (fixed base).
        n_configurations: Random kept-joint configurations tested per triple.
        tolerance: Largest accepted angle between axes [rad].
        seed: Seed of the random configurations.
        lock: Lock values [rad or m] overriding the neutral default, by joint name.

    Returns:
        The qualifying triples, ordered by their joint indices.
    """
    lock = dict(lock or {})
    data = model.createData()
    rng = np.random.default_rng(seed)
    revolute = [j for j in range(1, model.njoints) if is_revolute(model, j)]
    base = pin.neutral(model)
    lock_values: dict[int, float] = {}
    for j in range(1, model.njoints):
        if is_one_dof(model, j):
            value = lock.get(model.names[j], neutral_lock_value(model, j))
            lock_values[j] = value
            set_joint(model, base, j, value)
    limits = {j: position_limits(model, j) for j in revolute}
    found: list[TripleCandidate] = []
    for j3 in revolute:
        ancestors = [j for j in model.supports[j3][1:-1] if j in limits]
        for a in range(len(ancestors)):
            for b in range(a + 1, len(ancestors)):
                triple = (ancestors[a], ancestors[b], j3)
                samples = [np.zeros(3)] + [
                    np.array([sample_joint(rng, *limits[j]) for j in triple])
                    for _ in range(n_configurations)
                ]
                worst, signs = _worst_angle(model, data, base, triple, samples)
                if worst > tolerance:
                    continue
                found.append(
                    _candidate(model, data, base, triple, samples, signs, worst, lock_values, rng,
                               tolerance)
                )  # fmt: skip
    return found


def _candidate(
    model: pin.Model,
    data: pin.Data,
    base: Array,
    triple: tuple[int, int, int],
    samples: Sequence[Array],
    signs: Array,
    worst: float,
    lock_values: dict[int, float],
    rng: np.random.Generator,
    tolerance: float,
) -> TripleCandidate:
    """The :class:`TripleCandidate` of a triple that passed the parallel test."""
    q0 = base.copy()
    for j in triple:
        set_joint(model, q0, j, 0.0)
    axis = joint_axes(model, data, q0, triple)[0]  # also runs forward kinematics at q0
    points = [data.oMi[j].translation for j in triple]
    lengths = tuple(
        float(np.linalg.norm(_in_plane(points[k + 1] - points[k], axis))) for k in range(2)
    )
    j1, j3 = triple[0], triple[2]
    between = [
        j for j in model.supports[j3][1:-1] if j1 < j < j3 and j not in triple and j in lock_values
    ]
    sensitive = []
    for j in between:
        trial = base.copy()
        set_joint(model, trial, j, sample_joint(rng, *position_limits(model, j)))
        angle, _ = _worst_angle(model, data, trial, triple, samples[:2])
        if angle > tolerance:
            sensitive.append(model.names[j])
    return TripleCandidate(
        joints=(model.names[triple[0]], model.names[triple[1]], model.names[triple[2]]),
        signs=(int(signs[0]), int(signs[1]), int(signs[2])),
        lengths=(lengths[0], lengths[1]),
        locked={model.names[j]: v for j, v in lock_values.items() if j not in triple},
        sensitive=tuple(sensitive),
        max_angle=worst,
        axis=(float(axis[0]), float(axis[1]), float(axis[2])),
    )


def _worst_angle(
    model: pin.Model,
    data: pin.Data,
    base: Array,
    triple: Sequence[int],
    samples: Sequence[Array],
) -> tuple[float, Array]:
    """Largest axis misalignment [rad] over the kept-joint samples, and the signs at the first."""
    worst, signs = 0.0, np.ones(3, dtype=int)
    for k, sample in enumerate(samples):
        q = base.copy()
        for j, value in zip(triple, sample, strict=True):
            set_joint(model, q, j, float(value))
        angles, s = angles_to_first(joint_axes(model, data, q, triple))
        if k == 0:
            signs = s
        elif np.any(s != signs):
            return math.pi / 2, signs
        worst = max(worst, float(angles.max()))
        if worst > 1e-3:  # clearly not parallel: stop early
            break
    return worst, signs


def _in_plane(vector: Array, normal: Array) -> Array:
    """``vector`` without its component along the unit ``normal``."""
    return vector - float(vector @ normal) * normal
