"""The spatial benchmark runs and times what it says it times (issue 27, "Speed").

``benchmarks/bench_spatial.py`` is how the speed target is shown; this keeps it runnable: a
short horizon of each law gives a completed run, finite figures, and parts timed through the
fused paths the sampled loop takes (``rk4_stage`` and ``rk4_step`` apply to the shipped
scenario, so their times are numbers, not the NaN of a path that declined). No time is
asserted: the figures depend on the host.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def bench_spatial():
    sys.path.insert(0, str(BENCHMARKS))  # the benchmarks share pinocchio_floor
    try:
        spec = importlib.util.spec_from_file_location(
            "bench_spatial", BENCHMARKS / "bench_spatial.py"
        )
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.path.remove(str(BENCHMARKS))


@pytest.mark.parametrize("law", ["observer", "full", "full-filtered"])
def test_the_spatial_benchmark_times_the_fused_paths(bench_spatial, law, capsys):
    figures = bench_spatial.main(law, 0.02)
    printed = capsys.readouterr().out
    assert "scenario ur5-pair-spatial" in printed  # the shipped scenario, not the stand-in
    assert "completed: True" in printed and "extrapolated" in printed
    for key in ("wall_s", "real_time_factor", "floor_us", "floor_calls_per_simulated_second",
                "derivatives_us", "evaluate_us", "rk4_stage_us", "rk4_step_us"):  # fmt: skip
        assert math.isfinite(figures[key]) and figures[key] > 0.0, key
