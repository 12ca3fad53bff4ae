"""Choosing a study's outputs, and drawing them in parallel: the same files, the same data.

``run_study(outputs=...)`` / ``qbss-pin run --outputs`` leave outputs out; the figures and the
HTML file are drawn by forked children when that is safe. Checked: only the chosen files
are written; bad names are refused by name; figures and HTML drawn in children are the
files drawn here, byte for byte; and a figure plots the recorded samples themselves.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from html_content import html_commands

import qbss_pin as qp
from qbss_pin.cli import main
from qbss_pin.studies import figures as figures_module
from qbss_pin.studies.metrics import tracking_error
from qbss_pin.studies.outputs import STUDY_OUTPUTS, check_outputs


@pytest.fixture(scope="module")
def runs():
    scenario = qp.load_scenario("paper")
    return {
        name: qp.simulate_scenario(scenario, name, horizon=0.6) for name in ("full", "observer")
    }


def _contents(folder: Path) -> dict[str, object]:
    """Each file's digest; for run.html, its decoded commands (meshcat's UUIDs masked)."""
    return {
        str(p.relative_to(folder)): (
            html_commands(p.read_text()) if p.suffix == ".html" else
            hashlib.sha256(p.read_bytes()).hexdigest()
        )
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }  # fmt: skip


def test_only_the_chosen_outputs_are_written(tmp_path):
    qp.run_study("paper", ["full"], tmp_path / "a", horizon=0.3, log=lambda _: None,
                 outputs="results,metrics")  # fmt: skip
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["full", "metrics.json", "scenario.toml"]
    outcome = qp.run_study("paper", ["full"], tmp_path / "b", horizon=0.3,
                           log=lambda _: None, outputs="none")  # fmt: skip
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["scenario.toml"]
    assert outcome.results["full"].completed  # the runs are returned all the same


def test_the_returned_results_are_the_saved_ones_read_on_first_use(tmp_path, monkeypatch):
    from qbss_pin.simulation.result import SimulationResult
    from qbss_pin.studies.study import SavedResults

    reads = []
    load = SimulationResult.load.__func__

    def counted(cls, path):
        reads.append(path)
        return load(cls, path)

    monkeypatch.setattr(SimulationResult, "load", classmethod(counted))
    outcome = qp.run_study("paper", ["full", "observer"], tmp_path / "s", horizon=0.2,
                           log=lambda _: None, outputs="results")  # fmt: skip
    assert isinstance(outcome.results, SavedResults) and reads == []  # nothing read yet
    assert "full" in outcome.results and "pid" not in outcome.results and reads == []
    assert list(outcome.results) == ["full", "observer"] and len(outcome.results) == 2
    observer = outcome.results["observer"]
    assert reads == [tmp_path / "s" / "observer" / "result.npz"]
    assert outcome.results["observer"] is observer and len(reads) == 1  # read once
    saved = qp.load_result(tmp_path / "s" / "observer" / "result.npz")
    assert np.array_equal(observer.t, saved.t) and np.array_equal(observer.x_o, saved.x_o)
    assert observer.metadata == saved.metadata
    with pytest.raises(KeyError, match="pid"):
        outcome.results["pid"]


def test_unknown_outputs_are_refused_with_the_valid_ones(tmp_path, capsys):
    with pytest.raises(qp.ScenarioError, match=r"unknown study output.*'plots'.*figures"):
        check_outputs("results,plots")
    assert check_outputs("all") == STUDY_OUTPUTS
    assert check_outputs(["report", "results"]) == ("results", "report")
    status = main(["run", "paper", "--controller", "full", "--out", str(tmp_path / "c"),
                   "--outputs", "results,plots", "--no-progress"])  # fmt: skip
    assert status == 2 and "valid: results, metrics, figures, report, html" in (
        capsys.readouterr().err
    )


def test_the_cli_leaves_out_figures_and_html(tmp_path, capsys):
    out = tmp_path / "d"
    status = main(["run", "paper", "--controller", "full", "--out", str(out), "--no-progress",
                   "--set", "simulation.horizon=0.3", "--no-figures", "--no-html"])  # fmt: skip
    assert status == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "full",
        "metrics.json",
        "report.md",
        "scenario.toml",
    ]
    assert "wrote" in capsys.readouterr().out
    # the rest later, from the saved results
    assert main(["plot", str(out)]) == 0 and (out / "figures" / "fig1_xy_path.png").is_file()
    assert main(["html", str(out)]) == 0 and (out / "run.html").is_file()


_DRAW_BOTH_WAYS = """
import sys
from pathlib import Path

import qbss_pin as qp
from qbss_pin.studies.outputs import draw_figures_and_html
from qbss_pin.utils import forking

out = Path(sys.argv[1])
scenario = qp.load_scenario("paper")
runs = {n: qp.simulate_scenario(scenario, n, horizon=0.6) for n in ("full", "observer")}
assert forking.fork_is_safe()  # a fresh, single-threaded process: the children draw
parallel = draw_figures_and_html(runs, out / "parallel", figures=True, html=True)
forking.fork_is_safe = lambda: False  # the same, drawn here
serial = draw_figures_and_html(runs, out / "serial", figures=True, html=True)
assert [p.relative_to(out / "parallel") for p in parallel] == [
    p.relative_to(out / "serial") for p in serial
]
print(len(serial))
"""


def test_drawing_in_children_writes_the_files_drawn_here(tmp_path):
    # in a fresh process: this test process may run threads (then nothing is forked)
    done = subprocess.run([sys.executable, "-c", _DRAW_BOTH_WAYS, str(tmp_path)],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert int(done.stdout.split()[-1]) == 9  # every figure
    parallel, serial = _contents(tmp_path / "parallel"), _contents(tmp_path / "serial")
    assert parallel == serial and len(serial) == 10  # nine figures and run.html


def test_a_figure_plots_the_recorded_samples(runs):
    fig = figures_module._fig_xy_path(runs, list(runs))
    lines = {line.get_label(): line.get_xydata() for line in fig.axes[0].get_lines()}
    for name, result in runs.items():
        drawn = next(xy for label, xy in lines.items() if label.startswith(name))
        np.testing.assert_array_equal(drawn, result.x_o[:, :2])  # every sample, none thinned


def _run_lines(ax, name):
    """The y data of run ``name``'s curve in ``ax`` (its label starts with the name)."""
    return next(line.get_ydata() for line in ax.get_lines() if line.get_label().startswith(name))


def test_every_time_figure_plots_each_recorded_series(runs):
    names = list(runs)
    voltages = figures_module._fig_arm_voltages(runs, names, arm=2)
    forces = figures_module._fig_internal_force(runs, names, arm=1)
    errors = figures_module._fig_tracking_error(runs, names)
    for name, result in runs.items():
        e = tracking_error(result)  # [m, m, rad], drawn in mm and mrad
        for j in range(3):
            np.testing.assert_array_equal(
                _run_lines(voltages.axes[j], name), result.voltages[:, 3 + j]
            )
            np.testing.assert_array_equal(_run_lines(forces.axes[j], name), result.F_I[:, j])
        for k in range(3):
            np.testing.assert_array_equal(_run_lines(errors.axes[k + 1], name), e[:, k] * 1e3)


def test_the_fixed_margins_hold_every_label(runs, tmp_path):
    # a diverged run gives the longest legend entries; every visible text must be drawn
    # inside the figure (fixed margins replaced the tight layout, which guaranteed it)
    import dataclasses

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    failure = {"kind": "diverged", "message": "test", "time_s": 0.4, "quantity": "state"}
    metadata = {**runs["observer"].metadata, "status": "failed", "failure": failure}
    failed = dataclasses.replace(runs["observer"], metadata=metadata)
    study = {"full": runs["full"], "observer": failed}
    drawers = {
        "fig1": lambda: figures_module._fig_xy_path(study, list(study)),
        "fig2": lambda: figures_module._fig_arm_voltages(study, list(study), arm=1),
        "fig5": lambda: figures_module._fig_internal_force(study, list(study), arm=2),
        "fig6": lambda: figures_module._fig_velocity_estimation_error(study, list(study)),
        "fig7": lambda: figures_module._fig_uncertainty_estimate(study, list(study)),
        "tracking": lambda: figures_module._fig_tracking_error(study, list(study)),
        "weights": lambda: figures_module._fig_weights(study, list(study)),
    }
    for label, draw in drawers.items():
        fig = draw()
        canvas = FigureCanvasAgg(fig)
        fig.set_dpi(120)
        canvas.draw()
        renderer = canvas.get_renderer()
        width, height = canvas.get_width_height()
        for ax in fig.axes:  # what is drawn of each axes: labels, drawn ticks, title, legend
            box = ax.get_tightbbox(renderer)
            inside = box.x0 >= 0 and box.y0 >= 0 and box.x1 <= width and box.y1 <= height
            assert inside, (
                f"{label}: axes {ax.get_ylabel()!r} drawn at {box}, figure {width}x{height}"
            )
        boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]
        for upper, lower in itertools.pairwise(boxes):  # rows one above the other
            if abs(upper.x0 - lower.x0) < 50:
                assert upper.y0 >= lower.y1 - 1, f"{label}: rows overlap"


_STUDY_BOTH_WAYS = """
import sys
from pathlib import Path

import qbss_pin as qp
from qbss_pin.studies import outputs, study
from qbss_pin.utils import forking

out = Path(sys.argv[1])
lines = []
assert forking.fork_is_safe()  # a fresh process: runs side by side, drawing helper
qp.run_study("paper", ["full", "observer", "full-filtered"], out / "parallel", horizon=0.4,
             log=lines.append)
never = lambda: False  # noqa: E731 - the same study, every step here, one after the other
forking.fork_is_safe = study.fork_is_safe = outputs.fork_is_safe = never
qp.run_study("paper", ["full", "observer", "full-filtered"], out / "serial", horizon=0.4,
             log=lines.append)
print("\\n".join(lines))
"""


def _without_wall_times(folder: Path) -> dict[str, object]:
    """``_contents`` with each run's arrays, and without what depends on the clock."""
    contents = _contents(folder)
    for name in ("metrics.json", "report.md"):
        contents.pop(name)
    for npz in sorted(folder.glob("*/result.npz")):
        contents.pop(str(npz.relative_to(folder)))
        contents.pop(str(npz.with_suffix(".json").relative_to(folder)))
        result = qp.load_result(npz)
        contents[npz.parent.name] = (
            result.t,
            result.x_o,
            result.q,
            result.controller_states,
            result.voltages,
            result.F_I,
            *result.signals.values(),
        )
    return contents


def test_a_study_run_side_by_side_writes_what_it_writes_one_run_at_a_time(tmp_path):
    done = subprocess.run([sys.executable, "-c", _STUDY_BOTH_WAYS, str(tmp_path)],
                          capture_output=True, text=True, timeout=900)  # fmt: skip
    assert done.returncode == 0, done.stderr
    log = done.stdout.splitlines()
    assert log[0] == "running full, observer, full-filtered (0.4 s, continuous), 2 at a time ..."
    assert sorted(line.split()[0] for line in log[1:4]) == ["full", "full-filtered", "observer"]
    assert log[4] == "running full (0.4 s, continuous) ..."  # then one at a time
    parallel = _without_wall_times(tmp_path / "parallel")
    serial = _without_wall_times(tmp_path / "serial")
    assert parallel.keys() == serial.keys()
    assert len(parallel) == 14  # 9 figures, run.html, scenario.toml, 3 runs
    for key, value in serial.items():
        if isinstance(value, tuple):  # the same computation wherever it ran: bit for bit
            for a, b in zip(parallel[key], value, strict=True):
                np.testing.assert_array_equal(a, b)
        else:
            assert parallel[key] == value, key
    metrics = [
        json.loads((tmp_path / way / "metrics.json").read_text()) for way in ("parallel", "serial")
    ]
    for m in metrics:
        for run in m.values():
            run.pop("wall_time_s")
    assert metrics[0] == metrics[1]


@pytest.mark.parametrize("stem", list(figures_module.PLANAR_FIGURES))
def test_a_prepared_figure_draws_the_bytes_of_a_new_one(runs, tmp_path, stem):
    figures_module.warm_up(runs=len(runs))  # an empty figure of each layout, drawn once
    assert figures_module.is_prepared(runs=len(runs))

    def count() -> int:
        return sum(len(kept) for kept in figures_module._PREPARED.values())

    prepared = count()
    with_prepared = figures_module.plot_study(runs, tmp_path / "prepared", only=[stem])
    assert count() == prepared - 1  # this figure took one of its layout's
    fresh = figures_module.plot_study(runs, tmp_path / "fresh", only=[stem])  # a new figure
    assert [p.read_bytes() for p in with_prepared] == [p.read_bytes() for p in fresh]
    figures_module._PREPARED.clear()


@pytest.mark.parametrize("stem", list(figures_module.PLANAR_FIGURES))
def test_kept_mathtext_parses_draw_the_pixels_of_matplotlibs_own(runs, tmp_path, monkeypatch, stem):
    from PIL import Image

    kept = figures_module.plot_study(runs, tmp_path / "kept", only=[stem])
    again = figures_module.plot_study(runs, tmp_path / "again", only=[stem])  # from the cache
    monkeypatch.setattr(figures_module, "_kept_parser", lambda parser: parser)
    monkeypatch.setattr(figures_module, "_PNG_OPTIONS", {})  # Pillow's default level, too
    stock = figures_module.plot_study(runs, tmp_path / "stock", only=[stem])
    assert [p.read_bytes() for p in kept] == [p.read_bytes() for p in again]
    for ours, theirs in zip(kept, stock, strict=True):
        assert np.array_equal(np.asarray(Image.open(ours)), np.asarray(Image.open(theirs)))


_DRAW_HERE_THEN_IN_CHILDREN = """
import functools
import os
import sys
from pathlib import Path

import matplotlib.mathtext as mathtext

parsed = [0]  # the labels this process parsed itself
_parse = mathtext.MathTextParser._parse_cached.__wrapped__


def counted(self, *key):
    parsed[0] += 1
    return _parse(self, *key)


mathtext.MathTextParser._parse_cached = functools.lru_cache(50)(counted)

from matplotlib.font_manager import get_font

import qbss_pin as qp
from qbss_pin.studies import figures
from qbss_pin.studies.outputs import draw_figures_and_html
from qbss_pin.utils import forking

out = Path(sys.argv[1])
runs = {n: qp.simulate_scenario("paper", n, horizon=0.6) for n in ("full", "observer")}
here = figures.plot_study(runs, out / "here" / "figures")  # drawn here: its parses are kept
parsed_here = parsed[0]


def draw_in_child(k):
    before = parsed[0]
    figures.plot_study(runs, out / f"child{k}" / "figures")
    mine = [parse for pid, parse in figures._KEPT_PARSES.values() if pid == os.getpid()]
    fonts = [glyph[0] for parse in mine for glyph in parse.glyphs]
    own = all(font is get_font(font.fname) for font in fonts)  # opened in this child
    return parsed[0] - before, len(mine), len(fonts), int(own)


assert forking.fork_is_safe()  # a fresh, single-threaded process: the children draw
in_child = forking.run_forked([functools.partial(draw_in_child, k) for k in range(2)])
children = draw_figures_and_html(runs, out / "children", figures=True, html=False)
print(len(here), len(children), parsed_here, figures._kept_parse_count(),
      *[value for child in in_child for value in child])
"""


def test_a_forked_child_draws_the_kept_labels_with_its_own_fonts(tmp_path):
    """Kept parses list FreeType fonts, which a forked child may not read: their file
    offset is shared with the other children (they crashed a served study's figure now
    and then, ``FT_Load_Glyph ... invalid outline``). A child draws them with its own."""
    done = subprocess.run([sys.executable, "-c", _DRAW_HERE_THEN_IN_CHILDREN, str(tmp_path)],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    drawn_here, drawn_in_children, parsed_here, kept_here, *children = map(int, done.stdout.split())
    assert drawn_here == drawn_in_children == 9
    assert parsed_here == kept_here > 20  # every label parsed once here, and kept
    for k in range(2):
        parsed, used, fonts, own = children[4 * k : 4 * k + 4]
        assert parsed == 0 and used == kept_here and fonts > used and own == 1
    for k in range(2):
        assert _contents(tmp_path / f"child{k}") == _contents(tmp_path / "here")
    assert _contents(tmp_path / "here") == _contents(tmp_path / "children")


def test_a_parse_of_another_shape_is_parsed_again_in_a_child():
    from collections import namedtuple

    from matplotlib.font_manager import findfont, get_font

    Parse = namedtuple("Parse", "width height depth glyphs rects")
    font = get_font(findfont("DejaVu Sans"))
    glyph = (font, 10.0, "x", 91, 0.0, 0.0)
    moved = figures_module._in_this_process(Parse(1.0, 2.0, 0.5, [glyph], []))
    assert moved.glyphs == [glyph] and moved.width == 1.0  # this process's face, the rest kept
    assert figures_module._in_this_process(Parse(1.0, 2.0, 0.5, [("not a font", 1)], [])) is None
    Raster = namedtuple("Raster", "ox oy width height depth image")
    assert figures_module._in_this_process(Raster(0, 0, 1, 1, 0, np.zeros((1, 1)))) is None


_OBJECT_RUNS_HERE = """
import sys
from pathlib import Path

import numpy as np

import qbss_pin as qp

scenario = qp.load_scenario("paper")


class CountingPD(qp.Controller):
    # a PD on the object (the Controller docstring's), counting its calls on the object

    name = "counting-pd"

    def __init__(self, cell, trajectory):
        self.cell, self.trajectory, self.calls = cell, trajectory, 0

    def reference(self, t):
        return self.trajectory.evaluate(t)

    def evaluate(self, t, z, meas):
        self.calls += 1
        x_d, xd_d, xdd_d = self.trajectory.evaluate(t)
        u = xdd_d + 100.0 * (x_d - meas.x_o) + 20.0 * (xd_d - meas.xd_o)
        v = self.cell.task_space_voltages_from_jacobians(meas.J, meas.x_o[2], u, np.zeros(6))
        return v, np.zeros(0)


lines = []
mine = CountingPD(qp.build_cell(scenario), qp.build_trajectory(scenario))
qp.run_study(scenario, ["full", mine], Path(sys.argv[1]), horizon=0.2, log=lines.append,
             outputs="metrics")
print(lines[0])
print(mine.calls > 0)
"""


def test_a_controller_object_runs_here_and_keeps_its_state(tmp_path):
    done = subprocess.run([sys.executable, "-c", _OBJECT_RUNS_HERE, str(tmp_path / "s")],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    first, counted = done.stdout.splitlines()[-2:]
    assert first == "running full (0.2 s, continuous) ..."  # one after the other
    assert counted == "True"  # the object that ran is the one passed
