"""The electrically driven plant: the cell with six DC motors, disturbances and sensors.

The plant state ``[x_o, xd_o, I]``, its mechanics and state derivative
(:mod:`~qbss_pin.plant.cooperative_plant`), what a controller may read
(:mod:`~qbss_pin.plant.measurements`) and the disturbance (84)
(:mod:`~qbss_pin.plant.disturbance`). Compiled kernels and the mechanics-block layout:
:mod:`~qbss_pin.plant.kernels`. The spatial sibling (issue 27): a motor on every joint of a
spatial cell, state ``[p, quaternion, V, s, sd, I]`` (:mod:`~qbss_pin.plant.spatial_plant`),
sharing the motors' circuits, drives and disturbance with the planar plant
(:mod:`~qbss_pin.plant.drives`).

May import: foundation, approximation, model.
"""
