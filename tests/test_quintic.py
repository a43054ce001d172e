"""The one quintic Hermite (wavesync_motion.gestures.quintic): boundary values, shapes, the difference form."""
from __future__ import annotations

import numpy as np
import pytest

from wavesync_motion.gestures import quintic

pytestmark = pytest.mark.numerics


def test_matches_position_velocity_acceleration_at_both_ends_for_many_durations():
    rng = np.random.default_rng(0)
    p0, v0, a0, p1, v1, a1 = rng.normal(size=(6, 7))
    Ts = np.array([0.05, 0.3, 2.0, 9.0])
    c = quintic.coefficients(p0, v0, a0, p1, v1, a1, Ts)
    assert c.shape == (4, 6, 7)
    for T, ck in zip(Ts, c):
        x = quintic.evaluate(ck, np.array([0.0, 1.0]), T)                  # (2, 3, 7)
        np.testing.assert_allclose(x[:, 0], [p0, p1], atol=1e-12)
        np.testing.assert_allclose(x[:, 1], [v0, v1], atol=1e-10)
        np.testing.assert_allclose(x[:, 2], [a0, a1], atol=1e-8)
        np.testing.assert_array_equal(ck, quintic.coefficients(p0, v0, a0, p1, v1, a1, T))


def test_rest_to_rest_is_minimum_jerk_and_derivatives_are_consistent():
    p0, p1, z, T = np.array([0.2, -1.0]), np.array([1.1, 0.5]), np.zeros(2), 0.8
    c = quintic.coefficients(p0, z, z, p1, z, z, T)
    u = np.linspace(0.0, 1.0, 4001)
    x = quintic.evaluate(c, u, T)
    np.testing.assert_allclose(x[:, 0], p0 + (p1 - p0) * (10 * u**3 - 15 * u**4 + 6 * u**5)[:, None], atol=1e-13)
    t = u * T
    np.testing.assert_allclose(np.gradient(x[:, 0], t, axis=0)[2:-2], x[2:-2, 1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(x[:, 1], t, axis=0)[2:-2], x[2:-2, 2], atol=1e-4)
    np.testing.assert_array_equal(quintic.evaluate(c, u, T, order=0)[:, 0], x[:, 0])


def test_per_interval_coefficients_evaluate_like_single_ones():
    rng = np.random.default_rng(1)
    c = rng.normal(size=(5, 6, 3))
    u = rng.uniform(size=5)
    x = quintic.evaluate(c, u, 0.1)
    for k in range(5):
        np.testing.assert_allclose(x[k], quintic.evaluate(c[k], u[k:k + 1], 0.1)[0], rtol=1e-14, atol=1e-14)


def test_difference_form_keeps_accelerations_of_large_positions():
    """Coefficients from p1 - p0: a position of 1e6 costs the accelerations no digits even
    on a 1 ms interval (from p1 itself they are off by ~2e-2 rad/s^2)."""
    p0 = np.full(3, 1e6)
    p1 = p0 + np.array([1e-6, -2e-6, 0.0])
    v0, v1 = np.array([1e-3, 0.0, -1e-3]), np.zeros(3)
    a0, a1 = np.array([0.5, -0.2, 0.1]), np.array([-0.3, 0.0, 0.4])
    T = 1e-3
    x = quintic.evaluate(quintic.coefficients(p0, v0, a0, p1, v1, a1, T), np.array([0.0, 1.0]), T)
    np.testing.assert_allclose(x[:, 2], [a0, a1], atol=1e-9)


def test_the_matrix_is_the_hermite_basis():
    """Column j of HERMITE5 is the quintic whose node j is 1 and the others 0."""
    u = np.array([0.0, 1.0])
    for j in range(6):
        nodes = np.zeros(6)
        nodes[j] = 1.0
        c = quintic.HERMITE5[:, j:j + 1]
        x = quintic.evaluate(c, u, 1.0)[:, :, 0]                           # (2 ends, 3 orders)
        expected = np.array([[nodes[0], nodes[1], nodes[2]],
                             [nodes[0] + nodes[3], nodes[4], nodes[5]]])
        np.testing.assert_allclose(x, expected, atol=1e-14)
