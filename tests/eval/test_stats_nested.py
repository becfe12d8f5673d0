"""nested_bootstrap_ci (auto-encoders -> [layouts ->] orderings) against a plain NumPy loop."""

import itertools

import numpy as np
import pytest

from jaxssl.eval.stats import bootstrap_ci, hierarchical_bootstrap_ci, nested_bootstrap_ci


def _loop_nested(values, levels, n_boot, seed, level=0.95):
    """Reference: the same draws (level by level, as documented), then each replicate's mean
    by walking every drawn path with Python loops."""
    v = np.asarray(values, np.float64)
    sizes = v.shape[:levels]
    rng = np.random.default_rng(seed)
    draws, shape = [], (n_boot,)
    for n_j in sizes:
        d = rng.integers(0, n_j, size=shape + (n_j,))
        draws.append(d)
        shape = shape + (n_j,)
    reps = []
    for b in range(n_boot):
        num = np.zeros(v.shape[levels:])
        den = np.zeros(v.shape[levels:])
        # every slot of every level: slot tuple (s_1, ..., s_L) -> drawn units along the path
        for slots in itertools.product(*(range(n) for n in sizes)):
            path = tuple(int(draws[j][(b,) + slots[:j + 1]]) for j in range(levels))
            x = v[path]
            ok = np.isfinite(x)
            num += np.where(ok, x, 0.0)
            den += ok
        with np.errstate(invalid="ignore"):
            reps.append(num / den)
    reps = np.asarray(reps)
    a = (1 - level) / 2
    return np.nanquantile(reps, a, axis=0), np.nanquantile(reps, 1 - a, axis=0)


@pytest.mark.parametrize("shape,levels", [((3, 4, 5), 2), ((2, 3, 4, 2), 3), ((6, 3), 1)])
def test_matches_plain_loop(shape, levels):
    rng = np.random.default_rng(0)
    v = rng.random(shape)
    v.reshape(-1)[3] = np.nan  # a padding entry: ignored by both
    got = nested_bootstrap_ci(v, levels=levels, n_boot=60, seed=7)
    lo, hi = _loop_nested(v, levels, 60, 7)
    np.testing.assert_allclose(got.low, lo, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.high, hi, rtol=1e-12, atol=1e-12)
    pooled = np.nanmean(v.reshape((-1,) + v.shape[levels:]), axis=0)
    np.testing.assert_allclose(got.mean, pooled, rtol=1e-12)
    assert np.array_equal(got.n, np.isfinite(v).reshape((-1,) + v.shape[levels:]).sum(0))


def test_one_and_two_levels_equal_the_existing_functions():
    rng = np.random.default_rng(1)
    v = rng.random((4, 9, 6))
    for a, b in zip(nested_bootstrap_ci(v, levels=2, n_boot=200, seed=5),
                    hierarchical_bootstrap_ci(v, n_boot=200, seed=5), strict=True):
        assert np.array_equal(a, b)
    for a, b in zip(nested_bootstrap_ci(v[0], levels=1, n_boot=200, seed=5),
                    bootstrap_ci(v[0], n_boot=200, seed=5), strict=True):
        assert np.array_equal(a, b)


def test_outer_level_spread_widens_the_interval():
    """Auto-encoders that differ by a few points: resampling them (then orderings) gives a
    wider interval than resampling the pooled orderings alone, and it covers the spread of the
    auto-encoder means' mean."""
    rng = np.random.default_rng(2)
    k, o = 5, 40
    ae_effect = np.array([-0.04, -0.02, 0.0, 0.02, 0.04])
    v = 0.8 + ae_effect[:, None] + 0.05 * rng.standard_normal((k, o))
    nested = nested_bootstrap_ci(v, levels=2, n_boot=2000, seed=0)
    flat = bootstrap_ci(v.reshape(-1), n_boot=2000, seed=0)
    assert (nested.high - nested.low) > 2.0 * (flat.high - flat.low)
    assert nested.low < 0.8 < nested.high


def test_bad_levels_raise():
    v = np.zeros((2, 3))
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="levels"):
            nested_bootstrap_ci(v, levels=bad)
    with pytest.raises(ValueError, match="leading resampling axes"):
        nested_bootstrap_ci(v, levels=3)
