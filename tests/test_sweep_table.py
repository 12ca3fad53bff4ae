"""The sweep table: exact float round trip, one-line cells, crash-cut rows dropped."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qbss_pin.studies.scenario import ScenarioError, load_scenario, with_values
from qbss_pin.sweeps.table import AppendOnlyTable, format_value, parse_float, read_rows


@settings(derandomize=True, max_examples=300, deadline=None)  # no wall-clock limit per example
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_floats_read_back_to_the_same_double(x):
    assert parse_float(format_value(x)) == x


def test_cells():
    assert format_value(None) == "" and format_value(math.nan) == ""
    assert format_value(True) == "true" and format_value(3) == "3"
    assert format_value("a\nb,  c") == "a b, c"
    assert format_value((1.0, 2)) == "[1.0, 2]"
    assert parse_float("") is None and parse_float("qbss") is None


def test_rows_survive_commas_quotes_and_a_cut_last_row(tmp_path):
    path = tmp_path / "t.csv"
    table = AppendOnlyTable(path, ["id", "message"])
    table.append({"id": "0", "message": 'x = "1, 2"'})
    table.append({"id": "1", "message": "plain"})
    table.close()
    with path.open("a") as f:
        f.write('2,"half a mess')  # a crash in the middle of a write
    rows = read_rows(path, ["id", "message"])
    assert rows == [{"id": "0", "message": 'x = "1, 2"'}, {"id": "1", "message": "plain"}]
    with pytest.raises(ValueError, match="differs from the expected"):
        read_rows(path, ["id", "other"])


def test_close_sorts_on_the_run_id_atomically(tmp_path):
    path = tmp_path / "t.csv"
    table = AppendOnlyTable(path, ["run_id"], rows=[{"run_id": "2"}])
    for k in ("10", "1"):
        table.append({"run_id": k})
    table.close(sort_key="run_id")
    assert [r["run_id"] for r in read_rows(path)] == ["1", "2", "10"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]  # no temporary left


def test_with_values_validates_like_a_file():
    s = load_scenario("paper")
    t = with_values(s, {"gains.k_v": 20.0, "trajectory.initial_offset": (0.0, 0.0, 0.1)})
    assert t.gains.k_v == 20.0 and t.trajectory.initial_offset == (0.0, 0.0, 0.1)
    assert with_values(s, {}) == s
    with pytest.raises(ScenarioError, match=r"gains\.k_v = -1\.0 is out of range"):
        with_values(s, {"gains.k_v": -1.0})
    with pytest.raises(ScenarioError, match=r"unknown scenario key 'gains\.kv'"):
        with_values(s, {"gains.kv": 1.0})
