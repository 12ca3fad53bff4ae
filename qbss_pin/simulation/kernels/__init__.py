"""The engine's compiled kernels: one place for what Numba compiles in the simulation layer.

- :mod:`~qbss_pin.simulation.kernels.loop`: the plant workspace layout and, for each law
  kernel of :mod:`qbss_pin.control.kernels`, the rate that runs plant mechanics, law and
  voltage map (17) in one call (the compiled fast path of a right-hand side);
- :mod:`~qbss_pin.simulation.kernels.stepping`: RK4 stages, the Euler controller update,
  the bound checks;
- :mod:`~qbss_pin.simulation.kernels.record`: the writer of one recorded row;
- :mod:`~qbss_pin.simulation.kernels.bdf`: the BDF solver's step arithmetic.
"""
