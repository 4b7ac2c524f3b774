import numpy as np
import scipy.linalg

from ipcjax import PlantParams, lqr_gain
from ipcjax.lqr import linearise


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
