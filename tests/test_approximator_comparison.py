"""End to end: compare-approximators and the q-BSS parameter study on a short horizon."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from qbss_pin.cli.compare import register_cli
from qbss_pin.errors import ParameterError, QbssPinError
from qbss_pin.studies.approximator_comparison import (
    ComparisonOutputExistsError,
    compare_approximators,
    qbss_parameter_study,
    scenario_with_approximator,
)
from qbss_pin.studies.scenario import load_scenario, with_horizon


@pytest.fixture(scope="module")
def short():
    return with_horizon(load_scenario("paper"), 0.5)


def test_comparison_writes_table_json_and_figures(short, tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    rows = compare_approximators(
        short, sizes=(5, 11), names=("qbss", "legendre", "fuzzy"), out=out, log=lambda _: None
    )
    assert [(r["approximator"], r["terms_per_axis"]) for r in rows] == [
        ("qbss", 5), ("qbss", 11), ("legendre", 5), ("legendre", 11), ("fuzzy", 5), ("fuzzy", 11),
    ]  # fmt: skip
    for r in rows:
        n = r["terms_per_axis"]
        assert r["controller"] == "observer"
        assert r["regressor_size"] == 3 * n and r["weights_adapted"] == 9 * n
        if r["approximator"] == "legendre":  # ~8x the energy of q-BSS: too high a gain
            if r["diverged"]:
                assert r["diverged_at_s"] is not None
                continue
        else:
            assert not r["diverged"]
        assert 0 < r["rms_position_error_last_half_m"] < 0.1  # [m]
        assert r["peak_voltage_after_1s_V"] is None  # horizon 0.5 s: no sample after 1 s
        assert 0 < r["eval_time_us"] < 1e5
        assert 0 < r["basis_eval_time_us"] <= r["eval_time_us"] * 10
        assert r["gram_condition_number"] >= 1.0
        assert r["learning_rate_scale"] == 1.0
    qbss11 = next(r for r in rows if r["approximator"] == "qbss" and r["terms_per_axis"] == 11)
    assert "q=0.9" in qbss11["params"] and "N=10" in qbss11["params"]
    payload = json.loads((out / "approximators.json").read_text())
    assert payload["rows"] == rows
    table = (out / "approximators.md").read_text()
    assert table.count("| observer |") == len(rows)
    assert table.count("| yes, at ") == sum(r["diverged"] for r in rows)
    for name in ("approximators_rms.png", "approximators_eval_time.png"):
        png = out / "figures" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert png.stat().st_size < 200_000
    with pytest.raises(ComparisonOutputExistsError):
        compare_approximators(short, sizes=(5,), names=("qbss",), out=out, log=lambda _: None)


def test_energy_normalisation_scales_the_learning_rate(short) -> None:
    rows = compare_approximators(
        with_horizon(short, 0.2),
        sizes=(11,),
        names=("qbss", "fourier"),
        gain_normalisation="energy",
        log=lambda _: None,
    )
    assert rows[0]["learning_rate_scale"] == pytest.approx(1.0)  # the scenario's own basis
    assert rows[1]["learning_rate_scale"] > 10.0  # Fourier has ~23x the energy of q-BSS


def test_bad_arguments(short) -> None:
    with pytest.raises(ParameterError, match="splines"):
        compare_approximators(short, names=("splines",))
    with pytest.raises(ParameterError, match="controller"):
        compare_approximators(short, controllers=("pid",))
    with pytest.raises(ParameterError, match="n_terms"):
        scenario_with_approximator(short, "rbf", 1)
    with pytest.raises(ParameterError, match="gain_normalisation"):
        compare_approximators(short, gain_normalisation="max")


def test_cli_subcommand(tmp_path: Path, capsys) -> None:
    parser = argparse.ArgumentParser(prog="qbss-pin")
    register_cli(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "cli"
    args = parser.parse_args(
        ["compare-approximators", "paper", "--sizes", "5", "--approximators", "bernstein",
         "chebyshev", "--out", str(out), "--set", "simulation.horizon=0.2"]
    )  # fmt: skip
    assert args.func(args) == 0
    assert "2 runs" in capsys.readouterr().out
    rows = json.loads((out / "approximators.json").read_text())["rows"]
    assert [r["approximator"] for r in rows] == ["bernstein", "chebyshev"]
    with pytest.raises(QbssPinError):  # qbss-pin maps it to exit status 2
        args.func(args)  # files exist, no --force
    args = parser.parse_args(
        ["compare-approximators", "--set", "approximator.width=-1", "--out", str(out)]
    )
    with pytest.raises(QbssPinError, match=r"approximator\.width"):
        args.func(args)
    with pytest.raises(SystemExit):
        parser.parse_args(["compare-approximators", "--sizes", "0"])


def test_qbss_parameter_study(short, tmp_path: Path) -> None:
    out = tmp_path / "params"
    rows = qbss_parameter_study(
        with_horizon(short, 0.2), qs=(0.7, 1.0), Ns=(4,), ps=(0, 1), out=out, log=lambda _: None
    )
    assert [(r["q"], r["N"], r["p"], r["terms_per_axis"]) for r in rows] == [
        (0.7, 4, 0, 5), (1.0, 4, 0, 5), (0.7, 4, 1, 6), (1.0, 4, 1, 6),
    ]  # fmt: skip
    for r in rows:
        assert not r["diverged"]
        assert r["gram_condition_number"] >= 1.0
        assert r["run_gram_condition_number"] >= 1.0
    # smaller q: the basis concentrates, the Gram matrix is worse conditioned
    assert rows[0]["gram_condition_number"] > rows[1]["gram_condition_number"]
    assert json.loads((out / "qbss_parameters.json").read_text())["rows"] == rows
    assert (out / "qbss_parameters.md").read_text().count("\n| 0.7 |") == 2
    assert (out / "figures" / "qbss_parameters.png").stat().st_size > 1000
    with pytest.raises(ParameterError, match="q"):
        qbss_parameter_study(short, qs=(1.5,))
