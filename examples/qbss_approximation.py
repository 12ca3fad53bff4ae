"""Approximate a function with the q-BSS operator (1) and watch it converge as q_N -> 1.

Run: python examples/qbss_approximation.py
"""

import numpy as np

from qbss_pin import QBSSBasis

t = np.linspace(0.0, 1.0, 1001)


def f(s):
    return np.abs(s - 0.5) + np.sin(2 * np.pi * s)


for N in (10, 40, 160, 640):
    q = 1.0 - 1.0 / N
    basis = QBSSBasis(N=N, q=q)
    error = np.max(np.abs(basis.apply(f, t) - f(t)))
    print(f"N = {N:4d}, q = {q:.5f}: sup |S(f) - f| = {error:.4f}")

# With fixed q < 1 the operator does not converge (DESIGN section 5):
for N in (10, 40, 160):
    basis = QBSSBasis(N=N, q=0.9)
    error = np.max(np.abs(basis.apply(f, t) - f(t)))
    print(f"N = {N:4d}, q = 0.9 (fixed): sup |S(f) - f| = {error:.4f}")
