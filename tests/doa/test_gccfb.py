"""GCCFB against a separate NumPy implementation of apkit's gcc_phat_fbanks formula."""

import jax
import numpy as np
import pytest

from jaxssl import doa
from tests.reference import gcc_reference as ref

SMALL = dict(fs=16000, n_mels=12, fmin=100.0, fmax=8000.0, max_lag=8, nperseg=512, hop=256)


def _signals(rng, n_mics, n, shift):
    x = rng.standard_normal((n_mics, n))
    x[1] = np.roll(x[0], shift) + 0.2 * x[1]  # x[1] lags x[0] by `shift` samples
    return x


def test_matches_apkit_reference_small(x64):
    rng = np.random.default_rng(0)
    x = _signals(rng, 3, 4000, 3)
    pairs = np.array([[0, 1], [1, 2], [2, 0]])
    g = np.asarray(doa.gccfb(x, pairs, **SMALL))
    assert g.shape == (3, 12, 17)
    np.testing.assert_allclose(g, ref.gccfb_apkit(x, pairs, **SMALL), rtol=0, atol=1e-12)
    assert 0.0 <= g.min() and g.max() <= 1.0
    # apkit's sign: the pair (0, 1) peaks at d = +3 (x[1] lags x[0]); (1, 0) would be -3
    assert int(np.argmax(g[0].mean(axis=0))) == 8 + 3


def test_matches_apkit_reference_thesis_defaults(x64):
    """Defaults (40 mel bands 100 Hz-8 kHz, 51 lags, window 8192, hop 4096) at 48 kHz."""
    rng = np.random.default_rng(1)
    x = _signals(rng, 2, 24000, -5)
    pairs = np.array([[0, 1]])
    g = np.asarray(doa.gccfb(x, pairs, fs=48000))
    assert g.shape == (1, 40, 51)
    want = ref.gccfb_apkit(x, pairs, fs=48000, n_mels=40, fmin=100.0, fmax=8000.0, max_lag=25,
                           nperseg=8192, hop=4096)
    np.testing.assert_allclose(g, want, rtol=0, atol=1e-12)
    assert int(np.argmax(g[0].mean(axis=0))) == 25 - 5


def test_float32_close_to_reference():
    rng = np.random.default_rng(2)
    x = _signals(rng, 2, 4000, 2).astype(np.float32)
    g = np.asarray(doa.gccfb(x, np.array([[0, 1]]), **SMALL))
    assert g.dtype == np.float32
    np.testing.assert_allclose(g, ref.gccfb_apkit(x, np.array([[0, 1]]), **SMALL), atol=2e-5)


def test_jit_vmap_invariance_and_silence():
    rng = np.random.default_rng(3)
    xs = np.stack([_signals(rng, 3, 2048, s) for s in (1, -2, 4)]).astype(np.float32)
    xs[2] = 0.0  # silence: no correlation anywhere -> 0.5
    pairs = np.array([[0, 1], [0, 2]])
    f = jax.jit(jax.vmap(lambda s: doa.gccfb(s, pairs, **SMALL)))
    batched = np.asarray(f(xs))
    for i in range(3):
        np.testing.assert_allclose(batched[i], np.asarray(doa.gccfb(xs[i], pairs, **SMALL)),
                                   atol=1e-6)
    assert np.array_equal(batched[2], np.full((2, 12, 17), 0.5, np.float32))


@pytest.mark.parametrize("kw,name", [
    (dict(x=np.ones((2, 100))), "x"),  # shorter than nperseg
    (dict(x=np.r_[[np.full(600, np.nan)], np.ones((1, 600))]), "x"),
    (dict(fmax=9000.0), "fmax"),
    (dict(fmin=8000.0), "fmin"),
    (dict(max_lag=512), "max_lag"),
    (dict(fs=0), "fs"),
    (dict(hop=0), "hop"),
    (dict(n_mels=200), "nperseg/n_mels"),
    (dict(pairs=np.array([[0, 5]])), "pairs"),
])
def test_bad_input_raises_naming_argument(kw, name):
    args = dict(SMALL, x=np.ones((2, 600)), pairs=np.array([[0, 1]]))
    args.update(kw)
    x, pairs = args.pop("x"), args.pop("pairs")
    with pytest.raises(ValueError, match=rf"^{name}:"):
        doa.gccfb(x, pairs, **args)
