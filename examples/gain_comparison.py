"""Change a gain and compare with the default in one figure.

The observer-based controller with the scenario's adaptation gain Gamma^-1 = 3000 (the
learning rate Gamma_sigma = 1/3000 of adaptation law (68)), and with a three times slower
adaptation, Gamma^-1 = 1000: the tracking error of both runs in one figure, and their RMS
errors printed. (Faster than about 4e3 the law loses stability on this cell:
qbss-pin stability paper.)

Run: python examples/gain_comparison.py [OUTPUT_FOLDER]   (default: out/examples/gain_comparison)
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no window
import matplotlib.pyplot as plt
import numpy as np

import qbss_pin as qp

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/gain_comparison")
out.mkdir(parents=True, exist_ok=True)

base = qp.load_scenario("paper")
slower = qp.with_values(base, {"adaptation.learning_rate.observer": 1e-3})  # checked as a file
runs = {
    "Gamma^-1 = 3000 (scenario)": qp.simulate_scenario(base, "observer", horizon=8.0),
    "Gamma^-1 = 1000": qp.simulate_scenario(slower, "observer", horizon=8.0),
}

fig, ax = plt.subplots(figsize=(8, 3.5))
for label, result in runs.items():
    error = np.hypot(*result.position_error[:, :2].T) * 1e3  # |(x, y) - (x_d, y_d)| [mm]
    rms = qp.run_metrics(result)["rms_position_error_last_half_m"] * 1e3
    ax.semilogy(result.t, error, label=f"{label}: RMS {rms:.2f} mm over the last half")
    print(f"{label:27s} RMS error over the last half: {rms:.2f} mm")
ax.set_xlabel("t [s]")
ax.set_ylabel("position error [mm]")
ax.set_title("observer-based controller, two adaptation gains")
ax.legend()
fig.tight_layout()
fig.savefig(out / "gain_comparison.png", dpi=120)
print(f"figure: {out / 'gain_comparison.png'}")
