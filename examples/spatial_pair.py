"""Two full UR5 arms carry a box along a figure eight in SE(3) (a spatial cell).

The shipped `ur5-pair-spatial` cell (two six-joint UR5 arms facing each other, a 3 kg box),
a DC motor on every joint with the disturbance (84) on every joint, and the paper's
`full-filtered` law (36), (68) on six task axes with the internal-wrench loop (17)-(18) at
the paper's K_I = 100, tracking the lemniscate (85) in a tilted plane while the box turns by
+-15 deg about two axes. 0.5 s in continuous time (the engine's BDF); it prints the errors.

Run: python examples/spatial_pair.py
"""

import numpy as np
import pinocchio as pin

import qbss_pin as qp

described = qp.load_spatial_cell_description("ur5-pair-spatial")
cell = described.build()  # both arms, the box and the motors in one Pinocchio model
nominal = described.nominal_pose  # the path's centre, 0.45 m above the floor
disturbance = qp.PaperDisturbance(0.7, arm_joints=cell.arm_sizes)  # (84) on all 12 joints
plant = qp.SpatialPlant(cell, disturbance, voltage_limit=48.0)  # [V]

path = qp.SpatialLemniscate(
    center=tuple(nominal.translation),  # [m]
    amplitude=(0.15, 0.15),  # [m], in the plane tilted 0.5 rad about x
    plane_rotation=(0.5, 0.0, 0.0),
    rotation=nominal.rotation,
    angles=(np.radians(15.0), np.radians(15.0)),  # turns about the box's x and y axes
)
regressor = qp.Regressor(qp.QBSSBasis(N=10), time_scale=20.0)  # 11 q-BSS terms per input
controller = qp.SpatialFilteredErrorController(cell, path, regressor, adaptation_gain=1.5e3)

# start 1 cm and 1 deg off the path's first pose
start = path.placement(0.0)
offset = pin.SE3(pin.exp3(np.radians([1.0, 0.0, 0.0])), np.array([0.01, 0.0, 0.0]))
y0 = plant.initial_state(start * offset)
options = qp.SimulationOptions(t_final=0.5, output_rate=100.0, progress=False)  # [s], [Hz]
result = qp.simulate(plant, controller, y0, options)

e = result.position_error  # [p - p_d; log3(R R_d^T)] (6,) per record [m, rad]
position = 1e3 * np.linalg.norm(e[:, :3], axis=1)  # [mm]
rotation = np.degrees(np.linalg.norm(e[:, 3:], axis=1))  # [deg]
half = result.t >= 0.25
print(f"records: {len(result)}, completed: {result.completed}")
print(f"position error: {position[0]:.2f} mm at t = 0, {position[-1]:.2f} mm at t = 0.5 s")
print(f"rotation error: {rotation[0]:.3f} deg at t = 0, {rotation[-1]:.3f} deg at t = 0.5 s")
print(
    f"RMS over the last half: {np.sqrt(np.mean(position[half] ** 2)):.2f} mm, "
    f"{np.sqrt(np.mean(rotation[half] ** 2)):.3f} deg"
)
late = result.t > 0.1  # [s]: after the start's transient
print(
    f"after 0.1 s: internal force <= {np.abs(result.F_I[late, :3]).max():.3f} N, internal "
    f"moment <= {np.abs(result.F_I[late, 3:6]).max():.4f} N m (wanted 0), voltages <= "
    f"{np.abs(result.voltages[late]).max():.1f} V"
)
print(f"closure residual <= {result.closure_residual.max():.1e} (m | rad)")
