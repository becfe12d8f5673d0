"""find_peaks on the circular grid against pyroomacoustics GridCircle.find_peaks."""

import jax
import numpy as np
import pyroomacoustics as pra
import pytest

from jaxssl import doa

GRID = np.linspace(0.0, 2 * np.pi, 72, endpoint=False)


def _smooth_random(rng, n=72):
    # a few bumps: distinct local maxima, no ties
    x = rng.standard_normal(n)
    k = np.exp(-0.5 * (np.arange(-6, 7) / 2.0) ** 2)
    return np.convolve(np.r_[x[-6:], x, x[:6]], k, mode="valid")


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("k", [1, 2, 3])
def test_matches_pyroomacoustics_grid(seed, k):
    rng = np.random.default_rng(seed)
    x = _smooth_random(rng)
    g = pra.doa.GridCircle(azimuth=GRID)
    g.set_values(x)
    want = sorted(g.find_peaks(k=k).tolist())
    pk = doa.find_peaks(x, GRID, num_src=k)
    assert sorted(np.asarray(pk.index).tolist()) == want
    assert bool(pk.valid.all())
    vals = np.asarray(pk.value)
    assert np.all(np.diff(vals) <= 0)  # strongest first
    np.testing.assert_allclose(np.asarray(pk.azimuth), GRID[np.asarray(pk.index)], atol=1e-6)


def test_wraps_around_and_min_separation():
    az = GRID  # 5° steps

    def bump(center_deg, h):
        d = np.angle(np.exp(1j * (az - np.radians(center_deg))))
        return h * np.exp(-((d / np.radians(6)) ** 2))

    x = bump(355, 3.0) + bump(20, 2.0) + bump(180, 1.0)
    pk = doa.find_peaks(x, az, num_src=1)
    assert int(pk.index[0]) == 71  # next to the wrap point
    both = doa.find_peaks(x, az, num_src=2)
    assert np.degrees(float(both.azimuth[1])) == pytest.approx(20.0)
    # 20° is 25° from 355° on the circle: dropped by a 30° separation
    far = doa.find_peaks(x, az, num_src=2, min_separation=np.radians(30))
    assert np.degrees(float(far.azimuth[1])) == pytest.approx(180.0)
    # a peak at index 0 whose left neighbour is the last grid point
    y = np.zeros(72)
    y[0], y[71], y[1] = 3.0, 1.0, 2.0
    assert int(doa.find_peaks(y, az, num_src=1).index[0]) == 0


def test_fewer_peaks_than_requested_and_flat():
    x = np.cos(GRID)  # one peak at 0
    pk = doa.find_peaks(x, GRID, num_src=3)
    assert np.asarray(pk.valid).tolist() == [True, False, False]
    assert np.asarray(pk.index).tolist() == [0, 0, 0]
    flat = doa.find_peaks(np.ones(72), GRID, num_src=2)
    assert not bool(flat.valid.any())
    assert np.asarray(flat.index).tolist() == [0, 0]


def test_jit_vmap_invariance():
    rng = np.random.default_rng(9)
    xs = np.stack([_smooth_random(rng) for _ in range(4)]).astype(np.float32)
    f = jax.jit(jax.vmap(lambda s: doa.find_peaks(s, GRID, num_src=2, min_separation=0.2)))
    batched = f(xs)
    for i in range(4):
        one = doa.find_peaks(xs[i], GRID, num_src=2, min_separation=0.2)
        assert np.array_equal(np.asarray(batched.index[i]), np.asarray(one.index))
        assert np.array_equal(np.asarray(batched.valid[i]), np.asarray(one.valid))


@pytest.mark.parametrize("call,name", [
    (lambda: doa.find_peaks(np.ones(5), np.ones(6), num_src=1), "azimuths"),
    (lambda: doa.find_peaks(np.ones((2, 5)), np.ones(5), num_src=1), "spectrum"),
    (lambda: doa.find_peaks(np.r_[np.nan, np.ones(4)], np.ones(5), num_src=1), "spectrum"),
    (lambda: doa.find_peaks(np.ones(5), np.ones(5), num_src=0), "num_src"),
    (lambda: doa.find_peaks(np.ones(5), np.ones(5), num_src=6), "num_src"),
    (lambda: doa.find_peaks(np.ones(5), np.ones(5), num_src=1, min_separation=-1), "min_sep"),
])
def test_bad_input(call, name):
    with pytest.raises(ValueError, match=rf"^{name}"):
        call()
