"""stft vs scipy.signal.stft (x64, <= 1e-10), jit/vmap invariance, errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

from jaxssl.signal import get_window, stft, stft_frequencies

RNG = np.random.default_rng(1)
WIN_ARRAY = RNG.uniform(0.2, 1.0, 48)


@pytest.mark.parametrize(
    "window, nperseg, noverlap, nfft, length",
    [
        ("hann", 64, 32, 64, 1000),
        ("hann", 64, None, None, 1000),
        ("hamming", 60, 17, 128, 777),  # hop doesn't divide nperseg: gather path
        (("tukey", 0.25), 256, 224, 1024, 2401),  # the thesis setting
        (WIN_ARRAY, 48, 40, 100, 333),  # array window, odd nfft
        ("blackman", 31, 10, 63, 101),  # odd nperseg / nfft
    ],
)
def test_matches_scipy(x64, window, nperseg, noverlap, nfft, length):
    x = RNG.standard_normal(length)
    _, _, ref = scipy.signal.stft(x, window=window, nperseg=nperseg, noverlap=noverlap, nfft=nfft)
    z = stft(x, nperseg=nperseg, noverlap=noverlap, nfft=nfft, window=window)
    assert z.dtype == jnp.complex128
    assert z.shape == ref.shape
    np.testing.assert_allclose(np.asarray(z), ref, rtol=0, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("boundary, padded", [(None, False), (None, True), ("zeros", False)])
def test_boundary_padding_options(x64, boundary, padded):
    x = RNG.standard_normal(509)
    _, _, ref = scipy.signal.stft(
        x, nperseg=64, noverlap=48, nfft=96, boundary=boundary, padded=padded
    )
    z = stft(x, nperseg=64, noverlap=48, nfft=96, boundary=boundary, padded=padded)
    np.testing.assert_allclose(np.asarray(z), ref, rtol=0, atol=1e-12)


def test_leading_axes_and_float32(x64):
    x = RNG.standard_normal((2, 3, 500))
    _, _, ref = scipy.signal.stft(x, nperseg=64, noverlap=32, nfft=128)
    z = stft(x, nperseg=64, noverlap=32, nfft=128)
    assert z.shape == ref.shape == (2, 3, 65, 17)
    np.testing.assert_allclose(np.asarray(z), ref, rtol=0, atol=1e-12)
    z32 = stft(x.astype(np.float32), nperseg=64, noverlap=32, nfft=128)
    assert z32.dtype == jnp.complex64
    np.testing.assert_allclose(np.asarray(z32), ref, rtol=0, atol=1e-5)


def test_default_dtype_float32():
    x = RNG.standard_normal(300).astype(np.float32)
    z = stft(x, nperseg=64, noverlap=32)
    assert z.dtype == jnp.complex64
    _, _, ref = scipy.signal.stft(x.astype(np.float64), nperseg=64, noverlap=32)
    np.testing.assert_allclose(np.asarray(z), ref, atol=1e-5)


def test_jit_vmap_invariance(x64):
    xs = RNG.standard_normal((3, 400))
    f = lambda x: stft(x, nperseg=64, noverlap=48, nfft=128, window=("tukey", 0.25))  # noqa: E731
    direct = np.asarray(f(xs))
    np.testing.assert_allclose(np.asarray(jax.jit(f)(xs)), direct, atol=1e-13)
    np.testing.assert_allclose(np.asarray(jax.vmap(f)(xs)), direct, atol=1e-13)
    np.testing.assert_allclose(
        np.asarray(jax.jit(jax.vmap(f))(xs))[1], np.asarray(f(xs[1])), atol=1e-13
    )


def test_traced_array_window(x64):
    x = RNG.standard_normal(300)
    w = scipy.signal.get_window("hann", 64)
    g = jax.jit(lambda x, w: stft(x, nperseg=64, noverlap=32, window=w))
    _, _, ref = scipy.signal.stft(x, nperseg=64, noverlap=32)
    np.testing.assert_allclose(np.asarray(g(x, jnp.asarray(w))), ref, atol=1e-12)


def test_frequencies_and_window():
    np.testing.assert_allclose(
        stft_frequencies(1024, 48000),
        scipy.signal.stft(np.zeros(2000), fs=48000, nperseg=256, nfft=1024)[0],
    )
    w, n = get_window(("tukey", 0.25), 256)
    assert n == 256
    np.testing.assert_allclose(w, scipy.signal.get_window(("tukey", 0.25), 256))


@pytest.mark.parametrize(
    "kwargs, x, name",
    [
        (dict(nperseg=64, noverlap=64), np.zeros(200), "noverlap"),
        (dict(nperseg=64, noverlap=70), np.zeros(200), "noverlap"),
        (dict(nperseg=64, nfft=32), np.zeros(200), "nfft"),
        (dict(nperseg=0), np.zeros(200), "nperseg"),
        (dict(nperseg=64), np.zeros(20), "x"),
        (dict(nperseg=64), np.array(1.0), "x"),
        (dict(nperseg=64), np.zeros(200, complex), "x"),
        (dict(nperseg=64), np.r_[np.zeros(100), np.nan, np.zeros(99)], "x"),
        (dict(nperseg=64, window="nonsense"), np.zeros(200), "window"),
        (dict(nperseg=64, window=np.ones(32)), np.zeros(200), "window"),
        (dict(nperseg=64, window=np.ones((8, 8))), np.zeros(200), "window"),
        (dict(nperseg=64, boundary="even"), np.zeros(200), "boundary"),
    ],
)
def test_errors(kwargs, x, name):
    with pytest.raises(ValueError, match=name):
        stft(x, **kwargs)
