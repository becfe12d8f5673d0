"""audio_slam bearings use only the mic pairs with a valid GCC-PHAT delay
(``tdoa(..., with_valid=True)``): a silent (dead) mic's pairs are dropped, all silent
gives NaN, and a pool of poses skips silent excerpts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl import arrays, doa
from jaxssl.experiments import audio_slam as sl
from jaxssl.experiments.audio_slam.bearings import MAX_MISSES

FS, MAX_LAG, INTERP = 16000, 6, 8


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _far_field(az, n_mics=6, radius=0.0463, n=4000, seed=0):
    """Mic signals of a far-field white source at azimuth ``az`` (fractional delays by a
    frequency-domain shift), and the mic positions relative to the array centre."""
    mic = arrays.uca(n_mics, radius)[:, :2]
    s = np.random.default_rng(seed).standard_normal(n)
    delay = -(mic @ np.array([np.cos(az), np.sin(az)])) / 343.0  # a mic nearer hears earlier
    f = np.fft.rfftfreq(n, 1 / FS)
    x = np.fft.irfft(np.fft.rfft(s)[None] * np.exp(-2j * np.pi * f[None] * delay[:, None]), n)
    return x.astype(np.float32), mic.astype(np.float32)


def _bearing(x, mic, pairs, **kw):
    return sl.array_bearing(jnp.asarray(x), jnp.asarray(mic), jnp.asarray(pairs), fs=FS,
                            max_lag=MAX_LAG, interp=INTERP, **kw)


@pytest.mark.parametrize("az,dead", [(0.4, (2,)), (2.2, (2, 3)), (-1.3, (0, 2, 4))])
def test_dead_mic_pairs_are_dropped(az, dead):
    x, mic = _far_field(az)
    pairs = arrays.mic_pairs(6)
    x[list(dead)] = 0.0  # dead mics: their pairs' delays are tau = 0 with valid False
    est, taus, valid = _bearing(x, mic, pairs, with_valid=True)
    gone = np.any(np.isin(pairs, dead), axis=1)
    np.testing.assert_array_equal(np.asarray(valid), ~gone)
    np.testing.assert_array_equal(np.asarray(taus)[gone], 0.0)
    for (i, j), t, ok in zip(pairs, np.asarray(taus), np.asarray(valid), strict=True):
        ref, ref_ok = doa.tdoa(x[i], x[j], fs=FS, max_lag=MAX_LAG, interp=INTERP,
                               with_valid=True)  # the flags are tdoa's own
        assert bool(ref_ok) == bool(ok) and float(ref) == pytest.approx(float(t), abs=1e-9)
    # the same as the bearing of the live pairs alone (a known answer: the dead mics absent)
    alone, _ = _bearing(x, mic, pairs[~gone])
    assert float(est) == pytest.approx(float(alone), abs=1e-5)
    assert abs(_wrap(float(est) - az)) < np.deg2rad(2.0)


def _numpy_bearing(taus, valid, mic, pairs, c=343.0):
    """The bearing of the valid pairs, written out as a plain loop (the reference): each
    valid pair's two candidates; the one whose predicted delays fit the valid pairs best;
    each valid pair's candidate nearest to it; their circular median."""
    use = [k for k in range(len(pairs)) if valid[k]]
    axes = {k: mic[pairs[k][1]].astype(float) - mic[pairs[k][0]] for k in use}
    cands = {}
    for k in use:
        alpha = np.arctan2(axes[k][1], axes[k][0])
        off = np.arccos(np.clip(c * taus[k] / np.hypot(*axes[k]), -1.0, 1.0))
        cands[k] = (alpha + off, alpha - off)

    def misfit(a):
        total = 0.0
        for k in use:
            total += ((np.cos(a) * axes[k][0] + np.sin(a) * axes[k][1]) / c - taus[k]) ** 2
        return total

    first = [cands[k][0] for k in use] + [cands[k][1] for k in use]  # the kernel's order
    best = min(first, key=misfit)
    dev = []
    for k in use:
        p, m = cands[k]
        dev.append(_wrap((p if abs(_wrap(p - best)) <= abs(_wrap(m - best)) else m) - best))
    return _wrap(best + np.median(dev))


@pytest.mark.parametrize("az", [0.4, 2.2, -1.3])
def test_bearing_is_the_valid_pairs_reference_and_the_silent_pairs_would_bias_it(az):
    x, mic = _far_field(az)
    pairs = arrays.mic_pairs(6)
    x[[2, 3]] = 0.0  # 9 of the 15 pairs silent
    est, taus, valid = _bearing(x, mic, pairs, with_valid=True)
    taus, valid = np.asarray(taus, float), np.asarray(valid)
    assert valid.sum() == 6
    assert float(est) == pytest.approx(_numpy_bearing(taus, valid, mic, pairs), abs=1e-4)
    assert abs(_wrap(float(est) - az)) < np.deg2rad(2.0)
    used = _numpy_bearing(taus, np.ones_like(valid), mic, pairs)  # their tau = 0 taken in
    assert abs(_wrap(used - az)) > np.deg2rad(10.0)


def test_all_silent_is_nan_and_jit_vmap_agree():
    x, mic = _far_field(1.0)
    pairs = arrays.mic_pairs(6)
    est, taus, valid = _bearing(np.zeros_like(x), mic, pairs, with_valid=True)
    assert np.isnan(float(est)) and not np.any(np.asarray(valid))
    np.testing.assert_array_equal(np.asarray(taus), 0.0)
    batch = np.stack([x, np.zeros_like(x), x * np.where(np.arange(6) == 4, 0, 1)[:, None]
                      .astype(np.float32)])
    f = jax.vmap(lambda b: sl.array_bearing(b, jnp.asarray(mic), jnp.asarray(pairs), fs=FS,
                                            max_lag=MAX_LAG, interp=INTERP, with_valid=True))
    est_b, _, valid_b = f(jnp.asarray(batch))
    for k in range(3):
        e1, _, v1 = _bearing(batch[k], mic, pairs, with_valid=True)
        np.testing.assert_array_equal(np.asarray(valid_b[k]), np.asarray(v1))
        np.testing.assert_allclose(float(est_b[k]), float(e1), atol=1e-5, equal_nan=True)


def test_pool_skips_silent_excerpts_and_refuses_all_silent_speech():
    cfg = sl.ArrayConfig(ism_order=1, clip_s=0.1)
    talk = _far_field(0.0, n=8000)[0][0].astype(float)
    pool = sl.render_bearing_pool(3, 3, (5.0, 4.0), [np.zeros(4000), talk], cfg)
    assert pool.error.shape == (3,) and np.all(np.isfinite(pool.error))
    assert np.all(np.abs(pool.error) < np.deg2rad(30))
    with pytest.raises(ValueError, match=rf"speech: {MAX_MISSES} rendered poses in a row"):
        sl.render_bearing_pool(0, 2, (5.0, 4.0), [np.zeros(4000)], cfg)
