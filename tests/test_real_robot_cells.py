"""The shipped real-robot cells and scenarios: files, the second formulation, limits, runs.

``ur5-pair``, ``panda-pair`` and ``ur5-panda`` (cells and scenarios of the same names): the
closed-chain forward dynamics against Pinocchio's ``constraintDynamics`` on the full model;
the cell-file keys and every bad input of issue 16 (a clear message, exit 2 from the CLI);
the trajectory's ``center`` and ``scale``; the joint limits before a run (refused) and
during one (reported with the time); one short run per shipped scenario (the 20 s
acceptance runs are ``scripts/real_robots_table.py``).
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from qbss_pin.cli.commands import main
from qbss_pin.control.trajectories import Lemniscate
from qbss_pin.errors import (
    CellDescriptionError,
    EndEffectorError,
    JointLimitError,
    LockOutOfLimitsError,
    NonParallelAxesError,
    UnknownJointError,
    UnknownRobotError,
    UnreachablePoseError,
    WorkspaceError,
)
from qbss_pin.model.cell_description import (
    cell_description_from_text,
    load_cell,
    load_cell_description,
    shipped_cells,
)
from qbss_pin.model.full_model import build_full_model, constrained_forward_dynamics
from qbss_pin.simulation.joint_limits import JointLimitWarning
from qbss_pin.studies.builders import build_cell, build_trajectory
from qbss_pin.studies.metrics import run_metrics
from qbss_pin.studies.scenario import ScenarioError, load_scenario, with_values
from qbss_pin.studies.study import run_controller, simulate_scenario
from qbss_pin.studies.workspace_check import check_workspace

REAL = ("ur5-pair", "panda-pair", "ur5-panda")
ROOT = Path(__file__).resolve().parents[1]


def test_shipped_cells_and_scenarios_are_named_the_same() -> None:
    assert set(REAL) <= set(shipped_cells())
    for name in REAL:
        scenario = load_scenario(name)
        assert scenario.cell == name and scenario.name == name
        assert scenario.approximator.time_scale == 20.0
        assert scenario.simulation.horizon == 20.0
        assert scenario.simulation.mode == "continuous"
        description = load_cell_description(name)
        assert all(arm.is_subchain for arm in description.arms)
        text = (ROOT / "qbss_pin" / "studies" / "scenarios" / f"{name}.toml").read_text()
        assert "qbss-pin stability" in text  # the gains' reason is written in the file


@pytest.mark.parametrize("name", REAL)
def test_closed_chain_dynamics_agree_with_constraint_dynamics(name: str) -> None:
    """Same object accelerations and grasp wrenches (1e-8 relative) at random states near
    the scenario's path, with the motors' reflected inertia and damping."""
    scenario = load_scenario(name)
    cell = build_cell(scenario)
    full = build_full_model(cell)
    cx, cy = scenario.trajectory.center
    rng = np.random.default_rng(2026)
    done = 0
    while done < 20:
        offset = rng.uniform([-0.1, -0.06, -0.2], [0.1, 0.06, 0.2])
        x = np.array([cx, cy, 0.0]) + offset
        try:
            q = cell.ik(x)
        except UnreachablePoseError:
            continue
        xd = np.array([*rng.normal(size=2) * 0.2, rng.normal() * 0.5])
        tau = cell.holding_torques(x, q) + rng.uniform(-5.0, 5.0, 6)
        tau_d = rng.uniform(-1.0, 1.0, 6)
        xdd_r, F_r = cell.forward_dynamics(x, xd, tau, tau_d, q)
        xdd_f, F_f = constrained_forward_dynamics(full, cell, x, xd, tau, tau_d, q)
        assert np.linalg.norm(xdd_f - xdd_r) <= 1e-8 * max(np.linalg.norm(xdd_f), 1e-3)
        assert np.linalg.norm(F_f - F_r) <= 1e-8 * max(np.linalg.norm(F_f), 1e-3)
        done += 1


# --------------------------------------------------------------------------- cell files
_ARM2_PLANAR = """
[arm2]
urdf = "arm_right.urdf"
base = [0.7, 0.5, 0.0]
elbow = 1
[object]
mass = 1.0
size = [0.3, 0.05, 0.05]
[grasp]
offsets = [[-0.15, 0.0], [0.15, 0.0]]
angles = [0.0, 3.141592653589793]
"""


def _cell_text(arm1: str) -> str:
    return f"[arm1]\n{arm1}\n{_ARM2_PLANAR}"


def test_a_robot_arm_and_a_planar_arm_in_one_cell() -> None:
    text = _cell_text('robot = "ur5"\n[arm1.mount]\nx = -0.6\ny = 0.0\nfacing = "+x"')
    description = cell_description_from_text(text)
    ur5, planar = description.arms
    assert ur5.is_subchain and ur5.robot == "ur5" and not planar.is_subchain
    assert ur5.mount.facing == "+x" and ur5.base == (-0.6, 0.0, 0.0)
    assert ur5.joints is None and ur5.ee_frame is None  # the preset and the registry's tool0
    cell = description.build()
    assert cell.arms[0].joint_names == ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint")
    assert cell.arms[0].subchain.ee_frame == "tool0"


@pytest.mark.parametrize(
    ("arm1", "error", "message"),
    [
        ('robot = "ur5"\nbase = [0, 0, 0]\n[arm1.mount]\nx = 0\ny = 0\nfacing = "+x"',
         CellDescriptionError, r"both base .* and mount"),
        ('robot = "ur5"\nurdf = "x.urdf"\n[arm1.mount]\nx = 0\ny = 0\nfacing = "+x"',
         CellDescriptionError, r"exactly one of robot .* and urdf"),
        ('robot = "ur5"', CellDescriptionError, r"arm1.robot belongs to a robot sub-chain arm, "
         r"which needs arm1.mount \(x, y, facing\)"),
        ('elbow = 1', CellDescriptionError, r"needs urdf and base .* or robot .* and mount"),
        ('urdf = "arm_left.urdf"\nbase = [0, 0, 0]\njoints = ["a", "b", "c"]',
         CellDescriptionError, r"arm1.joints belongs to a robot sub-chain arm"),
        ('robot = "ur5"\n[arm1.mount]\nx = 0\ny = 0', CellDescriptionError,
         r"missing key arm1.mount.facing"),
        ('robot = "ur5"\n[arm1.mount]\nx = 0\ny = 0\nfacing = "up"', CellDescriptionError,
         r"arm1.mount.facing = 'up' is invalid; use '\+x'"),
        ('robot = "ur5"\n[arm1.mount]\nx = 0\ny = 0\nz = 1\nfacing = "+x"',
         CellDescriptionError, r"unknown key 'z' in \[arm1.mount\]; valid keys: x, y, facing"),
        ('robot = "ur5"\njoints = ["a", "b"]\n[arm1.mount]\nx = 0\ny = 0\nfacing = "+x"',
         CellDescriptionError, r"must be three joint names"),
        ('robot = "ur5"\nmeshes = "fancy"\n[arm1.mount]\nx = 0\ny = 0\nfacing = "+x"',
         CellDescriptionError, r"meshes = 'fancy' is invalid; use collision"),
        ('robot = "iiwa"\n[arm1.mount]\nx = 0\ny = 0\nfacing = "+x"', UnknownRobotError,
         r"arm1.robot = 'iiwa': robot 'iiwa' is not a known robot; available robots: .*ur5"),
    ],
)  # fmt: skip
def test_cell_file_errors_name_the_key(arm1: str, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        cell_description_from_text(_cell_text(arm1), "mine.toml")


_UR5 = 'robot = "ur5"\n[arm1.mount]\nx = -0.6\ny = 0.0\nfacing = "+x"\n'


@pytest.mark.parametrize(
    ("extra", "error", "message"),
    [
        ('joints = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]',
         NonParallelAxesError,
         r"the angle between 'shoulder_pan_joint' and 'shoulder_lift_joint' reaches 90 deg.*"
         r"qualify .*\(shoulder_lift_joint, elbow_joint, wrist_1_joint\)"),
        ('joints = ["shoulder_lift_joint", "elbow", "wrist_1_joint"]', UnknownJointError,
         r"has no joint 'elbow'; its joints: shoulder_pan_joint \(RZ\), shoulder_lift_joint"),
        ("[arm1.lock]\nshoulder_pan_joint = 7.0", LockOutOfLimitsError,
         r"lock value 7 rad of joint 'shoulder_pan_joint' is outside its position limits "
         r"\[-6.28319, 6.28319\] rad"),
        ('ee_frame = "forearm_link"', EndEffectorError,
         r"frame 'forearm_link' is attached to joint 'elbow_joint', which the third kept "
         r"joint 'wrist_1_joint' does not move; frames it moves: wrist_1_link"),
    ],
)  # fmt: skip
def test_subchain_errors_name_the_culprit(extra: str, error: type, message: str) -> None:
    head, mount = _UR5.split("[arm1.mount]")
    if extra.startswith("["):
        text = _cell_text(f"{head}[arm1.mount]{mount}{extra}")
    else:
        text = _cell_text(f"{head}{extra}\n[arm1.mount]{mount}")
    description = cell_description_from_text(text, "mine.toml")
    with pytest.raises(error, match=message) as info:
        description.build()
    assert str(info.value).startswith("cell mine.toml: arm1: ")


def _write_case(tmp_path: Path, arm1: str, overrides: str = "") -> Path:
    """A cell file with ``arm1`` and a scenario running the paper's study on it."""
    cell = tmp_path / "cell.toml"
    cell.write_text(_cell_text(arm1))
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(f'name = "bad"\ncell = "cell.toml"\n{overrides}')
    return scenario


@pytest.mark.parametrize(
    ("arm1", "message"),
    [
        (_UR5.replace('"ur5"', '"iiwa"'), "robot 'iiwa' is not a known robot; available robots"),
        ('robot = "ur5"\njoints = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]'
         '\n[arm1.mount]\nx = -0.6\ny = 0.0\nfacing = "+x"', "reaches 90 deg"),
        ('robot = "ur5"\njoints = ["shoulder_lift_joint", "elbow", "wrist_1_joint"]'
         '\n[arm1.mount]\nx = -0.6\ny = 0.0\nfacing = "+x"', "has no joint 'elbow'; its joints"),
        (_UR5 + "[arm1.lock]\nwrist_3_joint = -9.0", "outside its position limits"),
        ('robot = "ur5"\nee_frame = "upper_arm_link"\n[arm1.mount]\nx = -0.6\ny = 0.0\n'
         'facing = "+x"', "does not move; frames it moves"),
    ],
)  # fmt: skip
def test_cli_bad_input_exits_2_without_traceback(tmp_path: Path, capsys, arm1: str, message: str):
    scenario = _write_case(tmp_path, arm1)
    assert main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("qbss-pin: error: ") and message in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()


def test_a_path_that_needs_a_joint_outside_its_limits(tmp_path: Path, capsys) -> None:
    """Refused before any simulation: arm, joint, first time, value and limit."""
    scenario = with_values(load_scenario("panda-pair"), {"trajectory.center": [0.3, 0.4]})
    with pytest.raises(JointLimitError) as info:
        check_workspace(scenario)
    exc = info.value
    assert (exc.arm, exc.joint) == (2, "panda_joint2") and exc.time == pytest.approx(1.51)
    assert exc.value < exc.lower == pytest.approx(-1.7628)
    assert "first at t = 1.510 s" in str(exc) and "outside its position limits" in str(exc)
    code = main(["run", "panda-pair", "--set", "trajectory.center=[0.3, 0.4]",
                 "--out", str(tmp_path / "out")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "joint 'panda_joint2'" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("unreachable_at", "error"), [(1.6, JointLimitError), (1.0, WorkspaceError)]
)
def test_the_first_sampled_time_that_fails_is_the_one_reported(unreachable_at, error) -> None:
    """A joint limit first left at 1.51 s, and (made up) a pose out of reach after or before."""
    scenario = with_values(load_scenario("panda-pair"), {"trajectory.center": [0.3, 0.4]})
    cell, trajectory = build_cell(scenario), build_trajectory(scenario)
    out_of_reach, solve = trajectory.evaluate(unreachable_at)[0], cell.ik

    def ik(x_o):
        if np.allclose(x_o, out_of_reach):
            raise UnreachablePoseError("made up", arm=1, shortfall=0.01)
        return solve(x_o)

    rows = cell.ik_rows

    def ik_rows(poses):
        q, reached = rows(poses)
        hits = np.flatnonzero(np.all(np.isclose(poses, out_of_reach), axis=1))
        return q, min(reached, int(hits[0])) if len(hits) else reached

    cell.ik, cell.ik_rows = ik, ik_rows
    with pytest.raises(error) as info:
        check_workspace(scenario, cell)
    assert info.value.time == pytest.approx(min(1.51, unreachable_at))


# --------------------------------------------------------------------------- trajectory
def test_center_and_scale_move_and_scale_the_path() -> None:
    paper = load_scenario("paper")
    assert build_trajectory(paper) == Lemniscate()  # the defaults: the paper's path
    scenario = with_values(paper, {"trajectory.center": [0.1, 0.4], "trajectory.scale": 0.3})
    moved, base = build_trajectory(scenario), Lemniscate()
    for t in np.linspace(0.0, 7.0, 15):
        x, xd, xdd = moved.evaluate(float(t))
        x0, xd0, xdd0 = base.evaluate(float(t))
        np.testing.assert_allclose(x[:2], [0.1, 0.4] + 0.3 * (x0[:2] - [0.0, 1.65]), atol=1e-15)
        np.testing.assert_allclose(xd[:2], 0.3 * xd0[:2], atol=1e-15)
        np.testing.assert_allclose(xdd[:2], 0.3 * xdd0[:2], atol=1e-15)
        assert x[2] == 0.0
    constant = with_values(paper, {"trajectory.name": "constant", "trajectory.center": [0.2, 1.5]})
    np.testing.assert_array_equal(build_trajectory(constant).evaluate(3.0)[0], [0.2, 1.5, 0.0])
    with pytest.raises(ScenarioError, match=r"trajectory.scale = 0.0 is out of range: must be > 0"):
        with_values(paper, {"trajectory.scale": 0.0})
    with pytest.raises(ScenarioError, match=r"trajectory.center = .* must be a list of 2 numbers"):
        with_values(paper, {"trajectory.center": [0.0, 1.0, 2.0]})


# --------------------------------------------------------------------------- runs
@pytest.mark.parametrize("name", ["panda-pair", "ur5-panda"])
def test_short_run_of_each_scenario(name: str) -> None:
    result = simulate_scenario(name, "observer", horizon=0.3)
    assert result.completed
    assert float(np.max(result.closure_residual)) < 1e-10
    m = run_metrics(result)
    assert m["joints_within_limits"] is True and m["joint_limit_violation"] is None
    # the fractions, recomputed from the recorded arrays and the arms' URDF limits
    cell = build_cell(load_scenario(name))
    for i, arm in enumerate(cell.arms):
        block = slice(3 * i, 3 * i + 3)
        rate = np.max(np.abs(result.qd[:, block]) / arm.velocity_limit)
        torque = np.max(np.abs(result.tau[:, block]) / arm.effort_limit)
        margin = np.min(np.minimum(result.q[:, block] - arm.lower, arm.upper - result.q[:, block]))
        assert m["peak_joint_rate_fraction_per_arm"][i] == pytest.approx(rate, rel=1e-12)
        assert m["peak_joint_torque_fraction_per_arm"][i] == pytest.approx(torque, rel=1e-12)
        assert m["joint_limit_margin_rad_per_arm"][i] == pytest.approx(margin, rel=1e-12)
    assert m["peak_joint_torque_fraction"] > 0.0
    assert m["peak_joint_torque_fraction_after_1s_per_arm"] == [None, None]  # t < 1 s only


def test_leaving_a_limit_during_a_run_warns_with_the_time() -> None:
    """The plant's arm 1 has a narrower elbow range than the path needs after 0.1 s: the run
    goes on to its end, the warning and the metrics name the joint and the first time."""
    scenario = load_scenario("ur5-pair")
    plant_cell = load_cell("ur5-pair")
    trajectory = build_trajectory(scenario)
    q0 = plant_cell.ik(trajectory.evaluate(0.0)[0] + np.array(scenario.trajectory.initial_offset))
    q_later = [plant_cell.ik(trajectory.evaluate(t)[0])[1] for t in (0.15, 0.3)]
    arm = plant_cell.arms[0]
    arm.lower = arm.lower.copy()
    arm.upper = arm.upper.copy()
    if q_later[-1] > q0[1]:  # a limit between the start and where the elbow goes
        arm.upper[1] = 0.5 * (q0[1] + q_later[-1])
    else:
        arm.lower[1] = 0.5 * (q0[1] + q_later[-1])
    short = with_values(scenario, {"simulation.horizon": 0.3})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_controller(short, "observer", progress=False, check=False,
                                plant_cell=plant_cell)  # fmt: skip
    assert result.completed and result.t[-1] == pytest.approx(0.3)
    found = [w for w in caught if issubclass(w.category, JointLimitWarning)]
    assert len(found) == 1
    violation = result.metadata["joint_limit_violation"]
    assert violation["arm"] == 1 and violation["joint"] == "elbow_joint"
    assert 0.0 < violation["time_s"] < 0.3
    assert f"at t = {violation['time_s']:.6g} s" in str(found[0].message)
    m = run_metrics(result)
    assert m["joints_within_limits"] is False and m["joint_limit_margin_rad_per_arm"][0] < 0.0
    assert m["joint_limit_violation"] == violation


def test_ur5_pair_study_through_the_cli(tmp_path: Path) -> None:
    """The shipped scenario through ``qbss-pin run`` (shortened): exit 0, the new metrics,
    run.html with the UR5's meshes (STL, normals repaired) within the size budget."""
    out = tmp_path / "ur5"
    code = main(["run", "ur5-pair", "--controller", "all", "--set", "simulation.horizon=0.4",
                 "--out", str(out)])  # fmt: skip
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"full", "observer", "full-filtered"}
    for m in metrics.values():
        assert m["status"] == "completed" and m["joints_within_limits"] is True
        assert m["path_width_x_m"] > 0 and len(m["peak_joint_torque_fraction_per_joint"]) == 6
    page = (out / "run.html").read_text()
    assert (out / "run.html").stat().st_size < 25e6
    meshes = [c for c in _commands(page) if _mesh_format(c) == "stl"]
    assert len(meshes) == 3 * 2 * 7  # three runs, two UR5s, seven collision STLs each
    assert {c["path"].split("/")[3] for c in meshes} == {"full", "observer", "full-filtered"}
    for command in meshes:  # the UR's STLs store zero normals; the embedded copies do not
        data = command["object"]["geometries"][0]["data"].data
        records = np.frombuffer(data[84:], dtype=[("n", "<f4", (3,)), ("v", "<f4", (9,)),
                                                  ("a", "<u2")])  # fmt: skip
        assert np.all(np.linalg.norm(records["n"], axis=1) > 0.99)
    assert math.isfinite(metrics["observer"]["rms_position_error_last_half_per_path_width"])


def _commands(page: str) -> list[dict]:
    import base64
    import re

    import umsgpack

    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _mesh_format(command: dict) -> str | None:
    if command.get("type") != "set_object":
        return None
    geometries = command["object"].get("geometries") or [{}]
    return geometries[0].get("format")


def test_a_perturbed_robot_cell_for_robustness_sweeps() -> None:
    """``cell.link_mass_scale`` and ``link_length_scale`` on a robot's URDF: the arms'
    gravity torques scale with the masses, the planar links with the lengths."""
    from qbss_pin.sweeps.cell_variation import CellVariation

    description = load_cell_description("ur5-pair")
    nominal = description.build(motors=False)
    heavier = CellVariation(link_mass_scale=1.2).build(description, motors=False)
    longer = CellVariation(link_length_scale=1.1).build(description, motors=False)
    q = nominal.ik(np.array([0.0, 0.4, 0.0]))
    g = pin.computeGeneralizedGravity(nominal.model, nominal.data, q)
    g_heavy = pin.computeGeneralizedGravity(heavier.model, heavier.data, q)
    np.testing.assert_allclose(g_heavy, 1.2 * g, rtol=1e-12)
    for a, b in zip(nominal.arms[0].chain[1:], longer.arms[0].chain[1:], strict=True):
        assert math.hypot(*b[:2]) == pytest.approx(1.1 * math.hypot(*a[:2]), rel=1e-12)


def test_a_sweep_on_a_robot_cell(tmp_path: Path) -> None:
    spec = tmp_path / "ur5.toml"
    spec.write_text(
        'name = "ur5-masses"\nscenario = "ur5-pair"\ncontrollers = ["observer"]\n'
        '[set]\n"simulation.horizon" = 0.2\n[grid]\n"cell.link_mass_scale" = [0.9, 1.1]\n'
    )
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--no-summary"]) == 0
    import csv

    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["cell.link_mass_scale"] for r in rows] == ["0.9", "1.1"]
    assert [r["status"] for r in rows] == ["completed", "completed"]
    assert all(float(r["rms_position_error_last_half_m"]) < 0.05 for r in rows)


def test_the_learning_rates_are_half_the_predicted_limits() -> None:
    """The scenario comments' claim, through the stability tool: each adaptation gain is about
    half the largest stable gain the frozen-time eigenvalues at t = 0 predict."""
    from qbss_pin.studies.stability import predicted_adaptation_gain_limit

    scenario = load_scenario("ur5-pair")
    for controller in ("observer", "full"):
        limit = predicted_adaptation_gain_limit(
            scenario, controller, high=1e7, tol=0.05, whole_run=False
        )
        gain = 1.0 / scenario.adaptation.learning_rate.for_controller(controller)
        assert 0.4 < gain / limit < 0.6, (controller, gain, limit)
