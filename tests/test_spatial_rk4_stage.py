"""The spatial plant's fused RK4 stage against the unfused one (issue 27, "Speed").

- :meth:`SpatialPlant.rk4_stage` (one compiled call: disturbance (84), mechanics, pose,
  quaternion and current rates, next stage state) against ``state_derivative`` and the loop's
  ``axpy`` at random states of both shipped cells, with a scalar and a per-joint disturbance
  scale, to 1e-12 relative (they are the same operations: in practice bit for bit);
- the compiled (84) pattern against :class:`PaperDisturbance` at random times;
- where it does not apply (drives with current limits, another disturbance, a subclass, a
  state the kernels leave to the Python path) it declines, and the Python stage answers;
- the first stage from the sample's mechanics (:meth:`SpatialPlant.rate_from`, compiled)
  against the loop's Python rate;
- a 0.1 s sampled run of each spatial law gives the run without the fused stages' object
  poses and currents (the Python stages of before), to 1e-9 m.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_spatial_fast_path import SHIPPED, _random_state

import qbss_pin.simulation.spatial_loop as spatial_loop
from qbss_pin.model.spatial_cell_description import load_spatial_cell_description
from qbss_pin.plant.disturbance import NoDisturbance, PaperDisturbance
from qbss_pin.plant.spatial_plant import SpatialPlant
from qbss_pin.plant.spatial_stage import paper_pattern_into
from qbss_pin.simulation.kernels.stepping import axpy
from qbss_pin.studies.study import simulate_scenario


@pytest.fixture(scope="module", params=SHIPPED)
def described(request):
    """The shipped cell's description and its built cell."""
    described = load_spatial_cell_description(request.param)
    return described, described.build()


def _close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-12) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return bool(np.abs(a - b).max() <= rtol * max(1.0, np.abs(b).max()))


@pytest.mark.parametrize("per_joint", [False, True])
def test_the_fused_stage_is_state_derivative_and_axpy(described, per_joint):
    described, cell = described
    rng = np.random.default_rng(5 + per_joint)
    n = cell.nq
    scale = tuple(rng.uniform(0.2, 2.0, n)) if per_joint else 1.7
    plants = [
        SpatialPlant(cell, PaperDisturbance(scale, arm_joints=cell.arm_sizes), voltage_limit=48.0)
        for _ in range(2)
    ]
    fused, unfused = plants
    nominal = described.nominal_pose
    for _ in range(20):
        y0 = _random_state(fused, nominal, rng)
        k = rng.normal(0.0, 0.05, fused.n_states)
        y = axpy(1e-3, k, y0)  # a stage state near y0
        t, c = float(rng.uniform(0.0, 20.0)), float(rng.choice([5e-4, 1e-3]))
        v = rng.uniform(-48.0, 48.0, n)  # [V], within the limit
        seed = fused._q_last.copy()
        unfused._q_last = seed.copy()  # the same warm start
        out = fused.rk4_stage(t, y, v, c, y0)
        assert out is not None
        dy, y_next = out
        dy_ref = unfused.state_derivative(t, y, v)
        assert _close(dy, dy_ref), np.abs(dy - dy_ref).max()
        assert _close(y_next, axpy(c, dy_ref, y0))
        assert _close(fused._q_last, unfused._q_last)  # the warm start carried on
        assert fused._fast_mech is None  # no stale mechanics for the next evaluation


def test_the_compiled_disturbance_pattern_is_paper_disturbance(described):
    _, cell = described
    rng = np.random.default_rng(3)
    n = cell.nq
    joints = np.array(cell.arm_sizes, dtype=np.int64)
    for scale in (1.0, 0.3, tuple(rng.uniform(0.0, 2.0, n))):
        disturbance = PaperDisturbance(scale, arm_joints=cell.arm_sizes)
        scales = np.broadcast_to(np.asarray(scale, dtype=float), (n,)).copy()
        out = np.empty(n)
        for t in rng.uniform(-5.0, 50.0, 10):
            paper_pattern_into(float(t), joints, scales, out)
            assert np.array_equal(out, disturbance(float(t)))


def test_where_it_does_not_apply_the_stage_declines_and_python_answers(described):
    described, cell = described
    rng = np.random.default_rng(8)
    nominal = described.nominal_pose
    plant = SpatialPlant(cell, NoDisturbance(cell.nq), voltage_limit=48.0)
    y0 = _random_state(plant, nominal, rng)
    v = rng.uniform(-10.0, 10.0, cell.nq)
    # another disturbance: asked of the plant at the stage time, then fused
    dy, _ = plant.rk4_stage(0.3, y0, v, 1e-3, y0)
    assert np.array_equal(dy, plant.state_derivative(0.3, y0, v))
    assert plant.rk4_stage(0.3, y0, v.astype(np.float32), 1e-3, y0) is None  # not float64
    assert plant.rk4_stage(0.3, y0[:-1], v, 1e-3, y0) is None  # not the plant's state
    plant._q_last = np.concatenate([a.home for a in cell.arms]) + 0.6  # a far warm start
    assert plant.rk4_stage(0.3, y0, v, 1e-3, y0) is None  # the kernels leave it to Python
    assert np.isfinite(plant.state_derivative(0.3, y0, v)).all()  # which answers

    class Traced(SpatialPlant):  # a subclass's own derivatives: never bypassed
        def derivatives(self, t, y, v):
            return super().derivatives(t, y, v)

    assert Traced(cell, voltage_limit=48.0).rk4_stage(0.0, y0, v, 1e-3, y0) is None
    limited = SpatialPlant(cell, voltage_limit=48.0)
    limited._current_band = limited.resistance * 5.0  # drives with a 5 A current limit
    assert limited.rk4_stage(0.0, y0, v, 1e-3, y0) is None


def _python_first_rate(loop):
    plant = loop.plant
    return lambda y, v, mech: loop._plant_rate(y, mech, plant.drive_voltages(v, mech.qd))


def test_the_first_stage_from_the_samples_mechanics_is_the_python_rate(described):
    described, cell = described
    rng = np.random.default_rng(13)
    plant = SpatialPlant(cell, PaperDisturbance(1.0, arm_joints=cell.arm_sizes),
                         voltage_limit=48.0)  # fmt: skip
    loop = spatial_loop._SpatialLoop.__new__(spatial_loop._SpatialLoop)
    loop.plant = plant  # what _plant_rate reads
    first = spatial_loop._first_rate_of(loop)
    python = _python_first_rate(loop)
    for _ in range(20):
        y = _random_state(plant, described.nominal_pose, rng)
        y[3:7] *= rng.uniform(0.99, 1.01)  # a quaternion off unit length: normalised
        t, v = float(rng.uniform(0.0, 20.0)), rng.uniform(-48.0, 48.0, cell.nq)
        mech = plant.mechanics(t, y)
        assert mech is plant._fast_mech  # the compiled rates
        assert _close(first(y, v, mech), python(y, v, mech))


def _run(law: str, fused: bool, monkeypatch) -> tuple[np.ndarray, np.ndarray]:
    with monkeypatch.context() as patch:
        if not fused:  # the Python stages, the first from the loop's own rate (as before)
            patch.setattr(SpatialPlant, "rk4_stage", lambda self, t, y, v, c, y0: None)
            patch.setattr(SpatialPlant, "rk4_step", lambda self, t, y, k1, v, h: None)
            patch.setattr(spatial_loop, "_first_rate_of", _python_first_rate)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = simulate_scenario("ur5-pair-spatial", law, horizon=0.1, progress=False)
    assert result.completed
    return np.asarray(result.x_o), np.asarray(result.currents)


@pytest.mark.parametrize("law", ["full", "observer", "full-filtered"])
def test_a_sampled_run_with_the_fused_stage_is_the_run_without(law, monkeypatch):
    x_o, currents = _run(law, True, monkeypatch)
    x_ref, currents_ref = _run(law, False, monkeypatch)
    assert x_o.shape == x_ref.shape and len(x_o) > 10
    assert np.abs(x_o[:, :3] - x_ref[:, :3]).max() < 1e-9  # [m]
    assert np.abs(x_o[:, 3:] - x_ref[:, 3:]).max() < 1e-9  # quaternion
    assert np.abs(currents - currents_ref).max() < 1e-9  # [A]
