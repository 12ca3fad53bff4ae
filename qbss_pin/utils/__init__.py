"""Foundation helpers every layer may use: atomic file writes, reading text files, progress bars.

Foundation layer (with :mod:`qbss_pin.errors` and :mod:`qbss_pin._version`): imports nothing
of the package beyond the foundation.
"""
