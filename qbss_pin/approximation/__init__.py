"""The uncertainty approximators (the paper's Section 2) and the regressor built from them.

q-calculus (:mod:`~qbss_pin.approximation.qcalculus`), the q-BSS basis and operator
(:mod:`~qbss_pin.approximation.qbss`), the six other approximators of the comparison study
(:mod:`~qbss_pin.approximation.approximators`), the regressor ``Z_sigma`` of (14)-(15)
(:mod:`~qbss_pin.approximation.regressor`) and a figure of the basis. Compiled kernels:
:mod:`~qbss_pin.approximation.kernels`.

May import: foundation.
"""
