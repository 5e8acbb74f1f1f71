"""Distance statistics and the Cramér-Rao prediction formula."""

from __future__ import annotations

import numpy as np

from calib.analysis.accuracy import distance_stats, expected_norm


def test_expected_norm_monte_carlo():
    """E||x|| for 2-D Gaussians (round, elongated, degenerate) matches 10^6 samples to 0.3%."""
    rng = np.random.default_rng(0)
    for S in (np.eye(2), np.diag([4.0, 0.25]), np.array([[2.0, 1.2], [1.2, 1.0]]), np.diag([1.0, 0.0])):
        x = rng.multivariate_normal(np.zeros(2), S, size=1_000_000)
        mc = np.linalg.norm(x, axis=1).mean()
        assert abs(expected_norm(S) / mc - 1) < 3e-3


def test_distance_stats():
    """Mean, std and max per beam over poses, by hand."""
    a = np.zeros((3, 2, 2))
    b = np.array([[[3, 4], [0, 1]], [[0, 0], [0, 2]], [[6, 8], [0, 3]]], dtype=float)
    s = distance_stats(a, b, ("l1", "l2"))
    np.testing.assert_allclose(s.mean, [5.0, 2.0])
    np.testing.assert_allclose(s.max, [10.0, 3.0])
    np.testing.assert_allclose(s.std, [np.std([5, 0, 10]), np.std([1, 2, 3])])
    assert s.as_dict(1.0)["l1"]["mean"] == 5.0
