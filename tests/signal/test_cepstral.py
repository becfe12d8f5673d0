"""MFCC / GFCC vs the frame-loop NumPy reference in tests/reference/cepstral_reference.py."""


import jax
import numpy as np
import pytest
import scipy.fft

from jaxssl.signal import dct_matrix, deltas, gfcc, mfcc, power_frames
from tests.reference import cepstral_reference as ref

RNG = np.random.default_rng(3)
FS = 16000


def _signal(n=4000):
    t = np.arange(n) / FS
    return np.sin(2 * np.pi * 440 * t) * (1 + t) + 0.1 * RNG.standard_normal(n)


def test_dct_matrix_matches_scipy():
    m = RNG.standard_normal((26, 5))
    np.testing.assert_allclose(
        dct_matrix(13, 26) @ m, scipy.fft.dct(m, type=2, norm="ortho", axis=0)[:13], atol=1e-12
    )


def test_deltas_formula(x64):
    f = np.array([[0.0, 1.0, 4.0, 9.0, 16.0]])
    np.testing.assert_allclose(np.asarray(deltas(f)), [[0.5, 2.0, 4.0, 6.0, 3.5]])
    np.testing.assert_allclose(np.asarray(deltas(f, order=2)), np.asarray(deltas(deltas(f))))


@pytest.mark.parametrize("n_deltas", [0, 2])
def test_mfcc_matches_reference(x64, n_deltas):
    x = _signal()
    c = mfcc(x, fs=FS, deltas=n_deltas)
    r = ref.mfcc_ref(x, FS, n_deltas=n_deltas)
    assert c.shape == r.shape == (13 * (1 + n_deltas), 1 + (4000 - 400) // 160)
    np.testing.assert_allclose(np.asarray(c), r, rtol=1e-9, atol=1e-9)


def test_mfcc_options_match_reference(x64):
    x = _signal(3001)
    c = mfcc(
        x,
        fs=FS,
        n_mfcc=20,
        n_mels=40,
        nfft=1024,
        win_length=512,
        hop=128,
        preemphasis=0.95,
        fmin=100,
        fmax=7000,
        deltas=1,
    )
    r = ref.mfcc_ref(x, FS, 20, 40, 1024, 512, 128, 0.95, 100, 7000, n_deltas=1)
    np.testing.assert_allclose(np.asarray(c), r, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("compression", ["cube_root", "log"])
def test_gfcc_matches_reference(x64, compression):
    x = _signal()
    g = gfcc(x, fs=FS, compression=compression, deltas=1)
    r = ref.gfcc_ref(x, FS, compression=compression, n_deltas=1)
    assert g.shape == r.shape == (26, 23)
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_allclose(np.asarray(g), r, rtol=1e-9, atol=1e-9)


def test_float32_default_close():
    x = _signal().astype(np.float32)
    c = mfcc(x, fs=FS)
    assert c.dtype == np.float32
    np.testing.assert_allclose(
        np.asarray(c), ref.mfcc_ref(x.astype(np.float64), FS), rtol=1e-3, atol=2e-3
    )


def test_silence_finite():
    for f in (mfcc, gfcc):
        c = np.asarray(f(np.zeros(2000), fs=FS, deltas=2))
        assert np.all(np.isfinite(c))
    # log floor: silence MFCC = DCT of constant log(1e-10) -> only c0 non-zero
    c = np.asarray(mfcc(np.zeros(2000), fs=FS))
    np.testing.assert_allclose(c[0], np.sqrt(26) * np.log(1e-10), rtol=1e-5)
    np.testing.assert_allclose(c[1:], 0, atol=1e-3)


def test_short_input_padded(x64):
    x = _signal(100)
    p = power_frames(x, fs=FS)
    assert p.shape == (257, 1)
    np.testing.assert_allclose(np.asarray(p), ref.power_spectra(x, 400, 160, 512, 0.97), rtol=1e-10)


def test_jit_vmap(x64):
    xs = np.stack([_signal(2000) for _ in range(3)])
    for f in (lambda x: mfcc(x, fs=FS, deltas=1), lambda x: gfcc(x, fs=FS)):
        each = np.stack([np.asarray(f(x)) for x in xs])
        np.testing.assert_allclose(np.asarray(f(xs)), each, atol=1e-10)
        np.testing.assert_allclose(np.asarray(jax.jit(f)(xs[0])), each[0], atol=1e-10)
        np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(f))(xs)), each, atol=1e-10)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(fs=0), "fs"),
        (dict(fs=FS, n_mfcc=30), "n_mfcc"),
        (dict(fs=FS, nfft=256), "nfft"),  # < win_length 400
        (dict(fs=FS, hop=0), "hop"),
        (dict(fs=FS, preemphasis=1.0), "preemphasis"),
        (dict(fs=FS, deltas=3), "deltas"),
        (dict(fs=FS, window=np.ones(10)), "window"),
    ],
)
def test_mfcc_errors(kwargs, name):
    with pytest.raises(ValueError, match=name):
        mfcc(_signal(1000), **kwargs)


def test_gfcc_errors():
    with pytest.raises(ValueError, match="x"):
        gfcc(np.r_[np.zeros(500), np.nan], fs=FS)
    with pytest.raises(ValueError, match="compression"):
        gfcc(_signal(1000), fs=FS, compression="sqrt")
    with pytest.raises(ValueError, match="n_gfcc"):
        gfcc(_signal(1000), fs=FS, n_gfcc=40)
