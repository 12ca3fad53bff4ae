"""Sweep files: parsing, validation, the run design and its seeded draws."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from qbss_pin.studies.scenario import load_scenario
from qbss_pin.sweeps.spec import (
    DEFAULT_METRICS,
    TRACKING_METRIC,
    SweepError,
    load_sweep,
    shipped_sweeps,
    sweep_from_text,
)

BASE = """
name = "t"
scenario = "paper"
controllers = ["full", "observer"]
seed = 5
samples = 3
[set]
"simulation.horizon" = 1.0
"""


def spec(extra: str = "", base: str = BASE):
    return sweep_from_text(base + extra)


def test_grid_is_the_cartesian_product_in_file_order():
    s = spec('[grid]\n"gains.k_v" = [10.0, 20.0]\n"gains.mu" = [1.0, 2.0, 3.0]\n')
    assert s.n_grid_points == 6
    assert s.n_runs == 6 * 3 * 2
    tasks = s.tasks()
    assert [t.run_id for t in tasks] == list(range(s.n_runs))
    points = [dict(t.values) for t in tasks[:: 3 * 2]]  # first run of each grid point
    assert points == [{"gains.k_v": k, "gains.mu": m} for k in (10.0, 20.0) for m in (1.0, 2, 3)]
    inner = tasks[:6]  # grid point 0: samples outer, controllers inner
    assert [(t.sample, t.controller) for t in inner] == [
        (s_, c) for s_ in range(3) for c in ("full", "observer")
    ]


def test_set_is_applied_to_the_base_scenario():
    s = spec()
    assert s.scenario.simulation.horizon == 1.0
    assert s.scenario.gains == load_scenario("paper").gains


def test_random_draws_are_seeded_common_to_grid_points_and_controllers():
    extra = (
        '[grid]\n"gains.k_v" = [10.0, 20.0]\n'
        '[random]\n"cell.object_mass" = { uniform = [0.5, 2.0] }\n'
        '"gains.mu" = { loguniform = [1.0, 100.0] }\n'
    )
    a, b = spec(extra).tasks(), spec(extra).tasks()
    assert a == b  # same file, same draws
    by_sample: dict[int, set] = {}
    for t in a:
        v = dict(t.values)
        by_sample.setdefault(t.sample, set()).add((v["cell.object_mass"], v["gains.mu"]))
    assert all(len(draws) == 1 for draws in by_sample.values())  # common random numbers
    assert len({next(iter(d)) for d in by_sample.values()}) == 3  # samples differ
    other = spec(extra, base=BASE.replace("seed = 5", "seed = 6")).tasks()
    assert dict(other[0].values)["cell.object_mass"] != dict(a[0].values)["cell.object_mass"]


def test_distributions_stay_in_their_support():
    text = BASE.replace("samples = 3", "samples = 400") + (
        "[random]\n"
        '"cell.object_mass" = { uniform = [0.5, 2.0] }\n'
        '"gains.mu" = { loguniform = [1.0, 100.0] }\n'
        '"approximator.N" = { integers = [3, 5] }\n'
        '"approximator.name" = { choice = ["qbss", "bernstein"] }\n'
        '"plant.disturbance_scale" = { normal = [1.0, 0.5] }\n'
    )
    s = sweep_from_text(text)
    draws = [s.sample_values(k)[0] for k in range(s.samples)]
    mass = np.array([d["cell.object_mass"] for d in draws])
    mu = np.array([d["gains.mu"] for d in draws])
    n = [d["approximator.N"] for d in draws]
    assert mass.min() >= 0.5 and mass.max() < 2.0
    assert mu.min() >= 1.0 and mu.max() <= 100.0
    # log-uniform: log10(mu) is uniform on [0, 2], so its mean is near 1
    assert abs(np.log10(mu).mean() - 1.0) < 0.1
    assert set(n) == {3, 4, 5} and all(isinstance(v, int) for v in n)
    assert {d["approximator.name"] for d in draws} == {"qbss", "bernstein"}
    normal = np.array([d["plant.disturbance_scale"] for d in draws])
    assert abs(normal.mean() - 1.0) < 0.1 and abs(normal.std() - 0.5) < 0.1


def test_metrics_default_and_tracking_metric_first():
    assert spec().metrics[0] == TRACKING_METRIC
    assert set(spec().metrics) == set(DEFAULT_METRICS)
    s = spec(base=BASE.replace("[set]", 'metrics = ["peak_voltage_after_1s_V"]\n[set]'))
    assert s.metrics == (TRACKING_METRIC, "peak_voltage_after_1s_V")


def test_fingerprint_follows_the_design_not_the_name():
    a = spec('[grid]\n"gains.k_v" = [10.0]\n')
    renamed = sweep_from_text(
        BASE.replace('name = "t"', 'name = "u"') + '[grid]\n"gains.k_v" = [10.0]\n'
    )
    changed = spec('[grid]\n"gains.k_v" = [11.0]\n')
    assert a.fingerprint() == renamed.fingerprint() != changed.fingerprint()


def test_noise_seed_per_sample_unless_fixed():
    s = spec()
    seeds = {t.noise_seed for t in s.tasks()}
    assert len(seeds) == 3 and None not in seeds
    fixed = spec(base=BASE + '"plant.noise.seed" = 4\n')
    assert {t.noise_seed for t in fixed.tasks()} == {None}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("bogus = 1\n", "[set]: unknown scenario key 'bogus'"),
        ('[grid]\n"gains.k_vv" = [1.0]\n', "unknown parameter 'gains.k_vv'"),
        ('[grid]\n"gains.k_v" = []\n', "non-empty list"),
        ('[grid]\n"gains.k_v" = [-1.0]\n', "gains.k_v = -1.0 is out of range"),
        ('[grid]\n"cell.object_mass" = [0.0]\n', "cell.object_mass = 0.0 is out of range"),
        ('[grid]\n"cell.motor_resistance_spread" = [1.0]\n', "must be in [0, 1)"),
        ('[grid]\n"cell.wheel_size" = [1.0]\n', "unknown cell parameter 'cell.wheel_size'"),
        ('[random]\n"gains.k_v" = { gauss = [1, 2] }\n', "is not a distribution"),
        ('[random]\n"gains.k_v" = { uniform = [2.0, 1.0] }\n', "needs low < high"),
        ('[random]\n"gains.k_v" = { uniform = [-1.0, 1.0] }\n', "is out of range"),
        ('[random]\n"gains.k_v" = { loguniform = [0.0, 1.0] }\n', "needs 0 < low"),
        ('[random]\n"approximator.N" = { uniform = [2, 8] }\n', "use integers or choice"),
        ('[random]\n"approximator.name" = { choice = ["qbss", "wavelet"] }\n', "'wavelet'"),
        ('[random]\n"gains.mu" = { normal = [1.0, -1.0] }\n', "std >= 0"),
        (
            '[grid]\n"gains.mu" = [1.0]\n[random]\n"gains.mu" = { uniform = [1.0, 2.0] }\n',
            "both in [grid] and in [random]",
        ),
    ],
)
def test_bad_files_name_the_key(extra, message):
    with pytest.raises(SweepError, match=None) as info:
        spec(extra)
    assert message in str(info.value)


@pytest.mark.parametrize(
    ("replace", "message"),
    [
        (('controllers = ["full", "observer"]', 'controllers = ["pid"]'), "unknown controller"),
        (("seed = 5", "seed = 5\nbogus = 1"), "unknown key 'bogus'; valid keys: name,"),
        (("samples = 3", "samples = 0"), "samples = 0 must be an integer >= 1"),
        (("seed = 5", "seed = -1"), "seed = -1 must be an integer >= 0"),
        (('scenario = "paper"', 'scenario = "nope"'), "scenario = 'nope'"),
        (("samples = 3", "samples = 10000000"), "at most 100000 are allowed"),
        (('"simulation.horizon" = 1.0', '"simulation.horizon" = -1.0'), "simulation.horizon"),
        (('"simulation.horizon" = 1.0', '"cell.object_mass" = 1.0'), "cell parameters go in"),
    ],
)
def test_bad_top_level_values(replace, message):
    with pytest.raises(SweepError) as info:
        sweep_from_text(BASE.replace(*replace))
    assert message in str(info.value)


def test_unknown_metric_lists_the_valid_ones():
    with pytest.raises(SweepError) as info:
        spec(base=BASE.replace("[set]", 'metrics = ["speed"]\n[set]'))
    assert "unknown metric 'speed'" in str(info.value)
    assert "peak_voltage_after_1s_V" in str(info.value)


def test_missing_file_lists_shipped_sweeps(tmp_path):
    with pytest.raises(SweepError) as info:
        load_sweep(tmp_path / "none.toml")
    assert "robustness" in str(info.value)


@pytest.mark.parametrize("name", shipped_sweeps())
def test_shipped_sweeps_load(name):
    s = load_sweep(name)
    assert s.n_runs == len(s.tasks()) > 0
    assert s.description and s.name == name
    assert not math.isnan(s.tracking_bound)


def test_sensor_noise_in_continuous_time_warns():
    from qbss_pin.sweeps.spec import SweepWarning

    with pytest.warns(SweepWarning, match="plant.noise.twist_std"):
        spec('[grid]\n"plant.noise.twist_std" = [0.0, 0.001]\n')
    sampled = BASE.replace('scenario = "paper"', 'scenario = "paper-sampled-1khz"')
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        spec('[grid]\n"plant.noise.twist_std" = [0.0, 0.001]\n', base=sampled)
