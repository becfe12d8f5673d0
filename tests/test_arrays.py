"""jaxssl.arrays: geometry vs pyroomacoustics and known answers."""

import numpy as np
import pyroomacoustics as pra
import pytest

from jaxssl.arrays import mic_pairs, uca, ula, uniform_subset


def test_uca_geometry():
    r = 0.09
    xyz = uca(16, r, center=(1.0, 2.0, 0.5))
    assert xyz.shape == (16, 3) and xyz.dtype == np.float64
    d = xyz - np.array([1.0, 2.0, 0.5])
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), r, rtol=0, atol=1e-15)
    np.testing.assert_allclose(d[:, 2], 0.0)
    az = np.arctan2(d[:, 1], d[:, 0])
    assert abs(az[0]) < 1e-15  # mic 0 at azimuth 0
    np.testing.assert_allclose(np.unwrap(az), 2 * np.pi * np.arange(16) / 16, atol=1e-12)  # CCW
    # independent reference: pyroomacoustics (2 x M, same convention)
    ref = pra.circular_2D_array([1.0, 2.0], 16, 0.0, r)
    np.testing.assert_allclose(xyz[:, :2], ref.T, atol=1e-15)


def test_uca_heading_and_2d_center():
    xyz = uca(4, 1.0, center=(0.0, 0.0), heading=np.pi / 2)
    np.testing.assert_allclose(xyz, [[0, 1, 0], [-1, 0, 0], [0, -1, 0], [1, 0, 0]], atol=1e-15)
    ref = pra.circular_2D_array([0.0, 0.0], 6, 0.3, 0.2)
    np.testing.assert_allclose(uca(6, 0.2, heading=0.3)[:, :2], ref.T, atol=1e-15)


def test_ula():
    xyz = ula(3, 0.1, center=(1.0, 0.0, 0.2))
    np.testing.assert_allclose(xyz, [[0.9, 0, 0.2], [1.0, 0, 0.2], [1.1, 0, 0.2]], atol=1e-15)
    xyz = ula(4, 0.05, heading=np.pi / 2)
    np.testing.assert_allclose(xyz[:, 1], [-0.075, -0.025, 0.025, 0.075], atol=1e-15)
    np.testing.assert_allclose(xyz[:, 0], 0.0, atol=1e-15)
    ref = pra.linear_2D_array([0.0, 0.0], 5, 0.7, 0.04)
    np.testing.assert_allclose(ula(5, 0.04, heading=0.7)[:, :2], ref.T, atol=1e-15)


def test_uniform_subset():
    np.testing.assert_array_equal(uniform_subset(16, 4), [0, 4, 8, 12])
    np.testing.assert_array_equal(uniform_subset(16, 2), [0, 8])
    np.testing.assert_array_equal(uniform_subset(16, 8), np.arange(0, 16, 2))
    np.testing.assert_array_equal(uniform_subset(16, 16), np.arange(16))
    assert uniform_subset(16, 4).dtype.kind == "i"
    with pytest.raises(ValueError, match="k"):
        uniform_subset(16, 3)
    with pytest.raises(ValueError, match="k"):
        uniform_subset(4, 8)


def test_mic_pairs():
    p = mic_pairs(4)
    np.testing.assert_array_equal(p, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
    assert mic_pairs(16).shape == (120, 2)
    q = mic_pairs(7)
    assert np.all(q[:, 0] < q[:, 1])
    assert [tuple(r) for r in q] == sorted(tuple(r) for r in q)
    with pytest.raises(ValueError, match="n_mics"):
        mic_pairs(1)


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: uca(0, 0.1), "n_mics"),
        (lambda: uca(4, -0.1), "radius"),
        (lambda: uca(4, 0.1, center=(0, 0, 0, 0)), "center"),
        (lambda: uca(4, 0.1, center=(np.nan, 0, 0)), "center"),
        (lambda: uca(4.0, 0.1), "n_mics"),
        (lambda: ula(4, 0.0), "spacing"),
        (lambda: uca(4, 0.1, heading=np.inf), "heading"),
    ],
)
def test_errors(call, name):
    with pytest.raises(ValueError, match=name):
        call()
