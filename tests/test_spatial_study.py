"""The study on spatial cells (issue 27, step 6): scenarios, builders, metrics, report, CLI.

- the shipped ``ur5-pair-spatial`` and ``panda-pair-spatial`` scenarios load as spatial
  scenarios (the cell's file kind), round-trip through their TOML, and refuse planar values
  and spatial-only keys on the wrong kind with the key named;
- the builders give the spatial cell, plant, path and six-axis controllers with the
  scenario's gains; the initial pose error is the scenario's offset (checked with SciPy's
  rotations, not the package's error map);
- ``qbss-pin run ur5-pair-spatial`` on a 0.1 s horizon exits 0 and writes metrics.json whose
  spatial keys match an independent computation from the saved arrays (SciPy rotations for
  the rotation error, NumPy norms for the rest), and a report with the spatial table;
- a registered planar controller on a spatial scenario is refused before any run, saying why;
- the planar metrics keep exactly their keys.

The spatial runs are sampled at 1 kHz with ``K_I = 0.3`` for speed (about 3 s each here):
the continuous run at ``K_I = 100`` takes minutes for 0.1 s, and these tests check the study's
plumbing and metrics, not the closed loop's quality.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import qbss_pin as qp
from qbss_pin.cli.commands import main
from qbss_pin.control.spatial_adaptive_controller import (
    SpatialFilteredErrorController,
    SpatialFullStateController,
    SpatialObserverController,
)
from qbss_pin.control.spatial_trajectories import SpatialLemniscate
from qbss_pin.model.spatial_cell import SpatialCell
from qbss_pin.model.spatial_cell_description import (
    load_spatial_cell_description,
    shipped_spatial_cells_directory,
)
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.studies.builders import unregister_controller
from qbss_pin.studies.metrics import METRIC_KEYS, SPATIAL_METRIC_KEYS
from qbss_pin.studies.outputs import _or_skipped
from qbss_pin.studies.scenario import (
    ScenarioError,
    _spatial_digital_law,
    cell_kind,
    scenario_from_text,
)

#: Fast runs: 1 kHz, (18) with a small K_I instead of the digital law (the plumbing, not the loop).
FAST = [
    "simulation.mode=sampled", "simulation.rate=1000", "gains.k_internal=0.3",
    "gains.internal_force_law=paper",
]  # fmt: skip
#: Whether the spatial controllers take the 6-D digital law the shipped scenarios name.
DIGITAL = _spatial_digital_law()
#: What makes a shipped spatial scenario load where they do not (it names the digital law).
LOADABLE = [] if DIGITAL else ["gains.internal_force_law=paper"]


@pytest.fixture(autouse=True)
def _quiet_gain_conditions():
    with warnings.catch_warnings():  # the shipped gains break the proof's conditions (docs)
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        yield


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """``qbss-pin run ur5-pair-spatial`` (observer, 0.1 s, sampled): its folder and status."""
    out = tmp_path_factory.mktemp("spatial") / "ur5"
    args = ["run", "ur5-pair-spatial", "--controller", "observer", "--out", str(out)]
    args += ["--outputs", "results,metrics,report", "--set", "simulation.horizon=0.1"]
    for item in FAST:
        args += ["--set", item]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", qp.GainConditionWarning)
        status = main(args)
    return out, status


# ---------------------------------------------------------------------- scenarios
@pytest.mark.parametrize("name", ["ur5-pair-spatial", "panda-pair-spatial"])
def test_the_shipped_spatial_scenarios_load_as_spatial(name):
    if not DIGITAL:  # the file names the 6-D digital law, which these controllers lack
        with pytest.raises(ScenarioError, match="internal_force_law = 'digital'"):
            qp.load_scenario(name)
    scenario = qp.load_scenario(name, LOADABLE)
    assert scenario.simulation.mode == "sampled" and scenario.simulation.delay_samples == 1
    assert scenario.spatial and scenario.cell == name and cell_kind(name) == "spatial"
    described = load_spatial_cell_description(name)
    t = scenario.trajectory
    assert t.name == "spatial-lemniscate"
    assert t.center == tuple(described.nominal_pose.translation)  # the path's centre [m]
    assert t.plane_rpy == (0.5, 0.0, 0.0) and t.amplitude == (0.15, 0.15)
    assert t.turns == pytest.approx((math.radians(15.0),) * 2)
    assert len(t.initial_offset) == 6 and len(scenario.gains.F_Id) == 12
    again = scenario_from_text(qp.scenario_to_toml(scenario))  # the text holds it all
    assert again == scenario
    assert not qp.load_scenario("paper").spatial and cell_kind("ur5-pair") == "planar"


def test_a_spatial_cell_file_is_spatial_by_its_kind(tmp_path):
    source = shipped_spatial_cells_directory() / "ur5-pair-spatial.toml"
    (tmp_path / "mine.toml").write_text(source.read_text())
    scenario = scenario_from_text('cell = "mine.toml"', base_dir=tmp_path)
    assert scenario.spatial and cell_kind(scenario.cell) == "spatial"
    assert scenario.trajectory.center == (0.0, 0.0, 0.45)  # from the file's nominal pose
    assert isinstance(qp.build_cell(scenario), SpatialCell)


@pytest.mark.parametrize(
    ("base", "override", "named"),
    [
        ("paper", "trajectory.turns=[0.1, 0.1]", "trajectory.turns"),
        ("paper", "gains.rotation_k_v=20", "gains.rotation_k_v"),
        ("paper", "trajectory.name=spatial-lemniscate", "trajectory.name"),
        ("paper", "trajectory.initial_offset=[0, 0, 0, 0, 0, 0]", "trajectory.initial_offset"),
        ("ur5-pair-spatial", "trajectory.name=lemniscate", "spatial-lemniscate"),
        ("ur5-pair-spatial", "trajectory.initial_offset=[0.01, 0.0, 0.0]", "initial_offset"),
        ("ur5-pair-spatial", "trajectory.center=[0.0, 0.4]", "trajectory.center"),
        ("ur5-pair-spatial", "gains.F_Id=[0, 0, 0, 0, 0, 0]", "gains.F_Id"),
        ("ur5-pair-spatial", "gains.F_Id=[0, 0, 0, 0, 0]", "gains.F_Id"),
        ("ur5-pair-spatial", "plant.noise.force_bias=[0, 0, 0, 0, 0, 0]", "force_bias"),
        ("ur5-pair-spatial", "gains.observer_position_error=measured", "observer_position"),
        ("ur5-pair-spatial", "trajectory.plane_rpy=[0.5, 0.0]", "trajectory.plane_rpy"),
        ("ur5-pair-spatial", "gains.posture_gain=-1", "gains.posture_gain"),
    ],
)
def test_bad_values_name_the_key(base, override, named):
    with pytest.raises(ScenarioError, match=named.replace(".", r"\.")):
        qp.load_scenario(base, [*(LOADABLE if base != "paper" else []), override])


def test_the_digital_law_on_a_spatial_scenario_is_refused_until_the_controllers_take_it():
    import inspect

    from qbss_pin.control.spatial_adaptive_controller import SpatialAdaptiveController

    overrides = [*FAST, "gains.internal_force_law=digital"]
    assert DIGITAL == (
        "internal_force_law" in inspect.signature(SpatialAdaptiveController).parameters
    )
    if DIGITAL:
        scenario = qp.load_scenario("ur5-pair-spatial", overrides)  # the law exists: built
        controller = qp.build_controller("observer", scenario, qp.build_cell(scenario))
        assert getattr(controller, "internal_force_law", None) is not None
    else:
        with pytest.raises(ScenarioError, match="internal_force_law = 'digital'"):
            qp.load_scenario("ur5-pair-spatial", overrides)


# ---------------------------------------------------------------------- builders
@pytest.fixture(scope="module")
def ur5():
    more = ["gains.rotation_k_v=30", "gains.rotation_mu=20"]
    scenario = qp.load_scenario("ur5-pair-spatial", [*LOADABLE, *more])
    return scenario, qp.build_cell(scenario)


def test_the_builders_give_the_spatial_objects(ur5):
    scenario, cell = ur5
    assert isinstance(cell, SpatialCell) and cell.arm_sizes == (6, 6)
    plant = qp.build_plant(scenario, cell)
    assert isinstance(plant, SpatialPlant) and plant.voltage_limit == 48.0
    assert plant.disturbance.arm_joints == (6, 6)
    # (84) repeated along each arm: d_1, d_2, d_3, d_1, d_2, d_3 [N m] at t = 0
    assert np.allclose(plant.disturbance(0.0), [0.4, 1.0, 0.0] * 4)
    classes = {"full": SpatialFullStateController, "observer": SpatialObserverController,
               "full-filtered": SpatialFilteredErrorController}  # fmt: skip
    for name, cls in classes.items():
        controller = qp.build_controller(name, scenario, cell)
        assert type(controller) is cls and controller.task_dimensions == (6,)
        g = scenario.gains
        # Assumption 2 per block: K_v = k_v + gamma, K_p = mu K_v (translation, rotation)
        assert np.allclose(controller.K_v, [g.k_v + g.gamma] * 3 + [30.0 + g.gamma] * 3)
        assert np.allclose(controller.K_p[3:], 20.0 * (30.0 + g.gamma))
        rate = scenario.adaptation.learning_rate.for_controller(name)
        assert np.allclose(controller.adaptation_gain, 1.0 / rate)
    assert qp.simulation_options(scenario).t_final == 20.0


def test_the_path_is_the_design_path(ur5):
    scenario, _ = ur5
    described = load_spatial_cell_description("ur5-pair-spatial")
    by_hand = SpatialLemniscate(
        center=tuple(described.nominal_pose.translation),
        amplitude=(0.15, 0.15),
        plane_rotation=(0.5, 0.0, 0.0),
        rotation=described.nominal_pose.rotation,
        angles=(math.radians(15.0), math.radians(15.0)),
    )
    path = qp.build_trajectory(scenario)
    for t in (0.0, 0.7, 2.3):
        for ours, theirs in zip(path.evaluate(t), by_hand.evaluate(t), strict=True):
            assert np.allclose(ours, theirs, atol=1e-15)


def test_the_object_starts_at_the_offset_from_the_path(ur5):
    scenario, cell = ur5
    plant = qp.build_plant(scenario, cell)
    y0 = qp.initial_plant_state(scenario, plant)
    pose_d = qp.build_trajectory(scenario).evaluate(0.0)[0]
    offset = np.array(scenario.trajectory.initial_offset)
    assert np.allclose(y0[:3] - pose_d[:3], offset[:3], atol=1e-15)
    turn = Rotation.from_quat(y0[3:7]) * Rotation.from_quat(pose_d[3:]).inv()  # R R_d^T
    assert np.allclose(turn.as_rotvec(), offset[3:], atol=1e-12)  # world axes [rad]
    assert np.allclose(y0[plant.TWIST], 0.0)


def test_the_panda_scenario_builds_the_posture_task():
    scenario = qp.load_scenario("panda-pair-spatial", LOADABLE)
    cell = qp.build_cell(scenario)
    controller = qp.build_controller("full-filtered", scenario, cell)
    assert cell.arm_sizes == (7, 7)
    assert controller.posture_gain == scenario.gains.posture_gain > 0
    assert controller.posture_damping == scenario.gains.posture_damping > 0


# ---------------------------------------------------------------------- the study
def test_qbss_pin_run_writes_the_spatial_study(study):
    out, status = study
    assert status == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "metrics.json", "observer", "report.md", "scenario.toml",
    ]  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())["observer"]
    assert set(metrics) == set(METRIC_KEYS) | set(SPATIAL_METRIC_KEYS)
    assert metrics["status"] == "completed" and metrics["n_samples"] == 21
    report = (out / "report.md").read_text()
    assert "RMS rotation error, last half [deg]" in report
    assert "RMS internal-moment error [N m]" in report


def test_the_spatial_metrics_match_an_independent_computation(study):
    out, _ = study
    m = json.loads((out / "metrics.json").read_text())["observer"]
    r = qp.load_result(out / "observer" / "result.npz")
    t = r.t
    last = t >= 0.5 * 0.1
    # position: norm of the three position components [m]
    dp = np.linalg.norm(r.x_o[:, :3] - r.x_d[:, :3], axis=1)
    assert m["rms_position_error_last_half_m"] == pytest.approx(np.sqrt(np.mean(dp[last] ** 2)))
    assert m["max_position_error_m"] == pytest.approx(dp.max())
    # rotation: the angle of R_d^T R, with SciPy's quaternions (x, y, z, w) [rad]
    angle = (Rotation.from_quat(r.x_d[:, 3:]).inv() * Rotation.from_quat(r.x_o[:, 3:])).magnitude()
    assert angle.max() > 1e-3  # the run starts 0.03 rad off: something to measure
    assert m["rms_rotation_error_last_half_rad"] == pytest.approx(
        np.sqrt(np.mean(angle[last] ** 2))
    )
    assert m["max_rotation_error_last_half_rad"] == pytest.approx(angle[last].max())
    assert m["rms_rotation_error_whole_rad"] == pytest.approx(np.sqrt(np.mean(angle**2)))
    assert m["max_rotation_error_rad"] == pytest.approx(angle.max())
    # per axis [x, y, z, r_x, r_y, r_z]: the engine's recorded error, independent of metrics
    e = np.asarray(r.signals["pose_error"])
    assert np.allclose(m["max_error_per_axis"], np.abs(e).max(axis=0), rtol=1e-9, atol=1e-12)
    assert np.allclose(
        m["rms_error_last_half_per_axis"], np.sqrt(np.mean(e[last] ** 2, axis=0)), rtol=1e-9
    )
    # the internal wrench: arm 1's force [N] and moment [N m] parts of F_I (F_Id = 0)
    force = np.linalg.norm(r.F_I[:, 0:3], axis=1)
    moment = np.linalg.norm(r.F_I[:, 3:6], axis=1)
    assert np.allclose(r.F_I[:, 0:3], -r.F_I[:, 6:9], atol=1e-6 * force.max())  # f_2 = -f_1
    assert m["rms_internal_force_error_N"] == pytest.approx(np.sqrt(np.mean(force**2)))
    assert m["max_internal_force_error_N"] == pytest.approx(force.max())
    assert m["rms_internal_moment_error_Nm"] == pytest.approx(np.sqrt(np.mean(moment**2)))
    assert m["max_internal_moment_error_Nm"] == pytest.approx(moment.max())
    assert m["rms_internal_moment_error_after_1s_Nm"] is None  # no sample after 1 s
    # the path's extent: the largest edge of the desired positions' box [m]
    extent = np.ptp(r.x_d[:, :3], axis=0).max()
    assert m["path_extent_m"] == pytest.approx(extent)
    assert m["rms_position_error_last_half_per_path_extent"] == pytest.approx(
        m["rms_position_error_last_half_m"] / extent
    )
    # every joint: 12 per-joint margins, the smallest of each arm's six
    q, lower = r.q, np.array(r.metadata["joint_limits"]["lower"], dtype=float)
    upper = np.array(r.metadata["joint_limits"]["upper"], dtype=float)
    margin = np.minimum(q.min(axis=0) - lower, upper - q.max(axis=0))
    assert np.allclose(m["joint_limit_margin_rad_per_joint"], margin)
    assert np.allclose(m["joint_limit_margin_rad_per_arm"], [margin[:6].min(), margin[6:].min()])
    assert m["joints_within_limits"] is bool(margin.min() >= 0)


def test_a_registered_planar_controller_is_refused_on_a_spatial_scenario(tmp_path):
    def planar(scenario, cell):
        return qp.TaskSpacePID(
            qp.CooperativeCell.default(), qp.build_trajectory(qp.load_scenario("paper"))
        )

    qp.register_controller("planar-pid", planar, replace=True)
    try:
        with pytest.raises(ScenarioError, match=r"task_dimensions.*ur5-pair-spatial"):
            spatial = qp.load_scenario("ur5-pair-spatial", FAST)
            qp.run_study(spatial, ["planar-pid"], tmp_path / "out", horizon=0.1)
        assert not (tmp_path / "out").exists()  # refused before any run or output
    finally:
        unregister_controller("planar-pid")


def test_a_drawing_task_that_fails_on_a_spatial_study_is_skipped_with_a_note(capsys):
    def fails():
        raise ValueError("x_o has 7 columns")

    assert _or_skipped("figure fig1_xy_path", fails) == []
    assert "figure fig1_xy_path skipped" in capsys.readouterr().out


def test_planar_metrics_keep_their_keys():
    metrics = qp.run_metrics(qp.simulate_scenario("paper", "observer", horizon=0.05))
    assert set(metrics) == set(METRIC_KEYS)
    assert len(metrics["rms_error_last_half_per_axis"]) == 3
    assert len(metrics["joint_limit_margin_rad_per_joint"]) == 6


def test_a_planar_controller_object_is_refused_on_a_spatial_scenario():
    paper = qp.load_scenario("paper")
    planar = qp.build_controller("observer", paper, qp.build_cell(paper))
    with pytest.raises(ScenarioError, match=r"'observer' \(ObserverController\).*spatial cell"):
        qp.simulate_scenario(qp.load_scenario("ur5-pair-spatial", FAST), planar, horizon=0.1)


def test_the_stability_tool_gives_the_spatial_internal_wrench_verdicts(tmp_path):
    """``stability_report`` of a spatial scenario: the closed-form sampled verdicts, per law.

    Independent reference: with one motor on every joint the internal-wrench loop is the
    planar one-sample channel, whose largest stable ``K_I`` with one sample of delay is
    ``1 / ((1 - a) b)``, ``a = exp(-R T / L)``, ``b`` the joint torque per volt.
    """

    paper = qp.load_scenario("ur5-pair-spatial", ["gains.internal_force_law=paper"])
    report = qp.stability_report(
        paper, tmp_path / "paper", controllers=["full-filtered"], horizon=0.1
    )
    verdict = report["controllers"]["full-filtered"]["sampled"]
    motor = qp.build_cell(paper).motors[0]
    rate = paper.simulation.rate
    a = math.exp(-motor.resistance / (rate * motor.inductance))
    b = motor.joint_torque_per_ampere / motor.resistance
    assert report["spatial"] and report["delay"] == 1
    assert not verdict["stable"]  # K_I = 100 of (18) sampled at 1 kHz
    assert verdict["largest_stable_k_internal"] == pytest.approx(1.0 / ((1.0 - a) * b), rel=1e-2)
    digital = qp.load_scenario("ur5-pair-spatial")
    assert report["controllers"]["full-filtered"]["adaptation"]["not_found"].startswith(
        "the internal-wrench loop is unstable"
    )
    report = qp.stability_report(
        digital, tmp_path / "digital", controllers=["observer"], horizon=0.1
    )
    verdict = report["controllers"]["observer"]["sampled"]
    assert verdict["stable"] and verdict["largest_stable_force_gain_scale"] > 2.0
    adaptation = report["controllers"]["observer"]["adaptation"]
    assert adaptation["short_run_horizon_s"] == 0.1 and adaptation["scenario_gain_within_limit"]
    gain = report["task_input_gain_diagonal"]  # the rotation block answers u several times more
    assert min(gain[3:]) > 2.0 * max(gain[:3])
    written = json.loads((tmp_path / "digital" / "stability.json").read_text())
    assert written["controllers"]["observer"]["sampled"]["law"] == "digital"
