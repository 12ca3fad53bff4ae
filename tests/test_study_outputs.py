"""Study outputs (metrics, figures, report) on synthetic runs whose metrics are known exactly.

The runs are built from analytic signals: a constant error of (3, 4) mm in x, y over the
last half (so the xy error norm is 5 mm), 50 mm in x over the first half, an orientation
error of 2 mrad across the +-pi seam, a 12 V sinusoid sampled over whole periods after the
first second (RMS 12/sqrt(2) exactly) after a 100 V spike before it, a constant internal
force of +-0.2 N, an observer velocity error of norm 0.5 m/s up to 1 s and 5 mm/s afterwards.
"""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from qbss_pin.simulation.result import ARRAY_FIELDS, SimulationResult
from qbss_pin.studies.figures import CONTROLLER_STYLES, PLANAR_FIGURES, plot_study
from qbss_pin.studies.metrics import METRIC_KEYS, run_metrics, study_metrics
from qbss_pin.studies.report import format_number, write_report

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
T_FINAL = 10.0
DT = 0.01
ALL_FIGURES = list(PLANAR_FIGURES)  # a planar study: the spatial figures have no data


def make_result(
    controller: str = "full",
    dt: float = DT,
    scale: float = 1.0,
    observer: bool = False,
    adaptive: bool = True,
    with_xdd_o: bool = True,
    n_samples: int | None = None,
    failure_time: float | None = None,
) -> SimulationResult:
    """A synthetic run on ``t = 0, dt, ..., T_FINAL - dt`` (whole voltage periods after 1 s).

    ``scale`` multiplies the last-half position errors (3 mm, 4 mm) and the observer error.
    """
    t = np.arange(0.0, T_FINAL - 1e-9, dt)
    if n_samples is not None:
        t = t[:n_samples]
    n = t.size
    last = t >= T_FINAL / 2
    x_d = np.column_stack([0.1 * np.cos(t), 1.5 + 0.1 * np.sin(t), np.full(n, 0.3)])
    xd_d = np.column_stack([-0.1 * np.sin(t), 0.1 * np.cos(t), np.zeros(n)])
    error = np.zeros((n, 3))
    error[:, 0] = np.where(last, 0.003 * scale, 0.05)
    error[:, 1] = np.where(last, 0.004 * scale, 0.0)
    error[:, 2] = 0.002
    x_o = x_d + error
    # across the seam: desired pi - 1 mrad, actual -pi + 1 mrad is an error of +2 mrad
    x_d[last, 2] = math.pi - 0.001
    x_o[last, 2] = -math.pi + 0.001
    xd_o = xd_d + np.column_stack([np.cos(3 * t), np.sin(3 * t), 0.1 * t])
    # six motors: 12 V sinusoids of period 1 s with phases on the sample grid; 100 V before 1 s
    period_samples = round(1.0 / dt)
    phases = 2 * np.pi * np.arange(6)[None, :] * 10 / period_samples
    voltages = 12.0 * np.sin(2 * np.pi * t[:, None] + phases)
    voltages[t < 1.0] = 100.0
    F_I = np.tile([0.2, -0.2, 0.2, -0.2, 0.2, -0.2], (n, 1))
    arrays: dict[str, np.ndarray] = {}
    for f in fields(SimulationResult):
        if f.name in ("signals", "metadata"):
            continue
        if f.name == "t":
            arrays[f.name] = t
        elif f.name == "controller_states":
            arrays[f.name] = np.zeros((n, 4))
        else:
            arrays[f.name] = np.zeros((n, *ARRAY_FIELDS.get(f.name, (3,))))
    arrays.update(x_o=x_o, xd_o=xd_o, x_d=x_d, xd_d=xd_d, voltages=voltages, F_I=F_I)
    arrays["voltage_commands"] = voltages.copy()
    u = np.column_stack([np.sin(t), np.cos(t), 0.5 * np.sin(2 * t)])
    sigma = np.column_stack([0.3 * np.cos(t), -0.2 * np.ones(n), 0.1 * t / T_FINAL])
    xdd_o = u + sigma
    if "xdd_o" in arrays:
        arrays["xdd_o"] = xdd_o
    signals: dict[str, np.ndarray] = {}
    if adaptive:
        signals["u"] = u
        signals["sigma_hat"] = sigma * (1.0 - np.exp(-t))[:, None]
        signals["weight_norm"] = (2.5 * t / t[-1])[:, None] if n > 1 else np.zeros((n, 1))
    if observer:
        estimate_error = np.where(
            (t <= 1.0)[:, None], [0.3, 0.4, 0.0], [0.003 * scale, 0.004 * scale, 0.0]
        )
        signals["velocity_estimate"] = (xd_o - xd_d) + estimate_error
    metadata = {
        "controller": controller,
        "status": "completed",
        "wall_time_s": 1.5,
        "options": {"t_final": T_FINAL},
    }
    if failure_time is not None:
        metadata["status"] = "failed"
        metadata["failure"] = {
            "kind": "divergence",
            "message": "currents left the bound 100 A",
            "time_s": failure_time,
            "quantity": "currents",
        }
    result = SimulationResult(**arrays, signals=signals, metadata=metadata)
    if with_xdd_o and "xdd_o" not in arrays:  # before SimulationResult gains the field
        result.xdd_o = xdd_o  # type: ignore[attr-defined]
    if not with_xdd_o and "xdd_o" in arrays:
        result.xdd_o = None  # type: ignore[assignment]
    return result


def three_controller_study(dt: float = DT) -> dict[str, SimulationResult]:
    return {
        "full": make_result("full", dt=dt, scale=1.0),
        "observer": make_result("observer", dt=dt, scale=0.5, observer=True),
        "full-filtered": make_result("full-filtered", dt=dt, scale=0.8),
    }


# ---------------------------------------------------------------------- metrics
def test_metrics_of_a_completed_run_are_exact() -> None:
    m = run_metrics(make_result(observer=True))
    n_first, n_last = 500, 500  # t < 5 s and t >= 5 s
    assert set(METRIC_KEYS) <= set(m)
    assert m["rms_position_error_last_half_m"] == pytest.approx(0.005, rel=1e-12)
    assert m["max_position_error_m"] == pytest.approx(0.05, rel=1e-12)
    assert m["max_position_error_last_half_m"] == pytest.approx(0.005, rel=1e-12)
    whole_xy = math.sqrt((n_first * 0.05**2 + n_last * 0.005**2) / (n_first + n_last))
    assert m["rms_position_error_whole_m"] == pytest.approx(whole_xy, rel=1e-12)
    assert m["rms_orientation_error_last_half_rad"] == pytest.approx(0.002, rel=1e-9)
    assert m["rms_error_last_half_per_axis"] == pytest.approx([0.003, 0.004, 0.002], rel=1e-9)
    whole_x = math.sqrt((n_first * 0.05**2 + n_last * 0.003**2) / (n_first + n_last))
    whole_y = math.sqrt(n_last * 0.004**2 / (n_first + n_last))
    assert m["rms_error_whole_per_axis"] == pytest.approx([whole_x, whole_y, 0.002], rel=1e-9)
    assert m["max_error_per_axis"] == pytest.approx([0.05, 0.004, 0.002], rel=1e-9)
    assert m["max_error_last_half_per_axis"] == pytest.approx([0.003, 0.004, 0.002], rel=1e-9)
    assert m["peak_voltage_after_1s_V"] == pytest.approx(12.0, rel=1e-12)
    assert m["rms_voltage_V"] == pytest.approx(12.0 / math.sqrt(2.0), rel=1e-12)
    assert m["rms_internal_force_error_N"] == pytest.approx(0.2, rel=1e-12)
    assert m["observer_velocity_error_rms_first_s"] == pytest.approx(0.5, rel=1e-12)
    assert m["observer_velocity_error_rms_last_half"] == pytest.approx(0.005, rel=1e-12)
    assert m["final_weight_norm"] == pytest.approx(2.5, rel=1e-12)
    assert m["wall_time_s"] == 1.5
    assert m["simulated_time_s"] == pytest.approx(T_FINAL - DT)
    assert m["t_final_s"] == T_FINAL
    assert m["diverged"] is False
    assert m["diverged_at_s"] is None
    assert m["controller"] == "full"
    json.dumps(m, allow_nan=False)


def test_metrics_without_observer_or_weights_are_none() -> None:
    m = run_metrics(make_result(adaptive=False))
    assert m["observer_velocity_error_rms_first_s"] is None
    assert m["observer_velocity_error_rms_last_half"] is None
    assert m["final_weight_norm"] is None


def test_internal_force_error_is_relative_to_the_desired_force() -> None:
    result = make_result()
    result.metadata["F_Id"] = [0.2, -0.2, 0.2, -0.2, 0.2, -0.2]
    assert run_metrics(result)["rms_internal_force_error_N"] == pytest.approx(0.0, abs=1e-15)
    result.metadata["F_Id"] = [0.5, 0.1, 0.5, 0.1, 0.5, 0.1]  # errors +-0.3 everywhere
    assert run_metrics(result)["rms_internal_force_error_N"] == pytest.approx(0.3, rel=1e-12)


def test_last_half_falls_back_to_the_last_sample_time() -> None:
    result = make_result()
    del result.metadata["options"]
    m = run_metrics(result)
    # t_final = 9.99 s: the last half starts at 4.995 s, i.e. at the sample t = 5.00 s
    assert m["t_final_s"] == pytest.approx(T_FINAL - DT)
    assert m["rms_position_error_last_half_m"] == pytest.approx(0.005, rel=1e-12)


def test_metrics_of_a_diverged_run_cover_what_exists() -> None:
    m = run_metrics(make_result("observer", observer=True, n_samples=3, failure_time=0.025))
    assert m["diverged"] is True
    assert m["diverged_at_s"] == 0.025
    assert m["status"] == "failed"
    assert m["failure_message"] == "currents left the bound 100 A"
    assert m["simulated_time_s"] == pytest.approx(0.02)
    assert m["n_samples"] == 3
    assert m["max_position_error_m"] == pytest.approx(0.05, rel=1e-12)
    assert m["rms_error_whole_per_axis"] == pytest.approx([0.05, 0.0, 0.002], rel=1e-9)
    # windows the run never reached
    assert m["rms_position_error_last_half_m"] is None
    assert m["rms_error_last_half_per_axis"] == [None, None, None]
    assert m["peak_voltage_after_1s_V"] is None
    assert m["rms_voltage_V"] is None
    assert m["observer_velocity_error_rms_last_half"] is None
    assert m["observer_velocity_error_rms_first_s"] == pytest.approx(0.5, rel=1e-12)
    json.dumps(m, allow_nan=False)


def test_non_finite_samples_are_left_out() -> None:
    result = make_result(n_samples=600, failure_time=5.99)
    result.x_o[-1] = np.nan
    result.voltages[-1] = np.inf
    m = run_metrics(result)
    assert m["rms_position_error_last_half_m"] == pytest.approx(0.005, rel=1e-12)
    assert m["peak_voltage_after_1s_V"] == pytest.approx(12.0, rel=1e-12)
    json.dumps(m, allow_nan=False)


def test_study_metrics_keeps_the_study_order() -> None:
    study = three_controller_study()
    metrics = study_metrics(study)
    assert list(metrics) == ["full", "observer", "full-filtered"]
    assert metrics["observer"]["rms_position_error_last_half_m"] == pytest.approx(0.0025)


# ---------------------------------------------------------------------- figures
def _assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert len(data) > 1000
    assert data.startswith(PNG_SIGNATURE)


@pytest.fixture(scope="module")
def plotted_study(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[dict[str, SimulationResult], Path, list[Path]]:
    """A three-controller study plotted once into ``<root>/figures`` (shared by two tests)."""
    root = tmp_path_factory.mktemp("study")
    study = three_controller_study(dt=0.05)
    return study, root, plot_study(study, root / "figures")


def test_plot_study_writes_every_figure(
    plotted_study: tuple[dict[str, SimulationResult], Path, list[Path]],
) -> None:
    import matplotlib.pyplot as plt

    _, root, paths = plotted_study
    assert [p.name for p in paths] == [f"{stem}.png" for stem in ALL_FIGURES]
    for path in paths:
        _assert_png(path)
    assert sorted(p.name for p in (root / "figures").iterdir()) == sorted(p.name for p in paths)
    assert plt.get_fignums() == []


def test_plot_study_with_a_diverged_observer(tmp_path: Path) -> None:
    study = three_controller_study(dt=0.05)
    study["observer"] = make_result(
        "observer", observer=True, n_samples=3, failure_time=0.025, dt=0.01
    )
    study["observer"].voltages[-1] = 1e6  # a blow-up must not flatten the other curves
    paths = plot_study(study, tmp_path)
    assert [p.name for p in paths] == [f"{stem}.png" for stem in ALL_FIGURES]
    for path in paths:
        _assert_png(path)


def test_plot_study_skips_figures_without_data(tmp_path: Path) -> None:
    study = {
        "full": make_result("full", dt=0.05, with_xdd_o=False),
        "pid": make_result("pid", dt=0.05, adaptive=False),
    }
    paths = plot_study(study, tmp_path)
    names = {p.stem for p in paths}
    assert "fig6_velocity_estimation_error" not in names  # no observer
    assert "fig7_uncertainty_estimate" not in names  # no xdd_o / no sigma_hat
    assert "weights" in names  # the adaptive run has weights
    assert {"fig1_xy_path", "fig2_voltages_arm1", "tracking_error"} <= names
    assert plot_study({}, tmp_path / "empty") == []


def test_plot_study_formats(tmp_path: Path) -> None:
    study = {"observer": make_result("observer", dt=0.1, observer=True)}
    only = ("fig1_xy_path", "fig6_velocity_estimation_error")
    paths = plot_study(study, tmp_path, formats=("svg", "pdf"), only=only)
    assert [p.name for p in paths] == [f"{stem}.{fmt}" for stem in only for fmt in ("svg", "pdf")]
    svg = next(p for p in paths if p.suffix == ".svg").read_text()
    assert "<svg" in svg
    assert next(p for p in paths if p.suffix == ".pdf").read_bytes().startswith(b"%PDF")
    with pytest.raises(ValueError, match="png, svg, pdf"):
        plot_study(study, tmp_path, formats=("bmp",))
    with pytest.raises(ValueError, match="fig1_xy_path"):
        plot_study(study, tmp_path, only=("fig8",))


def test_controller_colours_are_the_documented_ones() -> None:
    assert CONTROLLER_STYLES["full"]["color"] == "tab:blue"
    assert CONTROLLER_STYLES["observer"]["color"] == "tab:red"
    assert CONTROLLER_STYLES["full-filtered"]["color"] == "tab:green"


def test_failed_savefig_leaves_no_debris_and_keeps_old_figure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import matplotlib.figure
    import matplotlib.pyplot as plt

    study = {"full": make_result("full", dt=0.1)}
    old = tmp_path / "fig1_xy_path.png"
    old.write_bytes(PNG_SIGNATURE + b"an earlier figure")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def broken_savefig(self: object, *args: object, **kwargs: object) -> None:
        target = Path(str(args[0]))
        target.write_bytes(b"half-written")
        raise RuntimeError("disk full")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken_savefig)
    with pytest.raises(RuntimeError, match="disk full"):
        plot_study(study, tmp_path)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before
    assert plt.get_fignums() == []


# ---------------------------------------------------------------------- report
def _table_row(report: str, name: str) -> list[str]:
    for line in report.splitlines():
        if line.startswith(f"| {name} |"):
            return [cell.strip() for cell in line.strip().strip("|").split("|")]
    raise AssertionError(f"no table row for {name}")


def test_format_number() -> None:
    assert format_number(3.0) == "3.00"
    assert format_number(12.0) == "12.0"
    assert format_number(8.48528137) == "8.49"
    assert format_number(0.0123) == "0.0123"
    assert format_number(9.9996) == "10.0"
    assert format_number(0.0) == "0"
    assert format_number(None) == "n/a"
    assert format_number(1.234e-5) == "1.23e-05"


def test_report_table_comparisons_and_figures(
    plotted_study: tuple[dict[str, SimulationResult], Path, list[Path]],
) -> None:
    study, tmp_path, figures = plotted_study
    metrics = study_metrics(study)
    scenario = 'name = "paper"\n[controller]\ngamma = 5.0\n'
    path = write_report(study, metrics, tmp_path, scenario, figures, notes=["a note"])
    assert path == tmp_path / "report.md"
    report = path.read_text()

    assert "```toml\n" + scenario.rstrip("\n") + "\n```" in report
    header = _table_row(report, "controller")
    row = _table_row(report, "full")
    cells = dict(zip(header, row, strict=True))
    assert cells["status"] == "completed"
    assert cells["RMS error, last half, x / y / phi [mm / mm / mrad]"] == "3.00 / 4.00 / 2.00"
    assert cells["max error, whole run, x / y / phi [mm / mm / mrad]"] == "50.0 / 4.00 / 2.00"
    assert cells["RMS xy error, last half [mm]"] == "5.00"
    assert cells["peak voltage, t >= 1 s [V]"] == "12.0"
    assert cells["RMS voltage, t >= 1 s [V]"] == "8.49"
    assert cells["RMS internal-force error [N]"] == "0.200"
    assert cells["observer velocity error RMS, first s [m/s]"] == "n/a"
    assert cells["final weight norm"] == "2.50"
    assert cells["wall time [s]"] == "1.50"
    observer = dict(zip(header, _table_row(report, "observer"), strict=True))
    assert observer["RMS xy error, last half [mm]"] == "2.50"
    assert observer["observer velocity error RMS, first s [m/s]"] == "0.500"
    assert observer["observer velocity error RMS, last half [m/s]"] == "0.00250"

    paper = report.split("## The paper's pair (full vs observer)")[1].split("\n## ")[0]
    assert "`observer` / `full` = **0.500**" in paper
    like = report.split("## Like for like (full-filtered vs observer)")[1].split("\n## ")[0]
    assert "`observer` / `full-filtered` = **0.625**" in like

    for figure in figures:
        link = f"](figures/{figure.name})"
        assert link in report
        assert (tmp_path / "figures" / figure.name).is_file()
    assert "![Fig. 1: object trajectory tracking in the XY plane](figures/fig1_xy_path.png)" in (
        report
    )
    assert report.rstrip().endswith("- a note")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figures", "report.md"]


def test_report_with_a_diverged_observer(tmp_path: Path) -> None:
    study = {
        "full": make_result("full", dt=0.05),
        "observer": make_result("observer", observer=True, n_samples=3, failure_time=0.025),
    }
    path = write_report(study, None, tmp_path, None, [tmp_path / "figures" / "missing.png"])
    report = path.read_text()
    assert "- **observer**: diverged at t = 0.0250 s: currents left the bound 100 A" in report
    assert "- **full**: completed" in report
    header = _table_row(report, "controller")
    observer = dict(zip(header, _table_row(report, "observer"), strict=True))
    assert observer["status"] == "diverged at 0.0250 s"
    assert observer["RMS error, last half, x / y / phi [mm / mm / mrad]"] == "n/a"
    assert observer["max error, whole run, x / y / phi [mm / mm / mrad]"] == "50.0 / 0 / 2.00"
    paper = report.split("## The paper's pair (full vs observer)")[1].split("\n## ")[0]
    assert "No ratio: `observer` diverged" in paper
    like = report.split("## Like for like (full-filtered vs observer)")[1].split("\n## ")[0]
    assert "no `full-filtered` run" in like
    assert "No scenario text was given." in report
    assert "](figures/missing.png)" not in report
    assert "Missing figure files: `figures/missing.png`" in report
