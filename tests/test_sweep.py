"""Running sweeps: identical tables on every backend, resume, failures recorded, summary."""

from __future__ import annotations

import csv
import json
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from qbss_pin.cli.commands import main
from qbss_pin.sweeps import runner as sweep_module
from qbss_pin.sweeps.runner import run_sweep, table_columns
from qbss_pin.sweeps.spec import SweepError, sweep_from_text
from qbss_pin.sweeps.summary import load_table, success_table, write_summary
from qbss_pin.sweeps.table import read_rows

SPEC = """
name = "tiny"
scenario = "paper"
controllers = ["full", "observer"]
seed = 3
samples = 2
metrics = ["rms_position_error_last_half_m", "max_position_error_m"]
tracking_bound = 0.05

[set]
"simulation.horizon" = 0.3

[grid]
"cell.link_length_scale" = [1.0, 0.5]    # 0.5: the path leaves the workspace (a failing run)

[random]
"cell.object_mass" = { uniform = [0.8, 1.2] }
"cell.motor_resistance_spread" = { uniform = [0.0, 0.2] }
"plant.disturbance_scale" = { uniform = [0.5, 1.5] }
"""


@pytest.fixture(scope="module")
def spec():
    return sweep_from_text(SPEC, "tiny.toml")


@pytest.fixture(scope="module")
def reference(spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "serial"
    outcome = run_sweep(spec, out, workers=1, progress=False)
    return out, outcome


def _text(out: Path) -> str:
    return (out / "results.csv").read_text()


def test_serial_sweep_records_every_run_and_the_failures(spec, reference):
    out, outcome = reference
    assert outcome.executed == spec.n_runs == 8 and outcome.skipped == 0
    rows = read_rows(out / "results.csv", table_columns(spec))
    assert [int(r["run_id"]) for r in rows] == list(range(8))
    good = [r for r in rows if r["cell.link_length_scale"] == "1.0"]
    bad = [r for r in rows if r["cell.link_length_scale"] == "0.5"]
    assert all(r["status"] == "completed" and r["stable"] == "true" for r in good)
    assert all(float(r["rms_position_error_last_half_m"]) < 0.1 for r in good)
    assert len(bad) == 4
    for r in bad:  # the deliberately failing runs: recorded with their error, sweep went on
        assert r["status"] == "failed" and r["stable"] == "false" and r["success"] == "false"
        assert r["error_kind"] == "WorkspaceError"
        assert "leaves the workspace" in r["error_message"]
        assert r["rms_position_error_last_half_m"] == ""
    assert outcome.counts == {"completed": 4, "diverged": 0, "failed": 4}
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["state"] == "complete" and manifest["fingerprint"] == spec.fingerprint()
    assert (out / "spec.toml").read_text() == SPEC
    timing = read_rows(out / "timing.csv")
    assert sorted(int(t["run_id"]) for t in timing) == list(range(8))


def test_the_controller_keeps_the_nominal_cell(spec, reference):
    """Samples differ only by plant perturbations, so their errors must differ."""
    rows = read_rows(reference[0] / "results.csv")
    good = [r for r in rows if r["status"] == "completed" and r["controller"] == "observer"]
    assert len({r["rms_position_error_last_half_m"] for r in good}) == len(good) == 2


def test_local_processes_and_dask_localcluster_give_identical_tables(spec, reference, tmp_path):
    pytest.importorskip("distributed")
    processes = run_sweep(spec, tmp_path / "processes", workers=2, progress=False)
    dask = run_sweep(spec, tmp_path / "dask", workers=2, scheduler="local", progress=False)
    assert processes.executed == dask.executed == spec.n_runs
    assert _text(tmp_path / "processes") == _text(reference[0])
    assert _text(tmp_path / "dask") == _text(reference[0])
    workers = {t["worker"] for t in read_rows(tmp_path / "dask" / "timing.csv")}
    assert len(workers) == 2  # both LocalCluster workers took runs
    # two local workers: this process and one spawned process both took runs
    local = {t["worker"] for t in read_rows(tmp_path / "processes" / "timing.csv")}
    assert len(local) == 2 and f"{platform.node()}:{os.getpid()}" in local


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_forked_and_spawned_local_workers_give_the_serial_table(
    spec, reference, tmp_path, monkeypatch, method
):
    if method not in __import__("multiprocessing").get_all_start_methods():
        pytest.skip(f"no {method} start method here")
    monkeypatch.setattr(sweep_module, "_start_method", lambda: method)
    out = tmp_path / method
    outcome = run_sweep(spec, out, workers=2, progress=False)
    assert outcome.executed == spec.n_runs
    assert _text(out) == _text(reference[0])
    workers = {t["worker"] for t in read_rows(out / "timing.csv")}
    assert len(workers) == 2  # the child took runs too


def test_local_workers_fork_only_from_a_single_threaded_process():
    import threading

    expected = "fork" if sys.platform.startswith("linux") else "spawn"
    assert threading.active_count() > 1 or sweep_module._start_method() == expected
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)  # as a Jupyter kernel's would
    other.start()
    try:
        assert sweep_module._start_method() == "spawn"
    finally:
        stop.set()
        other.join()


@pytest.mark.parametrize(
    ("factory", "threads"), [("tqdm.tqdm", 2), ("qbss_pin.utils.progress_bar.progress_bar", 1)]
)
def test_the_package_progress_bars_start_no_thread(factory, threads):
    """tqdm's monitor thread would make the next sweep spawn its workers instead of forking."""
    module, name = factory.rsplit(".", 1)
    code = (
        f"import io, threading\nfrom {module} import {name} as bar\n"
        "for disable in (True, False):\n"
        "    bar(total=2, disable=disable, file=io.StringIO()).close()\n"
        "print(threading.active_count())\n"
    )
    printed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True).stdout  # fmt: skip
    assert int(printed) == threads


def test_resume_after_a_crash_redoes_nothing(spec, reference, tmp_path):
    out = tmp_path / "resumed"
    first = run_sweep(spec, out, max_runs=3, progress=False)
    assert first.executed == 3
    assert json.loads((out / "sweep.json").read_text())["state"] == "partial"
    assert not (out / "summary").exists()
    # a crash in the middle of writing the fourth row leaves half a line
    with (out / "results.csv").open("a") as f:
        f.write("3,observer,0,1,123,1.0,0.9")
    second = run_sweep(spec, out, progress=False)
    assert second.skipped == 3 and second.executed == spec.n_runs - 3
    assert _text(out) == _text(reference[0])
    third = run_sweep(spec, out, progress=False)  # nothing left to do
    assert third.executed == 0 and third.skipped == spec.n_runs


def test_retry_failed_reruns_only_the_failed_runs(spec, reference, tmp_path):
    out = tmp_path / "retry"
    run_sweep(spec, out, progress=False)
    again = run_sweep(spec, out, retry_failed=True, progress=False)
    assert again.executed == 4 and again.skipped == 4
    assert _text(out) == _text(reference[0])


def test_another_spec_in_the_same_folder_is_refused(spec, reference, tmp_path):
    out = tmp_path / "clash"
    run_sweep(spec, out, max_runs=1, progress=False, summary=False)
    other = sweep_from_text(SPEC.replace("seed = 3", "seed = 4"))
    with pytest.raises(SweepError, match="holds the table of another sweep"):
        run_sweep(other, out, progress=False)
    assert len(read_rows(out / "results.csv")) == 1  # nothing lost
    fresh = run_sweep(other, out, force=True, max_runs=2, progress=False)
    assert fresh.skipped == 0 and fresh.executed == 2


def test_bad_options(spec, tmp_path):
    with pytest.raises(SweepError, match="workers = 0 must be an integer >= 1"):
        run_sweep(spec, tmp_path / "x", workers=0)
    (tmp_path / "y").mkdir()
    (tmp_path / "y" / "results.csv").write_text("a,b\n")
    with pytest.raises(SweepError, match=r"no readable sweep\.json"):
        run_sweep(spec, tmp_path / "y")


def test_a_diverging_run_is_recorded_as_diverged(tmp_path):
    text = """
name = "div"
controllers = ["observer"]
[set]
"simulation.horizon" = 0.3
[grid]
"gains.k_v" = [15.0, 1e4]
"adaptation.learning_rate.observer" = [1e-7]
"""
    spec = sweep_from_text(text)
    outcome = run_sweep(spec, tmp_path / "div", progress=False)
    rows = read_rows(tmp_path / "div" / "results.csv")
    assert rows[1]["status"] == "diverged" and rows[1]["stable"] == "false"
    assert rows[1]["error_kind"] == "divergence" and "currents" in rows[1]["error_message"]
    assert outcome.counts["diverged"] >= 1


def test_success_table_counts_match_the_rows(spec, reference):
    manifest, rows = load_table(reference[0])
    table = success_table(manifest, rows)
    overall = {r["controller"]: r for r in table if r["parameter"] == "all"}
    for c in spec.controllers:
        mine = [r for r in rows if r["controller"] == c]
        assert overall[c]["runs"] == len(mine) == 4
        successes = sum(r["success"] == "true" for r in mine)
        assert overall[c]["successes"] == successes
        assert overall[c]["success_rate"] == successes / 4
        levels = [r for r in table if r["controller"] == c and r["parameter"] == spec.parameters[0]]
        assert {r["level"]: r["success_rate"] for r in levels} == {"0.5": 0.0, "1.0": successes / 2}
        assert overall[c]["stable"] == 2
        for name in spec.parameters:  # every parameter's levels partition the runs
            assert sum(r["runs"] for r in table
                       if r["controller"] == c and r["parameter"] == name) == 4  # fmt: skip


def test_summary_files(reference, tmp_path):
    out = reference[0]
    files = {p.name for p in write_summary(out)}
    assert {"success.csv", "success.md", "distributions.png"} <= files
    assert "metric_vs_cell.object_mass.png" in files
    for name in files:
        assert (out / "summary" / name).stat().st_size > 0
    with (out / "summary" / "success.csv").open() as f:
        assert next(csv.reader(f))[:4] == ["controller", "parameter", "level", "runs"]
    assert (
        "| observer | all | all | 4 | 2 | 2 | 50 % |"
        in (out / "summary" / "success.md").read_text()
    )
    with pytest.raises(SweepError, match="is not a sweep folder"):
        write_summary(tmp_path)


def test_cli_sweep_and_summary(tmp_path, capsys):
    path = tmp_path / "tiny.toml"
    path.write_text(SPEC.replace("samples = 2", "samples = 1"))
    out = tmp_path / "cli"
    assert main(["sweep", str(path), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "4 runs executed, 0 already recorded" in printed and "2 failed" in printed
    assert main(["sweep-summary", str(out)]) == 0
    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["sweep", str(path), "--workers", "0", "--out", str(out)]) == 2
    assert main(["sweep", "robustness", "--show"]) == 0
    assert "cell.object_mass" in capsys.readouterr().out


GATE_SCRIPT = Path(__file__).with_name("sweep_gate.py")


def _wait_until_held(process: subprocess.Popen, gate: Path, workers: int) -> list[Path]:
    """The gate's ``held-*`` files, once every worker of the sweep waits at the gate.

    The sweep cannot finish while held, so the wait ends when every worker is held, or when
    the process has ended (a failure: its output is shown). The deadline only keeps a broken
    sweep from hanging the suite; no working sweep comes near it.
    """
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        held = sorted(gate.glob("held-*"))
        if len(held) >= workers:
            return held
        if process.poll() is not None:
            _, err = process.communicate()
            pytest.fail(f"the sweep ended before it was held (exit {process.returncode}):\n{err}")
        time.sleep(0.05)
    pytest.fail(f"after 600 s, {len(held)} of {workers} workers are held")


@pytest.mark.parametrize(
    ("workers", "signum"),
    [(1, signal.SIGINT), (2, signal.SIGINT), (2, signal.SIGTERM)],
    ids=["ctrl-c", "ctrl-c-2-workers", "sigterm-2-workers"],
)
def test_ctrl_c_keeps_finished_rows_and_the_same_command_resumes(
    spec, reference, tmp_path, workers, signum
):
    """Ctrl-C as a terminal sends it (SIGINT to the sweep and its worker processes), or a
    batch system's SIGTERM to the whole job, while runs are in progress.

    The signal arrives at a known point, whatever the machine's speed: the sweep runs under
    the gate of ``sweep_gate.py``, so the sweep process records two runs and then every
    worker waits inside a run that has not finished (``workers=2``: the child from its
    first run on) until the test has signalled.
    """
    path = tmp_path / "tiny.toml"
    path.write_text(SPEC)
    out = tmp_path / "interrupted"
    gate = tmp_path / "gate"
    gate.mkdir()
    args = ["sweep", str(path), "--out", str(out), "--no-progress", "--workers", str(workers)]
    process = subprocess.Popen(
        [sys.executable, str(GATE_SCRIPT), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "SWEEP_GATE": str(gate), "SWEEP_GATE_FREE_RUNS": "2"},
        start_new_session=True,  # its own process group, as a terminal's foreground job
        # a shell running this suite in the background ignores SIGINT, and children inherit it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    table = out / "results.csv"
    try:
        held = _wait_until_held(process, gate, workers)
        held_runs = {int(p.name.rsplit("-", 1)[1]) for p in held}
        before = read_rows(table)  # frozen: the two free runs, nothing else can finish
        assert len(before) == 2 and len(held) == workers, (before, held)
        os.killpg(process.pid, signum)  # the sweep and its workers, as Ctrl-C or a batch system
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:  # a failure above: never leave the sweep behind
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
    assert process.returncode == 130, err  # docs/sweeps.md: 130 for Ctrl-C and for SIGTERM
    assert f"interrupted: 2 of {spec.n_runs} runs are recorded in {table}" in err, err
    assert "run the same command again to resume" in err
    kept = read_rows(table)
    assert kept == before  # the rows finished before the signal, untouched
    assert held_runs.isdisjoint(int(r["run_id"]) for r in kept)  # the interrupted runs: not done
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["state"] == "interrupted" and manifest["recorded"] == 2
    rerun = subprocess.run([sys.executable, "-m", "qbss_pin.cli", *args], capture_output=True,
                           text=True, timeout=600)  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr
    assert f"{spec.n_runs - 2} runs executed, 2 already recorded" in rerun.stdout
    assert _text(out) == _text(reference[0])
    # nothing finished was run again: the kept runs' timings are the interrupted process's
    timing = {t["run_id"]: t["worker"] for t in read_rows(out / "timing.csv")}
    assert len(timing) == spec.n_runs
    for r in kept:
        assert timing[r["run_id"]].endswith(f":{process.pid}")


def test_scheduler_without_dask_says_how_to_install(spec, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(SweepError, match=r'pip install "qbss_pin\[dask\]"'):
        run_sweep(spec, tmp_path / "no-dask", scheduler="local")
    assert not (tmp_path / "no-dask").exists()  # refused before anything is written


def test_two_sweeps_never_write_one_folder(spec, tmp_path):
    import fcntl

    out = tmp_path / "locked"
    out.mkdir()
    with (out / ".lock").open("a") as held:  # as a second sweep in progress would
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(SweepError, match="another qbss-pin sweep is writing to"):
            run_sweep(spec, out, progress=False)
        fcntl.flock(held.fileno(), fcntl.LOCK_UN)
    assert not (out / "results.csv").exists()
    assert run_sweep(spec, out, max_runs=1, progress=False).executed == 1  # free again
