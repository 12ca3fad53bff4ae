"""An approximator of your own in the paper's observer-based controller: hat functions.

An approximator is a basis xi_0(s) ... xi_{n-1}(s) on s in [0, 1] with exact derivatives
(the observer-based adaptation law (68) needs dZ/dt). This one is the piecewise-linear
"hat" basis on n equally spaced nodes, a partition of unity like the q-BSS basis (7) but
with compact support. The regressor (14)-(15) stacks it on the three task axes, with the
scenario's time input s = t / T_f; everything else is the paper's controller.

Run: python examples/custom_approximator.py
"""

import time

import numpy as np

import qbss_pin as qp


class HatBasis(qp.Approximator):
    """xi_k(s) = max(0, 1 - |(n - 1) s - k|), k = 0 ... n - 1 (dimensionless)."""

    name = "hat"

    def __init__(self, n_terms=11):
        self.n_terms = n_terms
        self._nodes = np.arange(n_terms, dtype=float)

    def values_and_derivatives(self, s):
        x = np.asarray(s, dtype=float)[..., None] * (self.n_terms - 1) - self._nodes
        values = np.maximum(0.0, 1.0 - np.abs(x))
        slopes = np.where(np.abs(x) < 1.0, -np.sign(x) * (self.n_terms - 1), 0.0)
        return values, slopes  # derivatives per unit of s


hat = HatBasis(11)
s = np.linspace(0.0, 1.0, 101)
assert np.allclose(hat.values(s).sum(axis=-1), 1.0)  # partition of unity, as q-BSS
print(f"{hat!r}: sum of the basis on [0, 1] = 1 (checked at 101 points)")

scenario = qp.load_scenario("paper")
cell = qp.build_cell(scenario)
time_scale = scenario.regressor_time_scale  # T_f of s = t / T_f [s]: 20 s for the paper
for label, basis in (("q-BSS (paper)", qp.QBSSBasis(N=10, q=0.9)), ("hat functions", hat)):
    regressor = qp.Regressor(basis, basis_input="time", time_scale=time_scale)
    controller = qp.build_controller("observer", scenario, cell, regressor=regressor)
    start = time.perf_counter()
    result = qp.simulate_scenario(scenario, controller, horizon=8.0)
    wall = time.perf_counter() - start
    m = qp.run_metrics(result)
    print(f"{label:14s} 11 terms per axis: RMS position error over the last half "
          f"{m['rms_position_error_last_half_m'] * 1e3:.2f} mm, final |W_hat| "
          f"{m['final_weight_norm']:.3g}, {wall:.1f} s of wall time")  # fmt: skip
