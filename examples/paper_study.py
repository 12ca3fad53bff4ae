"""The paper's Section 5 study from Python: run it, read the metrics and the recorded arrays.

Runs the three controllers (Section 3 ``full``, Section 4 ``observer``, and the observer's
measured-velocity twin ``full-filtered``) on the default cell for 10 s (the regressor keeps
the study's 20 s time scale, so these are the first 10 s of the 20 s study), writes the
study folder (results, metrics, figures, report, run.html) and prints what a reader of the
paper looks at first.

Run: python examples/paper_study.py [OUTPUT_FOLDER]     (default: out/examples/paper_study)
"""

import sys
from pathlib import Path

import numpy as np

import qbss_pin as qp

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/paper_study")

scenario = qp.load_scenario("paper")  # the shipped scenario (qbss-pin show paper)
outcome = qp.run_study(scenario, ["full", "observer", "full-filtered"], out, force=True,
                       horizon=10.0)  # fmt: skip

print(f"\nstudy written to {outcome.out}/ (report.md, metrics.json, figures/, run.html)")
print(f"{'controller':14s} {'RMS error, last half':>22s} {'peak voltage after 1 s':>24s}")
for name, m in outcome.metrics.items():
    rms = m["rms_position_error_last_half_m"] * 1e3
    print(f"{name:14s} {rms:19.2f} mm {m['peak_voltage_after_1s_V']:21.1f} V")

# Every recorded signal is an array of the result, sample by sample (200 Hz).
observer = outcome.results["observer"]
t, error = observer.t, observer.position_error  # (n,), (n, 3) [s], [m, m, rad]
print(f"\nobserver: {len(t)} samples over {t[-1]:g} s")
print(f"  largest |x - x_d| after 5 s: {np.abs(error[t > 5.0, :2]).max() * 1e3:.2f} mm")
print(f"  largest internal force |F_I|: {np.abs(observer.F_I).max():.3f} N")
estimate = observer.signals["velocity_estimate"]  # the observer's e_hat_dot (n, 3)
true_rate = observer.xd_o - observer.xd_d
late = t > 5.0
print(f"  velocity estimate error after 5 s: {np.abs(estimate - true_rate)[late].max():.2e}")
print(f"  figures: {', '.join(sorted(p.name for p in (out / 'figures').glob('*.png')))}")
