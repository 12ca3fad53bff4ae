"""The cooperative cell's mechanics: two planar 3R arms from URDF, the object, the motors.

One arm (:mod:`~qbss_pin.model.planar_arm`), the rigid object, the DC motor record, the cell
with its closed-chain kinematics, grasp matrix, internal forces, object-space and forward
dynamics (:mod:`~qbss_pin.model.cooperative_cell`), the second formulation used to test it
(:mod:`~qbss_pin.model.full_model`), the cell files and the shipped URDF and cell files.
Compiled kernels and the velocity-block layout: :mod:`~qbss_pin.model.kernels`.

May import: foundation, approximation.
"""
