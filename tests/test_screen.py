"""Beam-screen intersection (eq. 9), Jac2 (eq. 12) and measurability."""

from __future__ import annotations

import numpy as np

from calib.measurements.screen import BEHIND, GRAZING, OK, OUTSIDE, Screen, classify, intersect, jac2


def _beam(rng):
    p = np.array([-1.0, 0.0, 0.0]) + rng.normal(0, 0.2, 3)
    z = np.array([1.0, 0.0, 0.0]) + rng.normal(0, 0.3, 3)
    return p, z / np.linalg.norm(z)


def test_intersection_on_plane(rng):
    """The spot lies on x = 0 along the beam: p + k z with k > 0 in front."""
    p, z = _beam(rng)
    k, s = intersect(p, z)
    np.testing.assert_allclose(p + k * z, [0.0, *s], atol=1e-14)
    assert k > 0


def test_jac2_finite_differences(rng):
    """Jac2 maps a twist (v, w) in the screen frame to the spot velocity, as finite differences say."""
    for _ in range(5):
        p, z = _beam(rng)
        J = jac2(p, z)
        h = 1e-7
        J_fd = np.zeros((2, 6))
        for i in range(6):
            twist = np.zeros(6)
            twist[i] = h
            def moved(t):
                w = t[3:]
                theta = np.linalg.norm(w)
                K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
                R = np.eye(3) + K + K @ K / 2 if theta < 1e-12 else np.eye(3) + np.sin(theta) / theta * K + (1 - np.cos(theta)) / theta**2 * K @ K
                return intersect(p + t[:3], R @ z)[1]
            J_fd[:, i] = (moved(twist) - moved(-twist)) / (2 * h)
        np.testing.assert_allclose(J, J_fd, atol=1e-6 * np.abs(J_fd).max())


def test_classify_codes():
    """Behind, grazing and outside beams get their own code; a good beam is OK."""
    screen = Screen(np.eye(4), center=np.zeros(2), size=np.array([2.0, 2.0]), max_incidence=np.deg2rad(60))
    p = np.array([[-1.0, 0, 0]] * 4)
    z = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0.3, 0.0, np.sqrt(1 - 0.09)], [0.6, 0.8, 0.0]])
    p[3] = [-1.0, 0.5, 0.0]  # 0.5 + 0.8/0.6 = 1.83 > 1: outside the 2 m wide screen
    assert classify(p, z, screen).tolist() == [OK, BEHIND, GRAZING, OUTSIDE]


def test_parallel_beam_finite():
    """A beam parallel to the screen gives finite (flagged) numbers, never inf or NaN."""
    p = np.array([-1.0, 0.0, 0.0])
    z = np.array([0.0, 1.0, 0.0])
    k, s = intersect(p, z)
    assert np.isfinite(k) and np.all(np.isfinite(s)) and np.all(np.isfinite(jac2(p, z)))
