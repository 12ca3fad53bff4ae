"""The ``qbss-pin`` study commands: list, show, run, plot, and their error handling.

One short study (``run paper --controller both``, 1.2 s) is run once per module and its
output folder is copied where a test changes it; a run shorter than 1 s (no sample in the
"after 1 s" voltage window) is checked on its own.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from qbss_pin.cli.commands import main
from qbss_pin.simulation.result import SimulationResult
from qbss_pin.studies.scenario import shipped_scenarios_directory

SHIPPED = ("paper", "paper-exact", "paper-printed-path", "paper-sampled-1khz")
TRAJECTORIES = ("lemniscate", "paper-printed", "constant")
REQUIRED_METRICS = (
    "rms_position_error_last_half_m",
    "max_position_error_m",
    "rms_orientation_error_last_half_rad",
    "peak_voltage_after_1s_V",
    "rms_voltage_V",
    "rms_internal_force_error_N",
    "observer_velocity_error_rms_first_s",
    "observer_velocity_error_rms_last_half",
    "final_weight_norm",
    "wall_time_s",
    "simulated_time_s",
    "diverged",
    "diverged_at_s",
)
NUMERIC_METRICS = (
    "rms_position_error_last_half_m",
    "max_position_error_m",
    "rms_orientation_error_last_half_rad",
    "peak_voltage_after_1s_V",
    "rms_voltage_V",
    "rms_internal_force_error_N",
    "final_weight_norm",
)
PAPER_FIGURES = [f"fig{k}_" for k in range(1, 8)]
HORIZON = 1.2
SUBCOMMANDS = ("run", "list", "show", "plot", "demo", "cell", "basis")


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory) -> Path:
    """``qbss-pin run paper --controller both --set simulation.horizon=1.2`` (run once)."""
    out = tmp_path_factory.mktemp("cli") / "study"
    status = main(
        ["run", "paper", "--controller", "both", "--out", str(out),
         "--set", f"simulation.horizon={HORIZON}", "--no-progress"]
    )  # fmt: skip
    assert status == 0
    return out


# ---------------------------------------------------------------------- list / show
def test_list_shows_scenarios_and_trajectories(capsys) -> None:
    status, out, err = run_cli(capsys, "list")
    assert status == 0, err
    for name in (*SHIPPED, *TRAJECTORIES):
        assert f"  {name} " in out, name
    for name in ("full", "observer", "full-filtered", "both", "all"):
        assert f"  {name} " in out


@pytest.mark.parametrize("name", SHIPPED)
def test_show_prints_the_file(capsys, name: str) -> None:
    status, out, _ = run_cli(capsys, "show", name)
    assert status == 0
    assert out == (shipped_scenarios_directory() / f"{name}.toml").read_text()


def test_show_unknown_scenario(capsys) -> None:
    status, _, err = run_cli(capsys, "show", "nope")
    assert status == 2
    assert "nope" in err and "paper" in err and "Traceback" not in err


# ---------------------------------------------------------------------- run
def test_run_writes_results_metrics_figures_report(study_dir: Path) -> None:
    for name in ("full", "observer"):
        npz = study_dir / name / "result.npz"
        assert npz.is_file() and npz.with_suffix(".json").is_file()
        result = SimulationResult.load(npz)
        assert result.completed
        assert result.metadata["controller"] == name
        assert result.t[-1] == pytest.approx(HORIZON)
    assert not (study_dir / "full-filtered").exists()
    assert (study_dir / "scenario.toml").is_file()
    assert f"horizon = {HORIZON}" in (study_dir / "scenario.toml").read_text()

    metrics = json.loads((study_dir / "metrics.json").read_text())
    assert set(metrics) == {"full", "observer"}
    for name, m in metrics.items():
        missing = [k for k in REQUIRED_METRICS if k not in m]
        assert not missing, (name, missing)
        assert m["diverged"] is False and m["diverged_at_s"] is None
        assert m["simulated_time_s"] == pytest.approx(HORIZON)
        assert m["wall_time_s"] > 0
        for key in NUMERIC_METRICS:
            assert isinstance(m[key], float) and m[key] >= 0, (name, key, m[key])
    assert metrics["full"]["observer_velocity_error_rms_first_s"] is None
    assert metrics["full"]["observer_velocity_error_rms_last_half"] is None
    assert metrics["observer"]["observer_velocity_error_rms_first_s"] > 0
    assert metrics["observer"]["observer_velocity_error_rms_last_half"] > 0

    pngs = sorted(p.name for p in (study_dir / "figures").glob("*.png"))
    for prefix in PAPER_FIGURES:  # full + observer: every paper figure applies
        assert any(p.startswith(prefix) for p in pngs), (prefix, pngs)
    for png in (study_dir / "figures").glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    report = (study_dir / "report.md").read_text()
    assert "full" in report and "observer" in report
    for png in pngs:
        assert f"figures/{png}" in report
    # nothing left behind by the staging
    assert sorted(p.name for p in study_dir.parent.iterdir()) == ["study"]


def test_run_shorter_than_one_second(tmp_path: Path, capsys) -> None:
    """``run paper --controller both --set simulation.horizon=0.5``: no sample in the
    "after 1 s" voltage window, so that metric is None; the run must still succeed."""
    out = tmp_path / "half"
    try:
        status, _, err = run_cli(
            capsys, "run", "paper", "--controller", "both", "--out", str(out),
            "--set", "simulation.horizon=0.5", "--no-progress",
        )  # fmt: skip
    except Exception as exc:  # the point is that nothing escapes main
        pytest.fail(
            f"qbss-pin run with a 0.5 s horizon crashed with {exc!r} (a traceback, exit 1) "
            "instead of exiting 0: the progress line of run_study formats "
            "peak_voltage_after_1s_V, which is None for a run shorter than 1 s"
        )
    assert status == 0, err
    metrics = json.loads((out / "metrics.json").read_text())
    for name in ("full", "observer"):
        assert (out / name / "result.npz").is_file()
        assert metrics[name]["peak_voltage_after_1s_V"] is None
        assert metrics[name]["rms_voltage_V"] is None
        assert metrics[name]["simulated_time_s"] == pytest.approx(0.5)
    assert (out / "report.md").is_file()


def test_run_refuses_an_existing_folder_without_force(study_dir: Path, tmp_path: Path, capsys):
    out = tmp_path / "study"
    shutil.copytree(study_dir, out)
    before = snapshot(out)
    status, _, err = run_cli(
        capsys, "run", "paper", "--controller", "full", "--out", str(out),
        "--set", "simulation.horizon=0.1", "--no-progress",
    )  # fmt: skip
    assert status == 2
    assert "exists" in err and str(out) in err and "--force" in err
    assert "Traceback" not in err
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study"]


def test_run_with_force_replaces_the_folder(study_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "study"
    shutil.copytree(study_dir, out)
    status, _, err = run_cli(
        capsys, "run", "paper", "--controller", "full", "--out", str(out),
        "--set", "simulation.horizon=1.1", "--force", "--no-progress",
    )  # fmt: skip
    assert status == 0, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"full"}
    assert metrics["full"]["simulated_time_s"] == pytest.approx(1.1)
    assert not (out / "observer").exists()  # replaced, not merged
    assert SimulationResult.load(out / "full" / "result.npz").t[-1] == pytest.approx(1.1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study"]


@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["no-such-scenario"], ("no-such-scenario", "paper")),
        (["paper", "--set", "bad.key=1"], ("bad.key", "unknown key")),
        (["paper", "--set", "gains.k_v=-1"], ("gains.k_v", "-1")),
        (["paper", "--set", "gains.k_v"], ("KEY=VALUE",)),
        (["paper", "--set", "approximator.q=1.5"], ("approximator.q",)),
        (["paper", "--set", "simulation.mode=sampled"], ("simulation.rate",)),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path: Path, capsys, argv, fragments) -> None:
    out = tmp_path / "out"
    status, stdout, err = run_cli(capsys, "run", *argv, "--out", str(out), "--no-progress")
    assert status == 2
    assert err.startswith("qbss-pin: error: ")
    for fragment in fragments:
        assert fragment in err, (fragment, err)
    assert "Traceback" not in err + stdout
    assert list(tmp_path.iterdir()) == []


def test_bad_controller_choice_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["run", "paper", "--controller", "best"])
    assert info.value.code == 2
    assert "best" in capsys.readouterr().err


# ---------------------------------------------------------------------- plot
def test_plot_regenerates_the_figures(study_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "study"
    shutil.copytree(study_dir, out)
    figure = out / "figures" / "fig1_xy_path.png"
    assert figure.is_file()
    figure.unlink()
    status, stdout, err = run_cli(capsys, "plot", str(out))
    assert status == 0, err
    assert figure.is_file() and figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(figure) in stdout
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        p.name for p in (study_dir / "figures").iterdir()
    )


def test_plot_one_result_into_another_folder(study_dir: Path, tmp_path: Path, capsys) -> None:
    status, _, err = run_cli(
        capsys, "plot", str(study_dir / "observer" / "result.npz"), "--out", str(tmp_path),
        "--format", "svg",
    )  # fmt: skip
    assert status == 0, err
    assert (tmp_path / "fig6_velocity_estimation_error.svg").is_file()


def test_plot_of_a_folder_without_results(tmp_path: Path, capsys) -> None:
    status, _, err = run_cli(capsys, "plot", str(tmp_path))
    assert status == 2
    assert "result.npz" in err and "Traceback" not in err


# ---------------------------------------------------------------------- help
@pytest.mark.parametrize("command", [None, *SUBCOMMANDS])
def test_help_works(command: str | None, capsys) -> None:
    argv = ["--help"] if command is None else [command, "--help"]
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "usage: qbss-pin" in out


def test_run_writes_the_meshcat_playback_and_html_rebuilds_it(tmp_path: Path) -> None:
    out = tmp_path / "study"
    assert main(["run", "paper", "--controller", "observer", "--out", str(out),
                 "--set", "simulation.horizon=1.1"]) == 0  # fmt: skip
    page = (out / "run.html").read_text()
    assert "MeshCat" in page and "observer" in page
    (out / "run.html").unlink()
    assert main(["html", str(out), "-o", str(tmp_path / "again.html"), "--fps", "10"]) == 0
    assert "observer" in (tmp_path / "again.html").read_text()
    assert main(["html", str(tmp_path / "nowhere")]) == 2
