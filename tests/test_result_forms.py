"""Results in the forms users pass them: one result, ``{name: result}``, a sequence of results.

Every public function that takes runs goes through one helper,
:func:`qbss_pin.simulation.result.named_results`; the tests check its naming rule (the
controller's name, made unique with ``-2``, ``-3`` when repeated), that the mapping form stays
lazy (a study folder's runs are read when used), that a wrong form is a ``TypeError`` naming
the parameter and what it got, and that ``write_html``/``plot_study``/``write_report`` give
for a list what they give for the equivalent mapping.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import qbss_pin as qp
from qbss_pin.simulation.result import ResultTypeError, named_results


@pytest.fixture(scope="module")
def runs() -> tuple[qp.SimulationResult, qp.SimulationResult]:
    return (
        qp.simulate_scenario("paper", "observer", horizon=0.02),
        qp.simulate_scenario("paper", "full", horizon=0.02),
    )


def test_one_result_is_named_by_its_controller(runs) -> None:
    observer, _ = runs
    assert dict(named_results(observer)) == {"observer": observer}


def test_a_sequence_is_named_by_controllers_made_unique(runs) -> None:
    observer, full = runs
    named = named_results([observer, full, observer, observer])
    assert list(named) == ["observer", "full", "observer-2", "observer-3"]
    assert named["observer-3"] is observer and named["full"] is full
    assert list(named_results((full,))) == ["full"]
    assert dict(named_results([])) == {}


def test_a_mapping_keeps_its_names_and_order(runs) -> None:
    observer, full = runs
    named = named_results({"b": full, "a": observer})
    assert list(named) == ["b", "a"] and named["a"] is observer


def test_a_mapping_is_checked_when_read_not_before() -> None:
    class Lazy(dict):
        def __getitem__(self, key):  # a study folder reads a run here
            raise AssertionError("read too early")

    named = named_results(Lazy(a=1))
    assert list(named) == ["a"] and len(named) == 1  # no value read
    with pytest.raises(ResultTypeError, match=r"results\['a'\] must be a SimulationResult"):
        dict(named_results({"a": 1}))


@pytest.mark.parametrize(
    ("value", "said"),
    [
        ("observer", r"got str 'observer' \(a path or a name: read a saved run"),
        (Path("run.npz"), r"got PosixPath"),
        (3.0, r"got float 3\.0"),
        (None, r"got NoneType None"),
        ({1: None}, r"keys must be run names \(str\), got int 1"),
    ],
)
def test_a_wrong_form_is_a_type_error_that_says_what_it_got(value, said) -> None:
    with pytest.raises(TypeError, match="results") as info:
        named_results(value)
    assert info.match(said)
    assert isinstance(info.value, qp.QbssPinError)


def test_a_wrong_element_names_its_index(runs) -> None:
    with pytest.raises(ResultTypeError, match=r"results\[1\] must be a SimulationResult, got str"):
        named_results([runs[0], "full"])


@pytest.mark.parametrize(
    "call",
    [
        lambda bad, tmp: qp.write_html(bad, tmp / "run.html"),
        lambda bad, tmp: qp.inline_html(bad),
        lambda bad, tmp: qp.plot_study(bad, tmp),
        lambda bad, tmp: qp.write_report(bad, None, tmp, None, []),
        lambda bad, tmp: qp.open_viewer(results=bad),  # fails before a server starts
    ],
    ids=["write_html", "inline_html", "plot_study", "write_report", "open_viewer"],
)
def test_every_function_taking_runs_refuses_a_wrong_form(call, tmp_path: Path) -> None:
    # named_results' message, or the argument check's (plot_study, write_report), which
    # reads the same three forms from the annotation
    with pytest.raises(
        TypeError, match=r"results must be .*SimulationResult.*; got str 'observer'"
    ):
        call("observer", tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_run_metrics_takes_one_result(runs) -> None:
    with pytest.raises(
        TypeError, match=r"result must be a SimulationResult[;,] got str 'observer'"
    ):
        qp.run_metrics("observer")
    with pytest.raises(TypeError, match=r"result must be a SimulationResult[;,] got list"):
        qp.run_metrics(list(runs))


def test_write_html_of_a_list_is_that_of_the_mapping(runs, tmp_path: Path) -> None:
    observer, full = runs
    from_list = qp.write_html([observer, full], tmp_path / "list.html", fps=20.0).read_text()
    as_map = {"observer": observer, "full": full}
    from_map = qp.write_html(as_map, tmp_path / "map.html", fps=20.0).read_text()
    assert len(from_list) == len(from_map)  # the same page but for Meshcat's random uuids
    assert "observer" in from_list and "full" in from_list


def test_plot_study_and_report_of_a_list(runs, tmp_path: Path) -> None:
    observer, full = runs
    paths = qp.plot_study([observer, full], tmp_path / "figs", only=["fig1_xy_path"])
    assert [p.name for p in paths] == ["fig1_xy_path.png"] and paths[0].stat().st_size > 0
    report = qp.write_report([observer, observer], None, tmp_path, None, []).read_text()
    assert "observer-2" in report
