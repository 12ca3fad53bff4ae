"""Planar sub-chains of spatial robots: locking, the parallel-axes check, the errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbss_pin.errors import (
    EndEffectorError,
    LockOutOfLimitsError,
    NonParallelAxesError,
    NotRevoluteError,
    NotSerialError,
    SubchainError,
    UnknownJointError,
)
from qbss_pin.model.parallel_triples import find_parallel_triples
from qbss_pin.model.robot_joints import neutral_lock_value
from qbss_pin.model.robot_loading import load_robot
from qbss_pin.model.subchain import Subchain

UR = ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint")
PANDA = ("panda_joint2", "panda_joint4", "panda_joint6")


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5", ("visual", "collision"))


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def test_ur5_reduced_model(ur5) -> None:
    sub = Subchain(ur5)  # the preset joints
    assert sub.joints == UR and sub.ee_frame == "tool0"
    assert sub.model.nq == sub.model.nv == 3 and sub.model.njoints == 4
    assert sub.locked == {"shoulder_pan_joint": 0.0, "wrist_2_joint": 0.0, "wrist_3_joint": 0.0}
    assert sub.model.frames[sub.ee_frame_id].parentJoint == 3
    np.testing.assert_allclose(sub.axis_check.axis, [0, 1, 0], atol=1e-15)
    assert sub.axis_check.signs == (1, 1, 1)
    assert max(sub.axis_check.max_angles) < 1e-12
    np.testing.assert_allclose(sub.velocity_limit, [3.15, 3.15, 3.2])
    np.testing.assert_allclose(sub.effort_limit, [150.0, 150.0, 28.0])
    np.testing.assert_allclose(sub.lower, [-2 * math.pi, -math.pi, -2 * math.pi], atol=1e-10)
    # the meshes of the locked links stay attached (merged into the kept/fixed parents)
    assert len(sub.geometry["visual"].geometryObjects) == 7
    assert len(sub.geometry["collision"].geometryObjects) == 8


def test_panda_reduced_model_merges_the_locked_links(panda) -> None:
    sub = Subchain(panda, PANDA)
    assert set(sub.locked) == {
        "panda_joint1",
        "panda_joint3",
        "panda_joint5",
        "panda_joint7",
        "panda_finger_joint1",
        "panda_finger_joint2",
    }
    assert all(v == 0.0 for v in sub.locked.values())
    assert sub.axis_check.signs == (1, -1, -1)  # joints 4 and 6 turn the other way
    np.testing.assert_allclose(sub.lower, [-1.7628, -3.0718, -0.0175])
    np.testing.assert_allclose(sub.upper, [1.7628, -0.0698, 3.7525])
    np.testing.assert_allclose(sub.velocity_limit, [2.175, 2.175, 2.61])
    np.testing.assert_allclose(sub.effort_limit, [87.0, 87.0, 12.0])
    total = sum(panda.model.inertias[j].mass for j in range(panda.model.njoints))
    reduced = sum(sub.model.inertias[j].mass for j in range(sub.model.njoints))
    assert reduced == pytest.approx(total, rel=1e-14)


def test_neutral_lock_is_projected_onto_the_limits(panda) -> None:
    """``pin.neutral`` ignores limits: the Panda's joint 4, limited to [-3.07, -0.07] rad,
    would be locked at 0; the default lock is the nearest value within the limits."""
    model = panda.model
    assert neutral_lock_value(model, model.getJointId("panda_joint4")) == pytest.approx(-0.0698)
    assert neutral_lock_value(model, model.getJointId("panda_joint3")) == 0.0
    with pytest.raises(NonParallelAxesError):  # joint 4 locked: 2, 6 and 7 are not parallel
        Subchain(panda, ("panda_joint2", "panda_joint6", "panda_joint7"))


def test_configuration_maps(panda) -> None:
    sub = Subchain(panda, PANDA)
    q = sub.random_configuration(np.random.default_rng(1))
    assert np.all(q >= sub.lower) and np.all(q <= sub.upper)
    full = sub.full_configuration(q)
    np.testing.assert_array_equal(full[sub.full_v_indices], q)
    np.testing.assert_array_equal(sub.angles(sub.reduced_configuration(q)), q)


def test_unknown_joint_lists_the_robots_joints(ur5) -> None:
    with pytest.raises(
        UnknownJointError, match=r"no joint 'elbow'; its joints: .*elbow_joint \(RY\)"
    ):
        Subchain(ur5, ("shoulder_lift_joint", "elbow", "wrist_1_joint"))
    with pytest.raises(UnknownJointError, match=r"no joint 'nope'"):
        Subchain(ur5, UR, lock={"nope": 0.0})


def test_prismatic_joint_is_refused(panda) -> None:
    with pytest.raises(NotRevoluteError, match=r"panda_finger_joint1.*PY, not a one-DoF revolute"):
        Subchain(panda, ("panda_joint2", "panda_joint4", "panda_finger_joint1"))


def test_non_parallel_triple_gives_the_angle_and_the_valid_triples(ur5) -> None:
    with pytest.raises(NonParallelAxesError) as info:
        Subchain(ur5, ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"))
    message = str(info.value)
    assert "between 'shoulder_pan_joint' and 'shoulder_lift_joint' reaches 90 deg" in message
    assert "(shoulder_lift_joint, elbow_joint, wrist_1_joint)" in message


def test_a_lock_value_can_break_parallelism(panda) -> None:
    with pytest.raises(
        NonParallelAxesError, match=r"panda_joint3 = 0.5, .* locked: the angle .* reaches 28.65 deg"
    ):
        Subchain(panda, PANDA, lock={"panda_joint3": 0.5})


def test_locks_outside_the_chain_keep_it_parallel(ur5) -> None:
    sub = Subchain(ur5, UR, lock={"shoulder_pan_joint": 1.0, "wrist_2_joint": math.pi / 2})
    c, s = math.cos(1.0), math.sin(1.0)
    np.testing.assert_allclose(sub.axis_check.axis, [-s, c, 0.0], atol=1e-15)


def test_lock_value_outside_its_limits(panda) -> None:
    with pytest.raises(
        LockOutOfLimitsError,
        match=r"lock value 3 rad of joint 'panda_joint1' is outside its position limits "
        r"\[-2.8973, 2.8973\] rad",
    ):
        Subchain(panda, PANDA, lock={"panda_joint1": 3.0})
    with pytest.raises(LockOutOfLimitsError, match=r"panda_finger_joint1.*\[0, 0.04\] m"):
        Subchain(panda, PANDA, lock={"panda_finger_joint1": 0.05})


def test_a_kept_joint_cannot_be_locked(ur5) -> None:
    with pytest.raises(SubchainError, match=r"'elbow_joint' is one of the three kept joints"):
        Subchain(ur5, UR, lock={"elbow_joint": 0.1})


def test_end_effector_frame_not_moved_by_the_third_joint(ur5) -> None:
    with pytest.raises(
        EndEffectorError,
        match=r"'forearm_link' is attached to joint 'elbow_joint', which the third kept joint "
        r"'wrist_1_joint' does not move; frames it moves: wrist_1_link.*tool0",
    ):
        Subchain(ur5, UR, ee_frame="forearm_link")
    with pytest.raises(EndEffectorError, match=r"no frame 'flange'.*tool0"):
        Subchain(ur5, UR, ee_frame="flange")
    sub = Subchain(ur5, UR, ee_frame="wrist_3_link")  # behind the locked wrist_2 / wrist_3
    assert sub.model.frames[sub.ee_frame_id].parentJoint == 3


def test_joints_must_be_one_chain_base_to_tip(ur5) -> None:
    with pytest.raises(
        NotSerialError,
        match=r"order them base to tip: shoulder_lift_joint, elbow_joint, wrist_1_joint",
    ):
        Subchain(ur5, ("elbow_joint", "shoulder_lift_joint", "wrist_1_joint"))
    with pytest.raises(NotSerialError, match=r"different branches"):
        Subchain(load_robot("baxter"), ("left_s1", "left_e1", "right_w1"))
    with pytest.raises(SubchainError, match="exactly three joints"):
        Subchain(ur5, ("shoulder_lift_joint", "elbow_joint"))


def test_robot_without_a_preset_names_its_triples() -> None:
    with pytest.raises(SubchainError, match=r"no preset planar chain.*j2s6s200_joint_2"):
        Subchain(load_robot("kinova"))


def test_find_parallel_triples(ur5, panda) -> None:
    triples = find_parallel_triples(ur5.model)
    preset = next(t for t in triples if t.joints == UR)
    assert preset.sensitive == () and preset.horizontal and preset.usable
    assert preset.lengths == pytest.approx((0.425, 0.39225))
    found = find_parallel_triples(panda.model)
    assert [t.joints for t in found] == [PANDA]
    assert found[0].sensitive == ("panda_joint3", "panda_joint5")
    assert found[0].signs == (1, -1, -1)


def test_rounded_right_angles_are_snapped() -> None:
    xarm = load_robot("xarm7", snap=False)
    assert not [t for t in find_parallel_triples(xarm.model) if not t.degenerate]
    with pytest.raises(NonParallelAxesError, match=r"reaches 0.000"):
        Subchain(xarm, ("joint2", "joint4", "joint6"))
    sub = Subchain(load_robot("xarm7"), ("joint2", "joint4", "joint6"))
    assert sub.axis_check.signs == (1, -1, 1)


def test_joint_named_like_a_link_keeps_its_urdf_name() -> None:
    so100 = load_robot("so100", ("collision",))
    sub = Subchain(so100, lock={"gripper": 0.5})  # the URDF name works
    assert sub.locked["gripper_joint"] == 0.5
    assert sub.ee_frame == "gripper" and "collision" in sub.geometry
