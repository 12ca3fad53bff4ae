"""Perturbed cells against scaling laws, the unperturbed cell and a written cell file."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qbss_pin.errors import ParameterError
from qbss_pin.model.cell_description import load_cell, load_cell_description
from qbss_pin.model.cooperative_cell import CooperativeCell
from qbss_pin.model.resources import urdf_path
from qbss_pin.sweeps.cell_variation import CellVariation, scaled_urdf

X_O = np.array([0.3, 1.6, 0.1])
RNG = np.random.default_rng(3)


@pytest.fixture(scope="module")
def description():
    return load_cell_description("default")


def test_nominal_variation_is_the_default_cell(description):
    _assert_same_dynamics(CooperativeCell.default(), CellVariation().build(description), 0.0)


def _assert_same_dynamics(a: CooperativeCell, b: CooperativeCell, rtol: float) -> None:
    """M_c, C_c, G_c of two cells agree at one pose and a random twist."""
    q = a.ik(X_O)
    xd = RNG.normal(size=3)
    for x, y in zip(
        a.object_space_dynamics(X_O, xd, q), b.object_space_dynamics(X_O, xd, q), strict=True
    ):
        np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol)


def _model(text: str, tmp_path, name: str) -> pin.Model:
    path = tmp_path / name
    path.write_text(text)
    return pin.buildModelFromUrdf(str(path))


def test_scaled_urdf_scales_masses_lengths_and_inertias(tmp_path):
    text = urdf_path("arm_left").read_text()
    s_m, s_l = 1.7, 1.3
    m0 = _model(text, tmp_path, "a.urdf")
    m1 = _model(scaled_urdf(text, mass_scale=s_m, length_scale=s_l), tmp_path, "b.urdf")
    for k in range(1, m0.njoints):
        np.testing.assert_allclose(m1.jointPlacements[k].translation,
                                   s_l * m0.jointPlacements[k].translation)  # fmt: skip
        np.testing.assert_allclose(m1.inertias[k].mass, s_m * m0.inertias[k].mass)
        np.testing.assert_allclose(m1.inertias[k].lever, s_l * m0.inertias[k].lever)
        np.testing.assert_allclose(m1.inertias[k].inertia, s_m * s_l**2 * m0.inertias[k].inertia)
    # dynamics of a geometrically similar arm: M scales by s_m s_l^2, gravity by s_m s_l
    q = RNG.uniform(-2, 2, 3)
    for m in (m0, m1):
        m.gravity.linear = np.array([0.0, -9.81, 0.0])
    d0, d1 = m0.createData(), m1.createData()
    np.testing.assert_allclose(pin.crba(m1, d1, q), s_m * s_l**2 * pin.crba(m0, d0, q), rtol=1e-12)
    g0 = pin.computeGeneralizedGravity(m0, d0, q)
    np.testing.assert_allclose(pin.computeGeneralizedGravity(m1, d1, q), s_m * s_l * g0, rtol=1e-12)


def test_length_scale_scales_reach_and_forward_kinematics(description):
    s = 1.05
    nominal = CooperativeCell.default()
    longer = CellVariation(link_length_scale=s).build(description)
    q = nominal.ik(X_O)
    base = np.array([[-0.7, 0.5], [0.7, 0.5]])
    ee0 = nominal.end_effector_poses(q).reshape(2, 3)
    ee1 = longer.end_effector_poses(q).reshape(2, 3)
    np.testing.assert_allclose(ee1[:, :2] - base, s * (ee0[:, :2] - base), atol=1e-12)
    np.testing.assert_allclose(ee1[:, 2], ee0[:, 2], atol=1e-12)
    assert longer.arms[0].reach[1] == pytest.approx(s * nominal.arms[0].reach[1])


def test_object_mass_matches_a_written_cell_file(description, tmp_path):
    text = tmp_path / "c.toml"
    source = load_cell_description("default").source
    original = open(source).read()
    text.write_text(
        original.replace("mass = 1.0 ", "mass = 2.0 ")
        .replace('"arm_left.urdf"', f'"{urdf_path("arm_left")}"')
        .replace('"arm_right.urdf"', f'"{urdf_path("arm_right")}"')
    )
    written = load_cell(text)
    assert written.rigid_object.mass == 2.0
    _assert_same_dynamics(written, CellVariation(object_mass=2.0).build(description), 1e-14)


def test_motor_spread_factors(description):
    v = CellVariation(motor_resistance_spread=0.2, motor_torque_constant_spread=0.1, seed=(4, 2))
    nominal = description.motor
    motors = v.motors(nominal)
    r = np.array([m.resistance for m in motors]) / nominal.resistance
    k = np.array([m.torque_constant for m in motors]) / nominal.torque_constant
    kb = np.array([m.back_emf_constant for m in motors]) / nominal.back_emf_constant
    assert np.all(np.abs(r - 1) <= 0.2) and len(set(r)) == 6
    assert np.all(np.abs(k - 1) <= 0.1)
    np.testing.assert_array_equal(k, kb)  # one physical constant in SI units
    assert all(m.inductance == nominal.inductance for m in motors)
    assert v.motors(nominal) == motors  # reproducible from the seed
    assert CellVariation(motor_resistance_spread=0.2, seed=(4, 3)).motors(nominal) != motors
    cell = v.build(description)
    np.testing.assert_allclose(cell.reflected_damping, [m.reflected_damping for m in motors])


def test_bad_values_are_refused():
    with pytest.raises(ParameterError, match="out of range"):
        CellVariation(object_mass=-1.0)
    with pytest.raises(ParameterError, match=r"in \[0, 1\)"):
        CellVariation(motor_inductance_spread=1.5)
    with pytest.raises(ParameterError, match="unknown cell parameter"):
        CellVariation.from_values({"tyre_pressure": 1.0}, seed=(0,))
    with pytest.raises(ParameterError, match="length_scale"):
        scaled_urdf("<robot/>", length_scale=0.0)
    with pytest.raises(ParameterError, match="not a valid URDF"):
        scaled_urdf("<robot")
