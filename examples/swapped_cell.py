"""A cell of your own, built from Python: two new arms (URDF), a cell file, a short study.

The arms are planar 3R chains of uniform rods written by ``planar_arm_urdf`` (any URDF
with three revolute joints about the plane normal will do); the cell file names them,
places their bases, and describes the carried box and the grasps. Before anything runs,
the package checks the URDFs, that both arms reach the initial pose and the desired path.

Run: python examples/swapped_cell.py [OUTPUT_FOLDER]     (default: out/examples/swapped_cell)
"""

import sys
from pathlib import Path

import numpy as np

import qbss_pin as qp

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples/swapped_cell")
out.mkdir(parents=True, exist_ok=True)

# 1. Two arms: 1.25 m and 1.1 m upper and lower links, a 0.35 m hand [m, kg].
(out / "arm_a.urdf").write_text(qp.planar_arm_urdf("arm_a", (1.25, 1.1, 0.35), (2.5, 2.0, 0.7)))
(out / "arm_b.urdf").write_text(
    qp.planar_arm_urdf("arm_b", (1.25, 1.1, 0.35), (2.5, 2.0, 0.7), colour=(0.2, 0.5, 0.8, 1))
)

# 2. The cell: bases 1.3 m apart on 0.6 m pedestals, a 0.8 kg box held at its ends.
(out / "cell.toml").write_text("""\
name = "example"
description = "two 1.25/1.1/0.35 m arms, bases (+-0.65, 0.6) m, 0.8 kg box"

[arm1]
urdf = "arm_a.urdf"       # relative to this file
base = [-0.65, 0.6, 0.0]  # x [m], y [m], yaw [rad] of the URDF root
elbow = -1                # inverse-kinematics branch

[arm2]
urdf = "arm_b.urdf"
base = [0.65, 0.6, 0.0]
elbow = 1

[object]
mass = 0.8                # [kg]
size = [0.45, 0.1, 0.05]  # [m]

[grasp]
offsets = [[-0.225, 0.0], [0.225, 0.0]]  # grasp points in the object frame [m]
angles = [0.0, 3.141592653589793]        # end-effector orientation relative to the object
""")

cell = qp.load_cell(out / "cell.toml")
x_o = np.array([0.0, 1.65, 0.0])  # an object pose (x, y, phi) [m, m, rad]
q = cell.ik(x_o)
M_c, _, G_c = cell.object_space_dynamics(x_o, np.zeros(3), q)
residual = cell.closure_residual(q, x_o)
print(f"joint angles at {x_o}: {np.round(q, 3)} rad, loop-closure residual {residual:.1e}")
print(f"diag(M_c) = {np.round(np.diag(M_c), 3)} [kg, kg, kg m^2]")
print(f"G_c = {np.round(G_c, 2)} [N, N, N m] (holding the box and the arms against gravity)")

# 3. The paper's study on it: the scenario names the cell; everything else is the paper's.
scenario = qp.load_scenario("paper", [f"cell={out / 'cell.toml'}"])
outcome = qp.run_study(scenario, ["observer", "full-filtered"], out / "study", force=True,
                       horizon=5.0, log=lambda line: None)  # fmt: skip
for name, m in outcome.metrics.items():
    print(f"{name:14s} RMS position error over the last half "
          f"{m['rms_position_error_last_half_m'] * 1e3:.2f} mm, peak voltage after 1 s "
          f"{m['peak_voltage_after_1s_V']:.1f} V")  # fmt: skip
print(f"study: {out / 'study'}/report.md")
