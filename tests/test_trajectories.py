"""Desired trajectories: analytic derivatives, the formulas of (85), the printed path's extremes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qbss_pin.control.trajectories import (
    ConstantPose,
    Lemniscate,
    PaperPrintedPath,
    trajectory_by_name,
)
from qbss_pin.errors import ParameterError

TIMES = np.linspace(-2.0, 4.0 * math.pi, 157)
H = 1e-5  # [s], central differences (error about h^2 / 6 times the next derivative)


def sample(trajectory, times):
    values = [trajectory.evaluate(float(t)) for t in times]
    return tuple(np.array([v[k] for v in values]) for k in range(3))


def lemniscate_formula(t):
    """(85) with the y denominator 1 + sin^2 t (DESIGN section 4), written here."""
    den = 1.0 + np.sin(t) ** 2
    return 0.5 * np.cos(t + 4.0) / den, 1.65 + 0.5 * np.sin(t) * np.cos(t) / den


def printed_formula(t):
    """(85) as printed, written here."""
    x = 0.5 * np.cos(t + 4.0) / (1.0 + np.sin(t) ** 2)
    y = 1.65 + 0.5 * np.sin(t) * np.cos(t) / (1.0 + np.sin(t + 4.0) * np.sin(t))
    return x, y


@pytest.mark.parametrize(
    "trajectory",
    [
        Lemniscate(),
        PaperPrintedPath(),
        Lemniscate(center=(0.1, 1.2), amplitude=(0.3, 0.7), phase=1.0),
        PaperPrintedPath(center=(-0.2, 1.5), amplitude=(0.4, 0.2), phase=2.5),
        ConstantPose((0.1, 1.7, 0.2)),
    ],
    ids=lambda tr: f"{tr.name}-{getattr(tr, 'phase', '')}",
)
def test_derivatives_match_central_differences(trajectory):
    x, xd, xdd = sample(trajectory, TIMES)
    x_plus, xd_plus, _ = sample(trajectory, TIMES + H)
    x_minus, xd_minus, _ = sample(trajectory, TIMES - H)
    fd_velocity = (x_plus - x_minus) / (2.0 * H)
    fd_acceleration = (xd_plus - xd_minus) / (2.0 * H)
    np.testing.assert_allclose(xd, fd_velocity, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(xdd, fd_acceleration, rtol=0.0, atol=1e-6)
    # second derivative straight from positions too (coarser step: rounding grows as 1/h^2)
    h2 = 1e-4
    x_p2, _, _ = sample(trajectory, TIMES + h2)
    x_m2, _, _ = sample(trajectory, TIMES - h2)
    np.testing.assert_allclose(xdd, (x_p2 - 2.0 * x + x_m2) / h2**2, rtol=0.0, atol=1e-4)
    np.testing.assert_array_equal(x[:, 2], 0.0 if trajectory.name != "constant" else 0.2)


def test_lemniscate_is_85_with_denominator_one_plus_sin_squared():
    x, _, _ = sample(Lemniscate(), TIMES)
    fx, fy = lemniscate_formula(TIMES)
    np.testing.assert_allclose(x[:, 0], fx, rtol=0.0, atol=1e-14)
    np.testing.assert_allclose(x[:, 1], fy, rtol=0.0, atol=1e-14)
    # and not the printed denominator 1 + sin(t + 4) sin t
    _, py = printed_formula(TIMES)
    assert np.abs(x[:, 1] - py).max() > 0.1


def test_paper_printed_path_is_85_as_printed():
    x, _, _ = sample(PaperPrintedPath(), TIMES)
    fx, fy = printed_formula(TIMES)
    np.testing.assert_allclose(x[:, 0], fx, rtol=0.0, atol=1e-14)
    np.testing.assert_allclose(x[:, 1], fy, rtol=0.0, atol=1e-13)


def test_paper_printed_path_extremes_over_a_period():
    """DESIGN section 4: y reaches 2.84 m, at 3.2 m/s and 19 m/s^2; the denominator 0.17."""
    t = np.linspace(0.0, 2.0 * math.pi, 20001)
    x, xd, xdd = sample(PaperPrintedPath(), t)
    assert x[:, 1].max() == pytest.approx(2.84, rel=0.05)
    assert np.linalg.norm(xd, axis=1).max() == pytest.approx(3.2, rel=0.05)
    assert np.linalg.norm(xdd, axis=1).max() == pytest.approx(19.0, rel=0.05)
    assert (1.0 + np.sin(t + 4.0) * np.sin(t)).min() == pytest.approx(0.17, rel=0.05)
    # periodic with period 2 pi
    x_next, xd_next, _ = sample(PaperPrintedPath(), t[:50] + 2.0 * math.pi)
    np.testing.assert_allclose(x_next, x[:50], atol=1e-12)
    np.testing.assert_allclose(xd_next, xd[:50], atol=1e-11)
    # the lemniscate is far tamer (why it is the default)
    _, ld, ldd = sample(Lemniscate(), t[::10])
    assert np.linalg.norm(ld, axis=1).max() < 1.0
    assert np.linalg.norm(ldd, axis=1).max() < 2.0


@pytest.mark.parametrize("trajectory", [Lemniscate(), PaperPrintedPath()])
def test_start_of_both_paths(trajectory):
    x0, _, _ = trajectory.evaluate(0.0)
    assert x0[0] == pytest.approx(0.5 * math.cos(4.0), abs=1e-15)
    assert x0[1] == pytest.approx(1.65, abs=1e-15)
    assert x0[2] == 0.0


def test_trajectory_by_name():
    assert isinstance(trajectory_by_name("lemniscate"), Lemniscate)
    assert isinstance(trajectory_by_name("paper-printed"), PaperPrintedPath)
    assert isinstance(trajectory_by_name("constant"), ConstantPose)
    for name in ("lemniscate", "paper-printed", "constant"):
        assert trajectory_by_name(name).name == name
    with pytest.raises(ParameterError) as info:
        trajectory_by_name("figure-eight")
    message = str(info.value)
    assert "'figure-eight'" in message
    for name in ("lemniscate", "paper-printed", "constant"):
        assert name in message


@pytest.mark.parametrize(
    "make",
    [
        lambda: Lemniscate(center=(math.nan, 1.65)),
        lambda: Lemniscate(phase=math.inf),
        lambda: PaperPrintedPath(amplitude=(0.5, math.nan)),
        lambda: ConstantPose((0.0, math.inf, 0.0)),
    ],
)
def test_non_finite_parameters_are_rejected(make):
    with pytest.raises(ParameterError, match="finite"):
        make()


@pytest.mark.parametrize(
    "trajectory",
    [Lemniscate(), PaperPrintedPath(center=(-0.2, 1.5), amplitude=(0.4, 0.2), phase=2.5)],
    ids=lambda tr: tr.name,
)
def test_write_rows_is_evaluate_at_each_time(trajectory):
    out = np.full((len(TIMES), 3, 3), np.nan)
    trajectory.write_rows(TIMES, out)
    for k, rows in enumerate(sample(trajectory, TIMES)):
        np.testing.assert_array_equal(out[:, k], rows)  # bit for bit: the same kernel
    with pytest.raises(ParameterError, match=r"out \(n, 3, 3\)"):
        trajectory.write_rows(TIMES, np.empty((3, 3)))
