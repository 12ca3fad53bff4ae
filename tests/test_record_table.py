"""The table of recorded samples: its layout, its growth and what it refuses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbss_pin.errors import ParameterError
from qbss_pin.simulation.kernels.record import unwrap_rows
from qbss_pin.simulation.record_table import COLUMNS, STATES, RecordTable
from qbss_pin.simulation.result import ARRAY_FIELDS

N_STATES = 4


def sample(k: int) -> dict:
    """Sample ``k``: every value distinct, so a misplaced column shows."""
    base = 1000.0 * k

    def values(name: str, n: int) -> np.ndarray:
        return base + 10.0 * list(ARRAY_FIELDS).index(name) + np.arange(n, dtype=float)

    return {
        "t": 0.005 * k,
        "Y": np.concatenate(
            [
                values("x_o", 3),
                values("xd_o", 3),
                values("currents", 6),
                base + 500.0 + np.arange(N_STATES),
            ]
        ),
        "xdd_o": values("xdd_o", 3),
        "reference": (values("x_d", 3), values("xd_d", 3), values("xdd_d", 3)),
        "q": values("q", 6),
        "qd": values("qd", 6),
        "voltages": list(values("voltages", 6)),  # a controller may return a list
        "voltage_commands": values("voltage_commands", 6),
        "tau": values("tau", 6),
        "tau_d": values("tau_d", 6),
        "F": values("F", 6),
        "F_I": values("F_I", 6),
        "closure_residual": base + 10.0 * list(ARRAY_FIELDS).index("closure_residual"),
        "signals": {
            "u": values("xdd_o", 3) + 0.5,
            "weight_norm": base + 0.25,
            "gain": np.arange(6.0).reshape(2, 3) + base,  # a signal may be a matrix
        },
    }


def append(table: RecordTable, s: dict) -> None:
    table.append(s["t"], s["Y"], s["xdd_o"], s["reference"], s["q"], s["qd"], s["voltages"],
                 s["voltage_commands"], s["tau"], s["tau_d"], s["F"], s["F_I"],
                 s["closure_residual"], s["signals"])  # fmt: skip


def test_the_columns_follow_the_result_fields_in_order():
    widths = [math.prod(shape) for shape in ARRAY_FIELDS.values()]
    assert list(COLUMNS) == list(ARRAY_FIELDS)
    assert [c.stop - c.start for c in COLUMNS.values()] == widths
    assert COLUMNS["x_o"].start == 1 and STATES == 1 + sum(widths)


def test_every_value_lands_in_its_field_and_the_table_grows():
    table = RecordTable(N_STATES, "test", capacity=2)  # grows twice on the way to 7
    samples = [sample(k) for k in range(7)]
    for s in samples:
        append(table, s)
    assert len(table) == 7
    fields, states, signals = table.arrays()
    for k, s in enumerate(samples):
        assert fields["t"][k] == s["t"]
        np.testing.assert_array_equal(fields["x_o"][k], s["Y"][0:3])
        np.testing.assert_array_equal(fields["xd_o"][k], s["Y"][3:6])
        np.testing.assert_array_equal(fields["currents"][k], s["Y"][6:12])
        np.testing.assert_array_equal(states[k], s["Y"][12:])
        for name, value in zip(("x_d", "xd_d", "xdd_d"), s["reference"], strict=True):
            np.testing.assert_array_equal(fields[name][k], value)
        for name in ("xdd_o", "q", "qd", "voltages", "voltage_commands", "tau", "tau_d", "F",
                     "F_I", "closure_residual"):  # fmt: skip
            np.testing.assert_array_equal(fields[name][k], s[name], err_msg=name)
        for name, value in s["signals"].items():
            np.testing.assert_array_equal(signals[name][k], value, err_msg=name)
    assert signals["weight_norm"].shape == (7, 1) and signals["gain"].shape == (7, 2, 3)
    for name, shape in ARRAY_FIELDS.items():
        assert fields[name].shape == (7, *shape) and fields[name].flags.c_contiguous
    # the arrays are copies: a later sample does not change them
    append(table, sample(8))
    assert fields["t"][-1] == samples[-1]["t"]
    np.testing.assert_array_equal(states[-1], samples[-1]["Y"][12:])


def test_a_full_table_gives_its_states_as_they_are_and_a_later_row_leaves_them():
    table = RecordTable(N_STATES, "test", capacity=3)  # the expected number of samples
    samples = [sample(k) for k in range(3)]
    for s in samples:
        append(table, s)
    _, states, _ = table.arrays()
    assert states.shape == (3, N_STATES) and states.flags.c_contiguous
    append(table, sample(3))  # one more than expected: the table grows into new memory
    for k, s in enumerate(samples):
        np.testing.assert_array_equal(states[k], s["Y"][12:])
    assert len(table.arrays()[1]) == 4


def test_values_are_copied_when_appended():
    table = RecordTable(N_STATES, "test")
    s = sample(1)
    append(table, s)
    s["Y"][:] = -1.0
    s["q"][:] = -1.0
    s["signals"]["u"][:] = -1.0
    fields, _, signals = table.arrays()
    assert fields["x_o"][0, 0] == sample(1)["Y"][0]
    assert fields["q"][0, 0] == sample(1)["q"][0]
    assert signals["u"][0, 0] == sample(1)["signals"]["u"][0]


def test_no_reference_records_nan():
    table = RecordTable(N_STATES, "test")
    s = sample(1)
    s["reference"] = None
    append(table, s)
    fields, _, _ = table.arrays()
    for name in ("x_d", "xd_d", "xdd_d"):
        assert np.all(np.isnan(fields[name]))


def test_an_empty_table_gives_empty_fields():
    fields, states, signals = RecordTable(N_STATES, "test").arrays()
    assert fields["t"].shape == (0,)
    for name, shape in ARRAY_FIELDS.items():
        assert fields[name].shape == (0, *shape)
    assert states.shape == (0, N_STATES) and signals == {}


@pytest.mark.parametrize(
    ("change", "fragments"),
    [
        ({"voltages": np.zeros(5)}, ["voltages", "(5,)", "(6,)"]),
        ({"q": np.zeros((2, 3))}, ["q", "(2, 3)", "(6,)"]),
        ({"Y": np.zeros(12)}, ["loop state", "(12,)", "(16,)"]),
        ({"reference": (np.zeros(3), np.zeros(2), np.zeros(3))}, ["xd_d", "(2,)", "(3,)"]),
    ],
    ids=["voltages", "q", "state", "reference"],
)
def test_a_value_of_the_wrong_shape_is_refused_by_name(change, fragments):
    table = RecordTable(N_STATES, "test")
    with pytest.raises(ParameterError) as info:
        append(table, {**sample(0), **change})
    for fragment in fragments:
        assert fragment in str(info.value)
    assert len(table) == 0


@pytest.mark.parametrize(
    ("signals", "fragments"),
    [
        (
            {"u": np.zeros(3)},
            ["'pid-like'", "no signal 'weight_norm'", "t = 0.005", "u, weight_norm"],
        ),
        ({"u": np.zeros(4), "weight_norm": 1.0}, ["signal 'u'", "(4,)", "(3,)", "t = 0.005"]),
    ],
    ids=["missing", "reshaped"],
)
def test_a_signal_keeps_its_name_and_shape(signals, fragments):
    table = RecordTable(N_STATES, "pid-like")
    append(table, sample(0))
    with pytest.raises(ParameterError) as info:
        append(table, {**sample(1), "signals": signals})
    for fragment in fragments:
        assert fragment in str(info.value)
    append(table, sample(2))  # the table is whole: the refused sample left nothing behind
    _, _, stored = table.arrays()
    assert stored["u"].shape == (2, 3) and stored["weight_norm"].shape == (2, 1)


@pytest.mark.parametrize("kind", ["drift", "jumps", "multiples of pi", "nan"])
def test_joint_angles_are_unwrapped_as_numpy_unwraps_them(kind):
    rng = np.random.default_rng(len(kind))
    if kind == "drift":
        q = np.cumsum(rng.normal(0.0, 2.0, size=(500, 6)), axis=0)
    elif kind == "jumps":
        q = rng.uniform(-10.0, 10.0, size=(500, 6))
    elif kind == "multiples of pi":  # differences of exactly +-pi: numpy's boundary rule
        q = np.cumsum(rng.choice([np.pi, -np.pi, 2 * np.pi, 0.1, -3 * np.pi], (500, 6)), axis=0)
    else:
        q = np.cumsum(rng.normal(size=(500, 6)), axis=0)
        q[200, 2] = np.nan
    np.testing.assert_array_equal(unwrap_rows(q), np.unwrap(q, axis=0))  # bit for bit
