"""Independent NumPy transcriptions used as references by the tests."""

import numpy as np


def numpy_rhs(state, u, d, m=0.14, M=1.0, L=0.125, g=9.8):
    """Eq. (1) solved directly with a 2x2 linear solve (independent of affine_terms)."""
    x, xd, th, thd = state
    mass = np.array([[M + m, m * L * np.cos(th)], [m * L * np.cos(th), m * L**2]])
    rhs = np.array([u + d + m * L * thd**2 * np.sin(th), m * g * L * np.sin(th)])
    xdd, thdd = np.linalg.solve(mass, rhs)
    return np.array([xd, xdd, thd, thdd])
