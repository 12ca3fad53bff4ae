"""The cooperative cell's mechanics: two planar 3R arms (URDF or robot), the object, the motors.

One arm (:mod:`~qbss_pin.model.planar_arm`; a spatial robot's planar 3R sub-chain:
:mod:`~qbss_pin.model.subchain_arm`, built from :mod:`~qbss_pin.model.robot_registry`,
:mod:`~qbss_pin.model.robot_loading`, :mod:`~qbss_pin.model.subchain` and
:mod:`~qbss_pin.model.mount`; which robots qualify: :mod:`~qbss_pin.model.parallel_triples`,
:mod:`~qbss_pin.model.robot_catalogue`, :mod:`~qbss_pin.model.cell_template`), the rigid
object, the DC motor record, the cell with its closed-chain kinematics, grasp matrix,
internal forces, object-space and forward dynamics (:mod:`~qbss_pin.model.cooperative_cell`),
the second formulation used to test it (:mod:`~qbss_pin.model.full_model`), the cell files and
the shipped URDF and cell files.
Compiled kernels and the velocity-block layout: :mod:`~qbss_pin.model.kernels`; the spatial
plant's (warm-started IK, joint rates, closed-chain dynamics):
:mod:`~qbss_pin.model.spatial_kernels`, driven by :mod:`~qbss_pin.model.spatial_fast_path`.
Spatial cells (SE(3), issue 27; docs/spatial-cells-design.md): one serial arm of six or more
revolute joints (:mod:`~qbss_pin.model.spatial_arm`) and its numerical IK
(:mod:`~qbss_pin.model.spatial_ik`), the object with its full inertia
(:mod:`~qbss_pin.model.spatial_object`), the grasp matrix and internal wrenches
(:mod:`~qbss_pin.model.grasp`), the cell with its object-space and forward dynamics
(:mod:`~qbss_pin.model.spatial_cell`) and its second formulation
(:mod:`~qbss_pin.model.spatial_full_model`), the spatial cell files and the shipped spatial
cells (:mod:`~qbss_pin.model.spatial_cell_description`).

May import: foundation, approximation.
"""
