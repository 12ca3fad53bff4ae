"""The simulation engine: plant + controller in continuous time or as a sampled-data loop.

Options (:mod:`~qbss_pin.simulation.options`), the closed loop as one ODE
(:mod:`~qbss_pin.simulation.loop`), the two modes (:mod:`~qbss_pin.simulation.continuous`,
:mod:`~qbss_pin.simulation.sampled`), :func:`~qbss_pin.simulation.engine.simulate`, the
compiled BDF solver, the recorded table and the :class:`~qbss_pin.simulation.result.
SimulationResult`. Compiled kernels, with the plant workspace layout and the rates that fuse
plant and law: :mod:`qbss_pin.simulation.kernels`.

May import: foundation, approximation, model, plant, control.
"""
