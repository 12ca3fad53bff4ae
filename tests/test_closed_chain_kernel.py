"""The compiled kernels against the readable reference code they replace in the hot path."""

from __future__ import annotations

import numpy as np
import pytest

from qbss_pin import CooperativeCell
from qbss_pin.model.kernels import internal_force

RNG = np.random.default_rng(7)
POSES = [
    np.array([RNG.uniform(-0.5, 0.5), RNG.uniform(1.45, 1.85), RNG.uniform(-0.3, 0.3)])
    for _ in range(100)
]


@pytest.fixture(scope="module")
def cell() -> CooperativeCell:
    return CooperativeCell.default()


def test_compiled_ik_equals_reference_solver(cell: CooperativeCell) -> None:
    for x in POSES:
        poses = cell.grasp_poses(x)
        reference = np.concatenate(
            [arm.ik(tuple(poses[i]), arm_label=i + 1) for i, arm in enumerate(cell.arms)]
        )
        np.testing.assert_allclose(cell.ik(x), reference, rtol=0, atol=1e-12)


def test_ik_of_many_poses_is_the_ik_of_each_up_to_the_first_out_of_reach(
    cell: CooperativeCell,
) -> None:
    from qbss_pin.errors import ParameterError, UnreachablePoseError

    poses = np.array(POSES)
    q, reached = cell.ik_rows(poses)
    assert reached == len(poses)
    np.testing.assert_array_equal(q, np.array([cell.ik(x) for x in POSES]))
    far = poses.copy()
    far[57] = (3.0, 3.0, 0.0)  # out of both arms' reach
    q, reached = cell.ik_rows(far)
    assert reached == 57
    np.testing.assert_array_equal(q[:57], np.array([cell.ik(x) for x in POSES[:57]]))
    with pytest.raises(UnreachablePoseError):
        cell.ik(far[57])
    with pytest.raises(ParameterError, match=r"shape \(n, 3\)"):
        cell.ik_rows(poses[:, :2])


@pytest.mark.parametrize(
    "scenario", ["paper", "paper-asymmetric", "paper-long-reach", "ur5-pair", "ur5-panda"]
)
def test_condition_numbers_of_many_configurations_are_pinocchios(scenario: str) -> None:
    # the planar chains' Jacobians against Pinocchio's frame Jacobians of the cell's model
    # (for the robots: their reduced models), at joint angles anywhere in (-3, 3) rad
    from qbss_pin import load_scenario
    from qbss_pin.errors import ParameterError
    from qbss_pin.studies.builders import build_cell

    cell = build_cell(load_scenario(scenario))
    q = np.random.default_rng(5).uniform(-3.0, 3.0, size=(200, 6))
    q[7, 1] = q[7, 2] = 0.0  # an arm stretched out: singular where its links are aligned
    reference = np.array([cell.jacobian_condition_numbers(row) for row in q])
    kappa = cell.jacobian_condition_number_rows(q)
    regular = reference < 1e12  # singular: inf, or as large as rounding leaves it
    assert 0 < np.count_nonzero(~regular) <= 2
    np.testing.assert_allclose(kappa[regular], reference[regular], rtol=1e-9)
    assert np.all(kappa[~regular] > 1e12)
    with pytest.raises(ParameterError, match=r"shape \(n, 6\)"):
        cell.jacobian_condition_number_rows(q[:, :3])


def test_compiled_internal_force_equals_projector(cell: CooperativeCell) -> None:
    for x in POSES[:30]:
        F = RNG.normal(scale=10.0, size=6)
        rho = cell._rho(x[2])
        np.testing.assert_allclose(
            internal_force(rho, F), cell.internal_force_projector(x) @ F, rtol=0, atol=1e-12
        )
