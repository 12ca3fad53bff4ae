"""A desired path of your own: a tilted circle, tracked by the paper's observer-based law.

A trajectory is any object with ``evaluate(t) -> (x_d, xd_d, xdd_d)``: the object pose
(x, y, phi) [m, m, rad] and its first two derivatives at time t [s]. This one is a circle of
radius 0.2 m around (0, 1.65) m, once every 2 pi s, with the object rocking by 0.1 rad.
The run is assembled from its parts (cell, plant, controller, initial state, engine), the
way to go when a study needs something a scenario file does not describe.

Run: python examples/custom_trajectory.py [OUTPUT_FOLDER]
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import qbss_pin as qp


class TiltedCircle:
    """x_d = c + r (cos w t, sin w t), phi_d = a sin w t, with exact derivatives."""

    def __init__(self, center=(0.0, 1.65), radius=0.2, omega=1.0, tilt=0.1):
        self.center, self.radius, self.omega, self.tilt = np.array(center), radius, omega, tilt

    def evaluate(self, t):
        w, r, a = self.omega, self.radius, self.tilt
        c, s = np.cos(w * t), np.sin(w * t)
        x_d = np.array([self.center[0] + r * c, self.center[1] + r * s, a * s])
        xd_d = np.array([-r * w * s, r * w * c, a * w * c])
        xdd_d = np.array([-r * w * w * c, -r * w * w * s, -a * w * w * s])
        return x_d, xd_d, xdd_d


out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/custom_trajectory")
out.mkdir(parents=True, exist_ok=True)

scenario = qp.with_horizon(qp.load_scenario("paper"), 8.0)  # gains, motors, disturbance (84)
circle = TiltedCircle()
cell = qp.build_cell(scenario)
for t in np.arange(0.0, 8.0, 0.05):  # both arms reach the whole circle (raises otherwise)
    cell.ik(circle.evaluate(t)[0])
plant = qp.build_plant(scenario, cell)
controller = qp.build_controller("observer", scenario, cell, trajectory=circle)
y0 = qp.initial_plant_state(scenario, plant, trajectory=circle)  # near x_d(0), at rest
result = qp.simulate(plant, controller, y0, qp.simulation_options(scenario))

rms = qp.run_metrics(result)["rms_position_error_last_half_m"]
print(f"tilted circle, observer: RMS position error over the last half {rms * 1e3:.2f} mm")
phi_error = np.abs(result.position_error[result.t > 2.0, 2]).max()
print(f"largest orientation error after 2 s: {phi_error:.4f} rad")

fig, ax = plt.subplots(figsize=(5, 5))
ax.plot(result.x_d[:, 0], result.x_d[:, 1], "k--", label="desired")
ax.plot(result.x_o[:, 0], result.x_o[:, 1], label="object (observer)")
ax.set_aspect("equal")
ax.set_xlabel("x [m]")
ax.set_ylabel("y [m]")
ax.legend(loc="upper right")
fig.tight_layout()
fig.savefig(out / "custom_trajectory.png", dpi=120)
qp.write_html({"observer": result}, out / "circle.html", cell=cell)  # the run in 3D, offline
print(f"figure: {out / 'custom_trajectory.png'}, animation: {out / 'circle.html'}")
