import numpy as np
import scipy.linalg
from numpy_model import numpy_rhs

from ipcjax.control.lqr import linearise, lqr_gain
from ipcjax.model import PlantParams


def test_lqr_gain_matches_scipy_care():
    for plant, q, r in [
        (PlantParams(), (10, 1, 100, 1), 1.0),
        (PlantParams(m=0.42, M=3.0), (1, 2, 3, 4), 0.1),
    ]:
        A, B = (np.asarray(a) for a in linearise(plant))
        P = scipy.linalg.solve_continuous_are(A, B, np.diag(q), np.array([[r]]))
        expected = (B.T @ P / r)[0]
        np.testing.assert_allclose(lqr_gain(plant, q, r), expected, rtol=1e-9)
        closed = A - B @ np.asarray(lqr_gain(plant, q, r))[None, :]
        assert np.all(np.linalg.eigvals(closed).real < 0)


def test_linearisation_matches_hand_derivation():
    p = PlantParams()
    A, B = (np.asarray(a) for a in linearise(p))
    assert np.isclose(A[1, 2], -p.m * p.g / p.M)
    assert np.isclose(A[3, 2], (p.M + p.m) * p.g / (p.L * p.M))
    np.testing.assert_allclose(B.ravel(), [0, 1 / p.M, 0, -1 / (p.L * p.M)])


def test_all_16_entries_of_the_linearisation_match_finite_differences():
    for plant in (PlantParams(), PlantParams(m=0.3, M=2.0, L=0.4, g=9.81)):
        A, B = (np.asarray(a) for a in linearise(plant))
        kw = {"m": plant.m, "M": plant.M, "L": plant.L, "g": plant.g}
        h = 1e-6
        for j in range(4):
            e = np.zeros(4)
            e[j] = h
            col = (numpy_rhs(e, 0.0, 0.0, **kw) - numpy_rhs(-e, 0.0, 0.0, **kw)) / (2 * h)
            np.testing.assert_allclose(A[:, j], col, rtol=1e-7, atol=1e-9)
        b = (numpy_rhs(np.zeros(4), h, 0.0, **kw) - numpy_rhs(np.zeros(4), -h, 0.0, **kw)) / (2 * h)
        np.testing.assert_allclose(B[:, 0], b, rtol=1e-7, atol=1e-9)
