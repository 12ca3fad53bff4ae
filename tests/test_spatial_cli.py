"""Sweeps, the approximator comparison and ``qbss-pin cell`` on the spatial cells (issue 27).

Checked against independent paths: a sweep row against the same run made directly with
:func:`~qbss_pin.studies.study.run_controller` and measured by
:func:`~qbss_pin.studies.metrics.run_metrics`; a perturbed spatial cell against the nominal
URDF models (masses doubled link by link, the chain's geometry scaled about each link's
frame, so forward kinematics in the root frame scales by the factor); the comparison's
regressor size against the built controller's; the ``cell`` report's holding torques against
the object-space gravity wrench they must balance.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from qbss_pin.cli.commands import main
from qbss_pin.model.spatial_cell_description import (
    load_spatial_cell,
    load_spatial_cell_description,
    placement_from_xyz_rpy,
)
from qbss_pin.studies.metrics import SPATIAL_METRIC_KEYS, run_metrics
from qbss_pin.studies.scenario import load_scenario, with_horizon
from qbss_pin.studies.study import run_controller
from qbss_pin.sweeps.cell_variation import CellVariation
from qbss_pin.sweeps.frame import read_sweep_table
from qbss_pin.sweeps.runner import run_sweep, table_columns
from qbss_pin.sweeps.spec import DEFAULT_SPATIAL_METRICS, SweepError, sweep_from_text
from qbss_pin.sweeps.summary import load_table, success_table
from qbss_pin.sweeps.table import parse_float, read_rows

HORIZON = 0.03  # [s]: 30 controller samples of a 1 kHz spatial run

SPEC = f"""
name = "spatial-tiny"
scenario = "ur5-pair-spatial"
controllers = ["observer"]
metrics = ["rms_position_error_last_half_m", "rms_rotation_error_last_half_rad",
           "rms_internal_moment_error_Nm", "max_rotation_error_rad", "path_extent_m"]
tracking_bound = 0.05

[set]
"simulation.horizon" = {HORIZON}

[grid]
"cell.object_mass" = [3.0, 6.0]   # [kg]: the nominal box, then twice as heavy
"""


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    spec = sweep_from_text(SPEC, "spatial-tiny.toml")
    out = tmp_path_factory.mktemp("spatial-sweep") / "out"
    outcome = run_sweep(spec, out, workers=1, progress=False)
    return spec, out, outcome, read_rows(out / "results.csv", table_columns(spec))


def test_a_sweep_over_a_spatial_scenario_records_the_spatial_metrics(sweep):
    spec, out, outcome, rows = sweep
    assert spec.scenario.spatial and outcome.counts == {"completed": 2, "diverged": 0, "failed": 0}
    nominal = run_metrics(
        run_controller(with_horizon(load_scenario("ur5-pair-spatial"), HORIZON), "observer")
    )  # the same run made directly: the nominal mass of the cell file is 3 kg
    row = rows[0]
    assert row["cell.object_mass"] == "3.0" and row["status"] == "completed"
    for name in spec.metrics:  # the table holds the shortest text of the same double
        assert parse_float(row[name]) == nominal[name], name
    heavy = rows[1]  # the plant carries 6 kg: a different run, the same path
    assert parse_float(heavy["path_extent_m"]) == nominal["path_extent_m"]
    assert (
        parse_float(heavy["rms_internal_moment_error_Nm"])
        != nominal["rms_internal_moment_error_Nm"]
    )
    manifest, table_rows = load_table(out)
    table = success_table(manifest, table_rows)
    assert table[0]["runs"] == 2 and table[0]["successes"] == 2  # 0.05 m bound
    assert (out / "summary" / "metric_vs_cell.object_mass.png").stat().st_size > 10_000
    frame = read_sweep_table(out)  # the Python API's typed table
    assert frame["rms_rotation_error_last_half_rad"].tolist() == [
        parse_float(r["rms_rotation_error_last_half_rad"]) for r in rows
    ]


def test_spatial_metrics_default_for_a_spatial_scenario_and_are_refused_on_a_planar_one():
    spatial = sweep_from_text('scenario = "ur5-pair-spatial"\ncontrollers = ["observer"]\n')
    assert spatial.metrics == DEFAULT_SPATIAL_METRICS
    assert set(DEFAULT_SPATIAL_METRICS) & set(SPATIAL_METRIC_KEYS) == {
        "rms_rotation_error_last_half_rad", "rms_internal_moment_error_Nm",
    }  # fmt: skip
    planar = sweep_from_text('scenario = "paper"\ncontrollers = ["observer"]\n')
    assert not set(planar.metrics) & set(SPATIAL_METRIC_KEYS)
    with pytest.raises(SweepError, match=r"spatial runs .*'paper'.* is planar.*ur5-pair-spatial"):
        sweep_from_text('scenario = "paper"\nmetrics = ["rms_rotation_error_last_half_rad"]\n')
    with pytest.raises(SweepError, match=r"unknown metric 'rms_rotation_error'; valid: .*extent"):
        sweep_from_text('scenario = "ur5-pair-spatial"\nmetrics = ["rms_rotation_error"]\n')


def test_spatial_keys_in_a_sweep_are_checked_against_the_scenario():
    text = 'scenario = "paper"\n[grid]\n"gains.rotation_k_v" = [10.0, 20.0]\n'
    with pytest.raises(SweepError, match="applies to spatial cells only"):
        sweep_from_text(text)
    spec = sweep_from_text(text.replace('"paper"', '"ur5-pair-spatial"'))
    assert spec.n_runs == 6 and spec.parameters == ("gains.rotation_k_v",)


@pytest.fixture(scope="module")
def ur5():
    return load_spatial_cell_description("ur5-pair-spatial")


def test_a_perturbed_spatial_cell_scales_the_urdf_models(ur5):
    nominal = ur5.build()
    heavy = CellVariation(link_mass_scale=2.0).build(ur5)
    longer = CellVariation(link_length_scale=1.1).build(ur5)
    rng = np.random.default_rng(7)
    for k in range(2):
        a, b = nominal.arms[k].model, heavy.arms[k].model
        assert a.njoints == b.njoints and nominal.arms[k].ee_frame == heavy.arms[k].ee_frame
        for j in range(1, a.njoints):
            assert b.inertias[j].mass == pytest.approx(2.0 * a.inertias[j].mass, rel=1e-12)
            np.testing.assert_allclose(b.inertias[j].inertia, 2.0 * a.inertias[j].inertia,
                                       rtol=1e-12, atol=1e-15)  # fmt: skip
        arm, arm_long = nominal.arms[k], longer.arms[k]
        for _ in range(3):  # geometric similarity: root_M_ee's position scales by 1.1
            q = rng.uniform(arm.lower, arm.upper)
            p = arm.base_placement.actInv(arm.end_effector_placement(q))
            p_long = arm_long.base_placement.actInv(arm_long.end_effector_placement(q))
            np.testing.assert_allclose(p_long.translation, 1.1 * p.translation, atol=1e-12)
            np.testing.assert_allclose(p_long.rotation, p.rotation, atol=1e-12)
    # the object's placement, grasps and motors are the nominal ones
    assert heavy.grasps[0] == nominal.grasps[0] and heavy.motors == nominal.motors


def test_a_nominal_variation_is_the_cell_file_and_the_spreads_act_per_joint(ur5):
    nominal = load_spatial_cell("ur5-pair-spatial")
    same = CellVariation(link_mass_scale=1.0, object_mass=3.0).build(ur5)
    pose = ur5.nominal_pose
    q = nominal.ik(pose)
    for a, b in zip(nominal.object_space_dynamics(pose, np.zeros(6), q),
                    same.object_space_dynamics(pose, np.zeros(6), q), strict=True):  # fmt: skip
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
    box = CellVariation(object_mass=1.5).build(ur5).rigid_object
    assert box.mass == 1.5
    np.testing.assert_allclose(box.inertia, 0.5 * np.asarray(ur5.rigid_object.inertia), rtol=1e-14)
    s = 0.2
    spread = CellVariation(motor_resistance_spread=s, motor_torque_constant_spread=0.1,
                           seed=(5, 1)).build(ur5)  # fmt: skip
    assert len(spread.motors) == nominal.nq == 12
    r = np.array([m.resistance for m in spread.motors]) / nominal.motors[0].resistance
    k_m = np.array([m.torque_constant for m in spread.motors]) / nominal.motors[0].torque_constant
    k_b = np.array([m.back_emf_constant for m in spread.motors])
    assert np.all(np.abs(r - 1.0) <= s) and len(set(r.round(12))) == 12  # one draw per joint
    np.testing.assert_allclose(k_b / nominal.motors[0].back_emf_constant, k_m, rtol=1e-14)
    inductance = [m.inductance for m in spread.motors]
    assert inductance == [nominal.motors[0].inductance] * 12  # not spread
    again = CellVariation(motor_resistance_spread=s, motor_torque_constant_spread=0.1,
                          seed=(5, 1)).build(ur5)  # fmt: skip
    assert again.motors == spread.motors  # the seed decides the draws


def test_compare_approximators_on_a_spatial_scenario(tmp_path):
    import qbss_pin as qp
    from qbss_pin.studies.approximator_comparison import scenario_with_approximator
    from qbss_pin.studies.builders import build_cell, build_controller

    scenario = with_horizon(load_scenario("ur5-pair-spatial"), 0.02)
    rows = qp.compare_approximators(scenario, sizes=[5], names=["qbss"], out=tmp_path,
                                    log=lambda message: None)  # fmt: skip
    (row,) = rows
    variant = scenario_with_approximator(scenario, "qbss", 5)
    controller = build_controller("observer", variant, build_cell(variant))
    assert row["regressor_size"] == controller.n_z == 30  # six axes of 5 terms
    assert row["weights_adapted"] == controller.n_weights == 180
    direct = run_metrics(run_controller(variant, "observer", progress=False))
    assert row["rms_rotation_error_last_half_rad"] == direct["rms_rotation_error_last_half_rad"]
    text = (tmp_path / "approximators.md").read_text()
    assert "RMS rotation error last half [deg]" in text
    assert f"{math.degrees(direct['rms_rotation_error_last_half_rad']):.3f}" in text


def test_cell_command_reports_a_spatial_cell(tmp_path, capsys):
    out = tmp_path / "cell.json"
    pose = [0.02, -0.01, 0.47, 0.1, -0.05, 0.2]
    assert main(["cell", "--cell", "ur5-pair-spatial", "--pose", *map(str, pose),
                 "--out", str(out)]) == 0  # fmt: skip
    assert "Spatial cell 'ur5-pair-spatial'" in capsys.readouterr().out
    report = json.loads(out.read_text())
    np.testing.assert_allclose(report["object_pose_xyz_rpy_m_rad"], pose, atol=1e-12)
    assert report["closure_residual"] < 1e-9 and len(report["joint_angles_rad"]) == 12
    M_c = np.array(report["M_c"])
    assert M_c.shape == (6, 6) and np.allclose(M_c, M_c.T) and np.all(np.linalg.eigvalsh(M_c) > 0)
    cell = load_spatial_cell("ur5-pair-spatial")
    placement = placement_from_xyz_rpy(pose[:3], pose[3:])
    q = np.array(report["joint_angles_rad"])
    ee, target = cell.end_effector_placements(q)[1], cell.grasp_placements(placement)[1]
    np.testing.assert_allclose(ee.homogeneous, target.homogeneous, atol=1e-9)
    tau = np.array(report["holding_torques_Nm"])  # they hold the object: wrench = G_c
    np.testing.assert_allclose(cell.object_wrench_of_torques(q, tau, placement),
                               report["G_c_N_Nm"], atol=1e-9)  # fmt: skip
    assert main(["cell", "--cell", "ur5-pair-spatial", "--pose", "0", "0", "0.45"]) == 2
    assert "--pose takes 6 numbers on the spatial cell" in capsys.readouterr().err
    assert main(["cell", "--pose", "0", "1.65", "0", "0"]) == 2
    assert "--pose takes 3 numbers on the planar cell" in capsys.readouterr().err
    assert main(["cell", "--cell", "ur5-pair-spatia"]) == 2
    assert "spatial cells (panda-pair-spatial, ur5-pair-spatial)" in capsys.readouterr().err


def test_a_rotation_bound_adds_the_rotation_error_to_the_success_criterion(sweep, tmp_path):
    from qbss_pin.sweeps.runner import execute_run
    from qbss_pin.sweeps.spec import ROTATION_METRIC

    spec, _, _, rows = sweep
    text = SPEC.replace("tracking_bound = 0.05", "tracking_bound = 0.05\nrotation_bound = 0.01")
    bounded = sweep_from_text(text, "bounded.toml")
    assert bounded.rotation_bound == 0.01 and bounded.metrics[-1] == ROTATION_METRIC
    assert bounded.fingerprint() != spec.fingerprint()
    assert sweep_from_text(SPEC, "again.toml").fingerprint() == spec.fingerprint()
    task = bounded.tasks()[0]  # the nominal run of the fixture: position within 0.05 m
    angle = parse_float(rows[0]["rms_rotation_error_last_half_rad"])  # [rad]
    assert 0.0 < angle and parse_float(rows[0]["rms_position_error_last_half_m"]) <= 0.05
    for bound, success in ((angle * 0.99, "false"), (angle * 1.01, "true")):
        row = execute_run(task, bounded.metrics, 0.05, rotation_bound=bound)["row"]
        assert row["status"] == "completed" and row["success"] == success, bound
        assert parse_float(row[ROTATION_METRIC]) == angle  # the same angle on a spatial run
    for bad in ("0.0", "-1.0", '"1"', "inf"):
        line = f"tracking_bound = 0.05\nrotation_bound = {bad}"
        with pytest.raises(SweepError, match="rotation_bound"):
            sweep_from_text(SPEC.replace("tracking_bound = 0.05", line))


def test_a_random_spatial_key_or_value_on_a_planar_sweep_is_refused_before_any_run():
    random = '[random]\n"gains.rotation_k_v" = { uniform = [10.0, 20.0] }\n'
    with pytest.raises(SweepError, match=r"\[random\] gains.rotation_k_v: .*spatial cells only"):
        sweep_from_text('scenario = "paper"\n' + random)
    assert sweep_from_text('scenario = "ur5-pair-spatial"\n' + random).n_runs == 3
    choice = '[random]\n"trajectory.name" = { choice = ["lemniscate", "spatial-lemniscate"] }\n'
    with pytest.raises(SweepError, match="'spatial-lemniscate' is a spatial path"):
        sweep_from_text('scenario = "paper"\n' + choice)


def test_a_spatial_sweep_gives_the_same_table_on_two_local_processes(sweep, tmp_path):
    spec, out, _, _ = sweep  # the serial table of the fixture
    outcome = run_sweep(spec, tmp_path / "two", workers=2, progress=False, summary=False)
    assert outcome.executed == 2
    assert (tmp_path / "two" / "results.csv").read_text() == (out / "results.csv").read_text()
