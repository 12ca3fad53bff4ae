"""Controllers: the interface, the paper's three adaptive laws, a PID, gains, trajectories.

The :class:`~qbss_pin.control.controller.Controller` interface (measurements in, voltages
out, own states), the paper's Section 3 and Section 4 controllers and their like-for-like
twin, a task-space PID, the gains (38)-(41) and the desired paths (85). Compiled kernels and
the law workspaces: :mod:`~qbss_pin.control.kernels`; what a shipped controller hands the
engine: :mod:`~qbss_pin.control.compiled_law`. A user's controller subclasses ``Controller``
and never touches either.

May import: foundation, approximation, model, plant.
"""
