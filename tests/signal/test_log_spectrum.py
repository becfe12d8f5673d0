"""log_spectrum vs the NumPy/scipy thesis recipe in tests/reference/thesis_spectrum.py."""


import jax
import numpy as np
import pytest
import scipy.signal

from jaxssl.signal import SPECTRUM_PRESETS, SpectrumPreset, log_spectrum
from tests.reference import thesis_spectrum as ref

RNG = np.random.default_rng(7)


def _speechlike(n, fs):
    """Noise bursts through a resonance, with a slow envelope (some silent stretches)."""
    t = np.arange(n) / fs
    env = np.clip(np.sin(2 * np.pi * 3.0 * t), 0, None)
    b, a = scipy.signal.iirpeak(1200.0, 5.0, fs=fs)
    return 0.3 * env * scipy.signal.lfilter(
        b, a, RNG.standard_normal(n)
    ) + 1e-3 * RNG.standard_normal(n)


def test_min_samples_matches_scipy():
    p = SPECTRUM_PRESETS["thesis"]
    assert p.min_samples == ref.MIN_SAMPLES
    for n, frames in [(ref.MIN_SAMPLES - 1, 254), (ref.MIN_SAMPLES, 255)]:
        _, _, z = scipy.signal.stft(
            np.ones(n), window=("tukey", 0.25), nperseg=256, noverlap=224, nfft=1024
        )
        assert z.shape == (513, frames)
    assert p.n_samples(48000) == 24000 and p.n_samples(16000) == ref.MIN_SAMPLES


@pytest.mark.parametrize(
    "fs, n", [(48000, 30000), (48000, 24000), (16000, 12000), (16000, 5000), (48000, 100)]
)
def test_matches_reference(x64, fs, n):
    x = _speechlike(n, fs)
    s = log_spectrum(x, fs=fs)
    r = ref.thesis_spectrum(x, fs=fs)
    assert s.shape == r.shape == (255, 255)
    assert s.dtype == np.float64
    np.testing.assert_allclose(np.asarray(s), r, rtol=0, atol=1e-6)
    assert float(s.min()) == pytest.approx(0.0, abs=1e-12)
    assert float(s.max()) == pytest.approx(1.0)


def test_float32_close_to_reference():
    x = _speechlike(24000, 48000).astype(np.float32)
    s = log_spectrum(x, fs=48000)
    assert s.dtype == np.float32
    r = ref.thesis_spectrum(x.astype(np.float64), fs=48000)
    np.testing.assert_allclose(np.asarray(s), r, atol=2e-3)
    assert np.mean(np.abs(np.asarray(s) - r)) < 1e-4


def test_gain_invariance(x64):
    x = _speechlike(24000, 48000)
    np.testing.assert_allclose(
        np.asarray(log_spectrum(1e-3 * x, fs=48000)),
        np.asarray(log_spectrum(x, fs=48000)),
        atol=1e-9,
    )


@pytest.mark.parametrize(
    "x", [np.zeros(24000), np.full(24000, 0.25), np.zeros(10), np.zeros(24000, np.int16)]
)
def test_silence_and_constant_give_zeros(x):
    s = np.asarray(log_spectrum(x, fs=48000))
    assert s.shape == (255, 255)
    assert np.all(s == 0.0)
    np.testing.assert_array_equal(ref.thesis_spectrum(x, fs=48000), s)


def test_leading_axes_jit_vmap(x64):
    xs = np.stack([_speechlike(9000, 48000) for _ in range(3)])
    xs[1] = 0.0
    f = lambda x: log_spectrum(x, fs=48000)  # noqa: E731
    each = np.stack([np.asarray(f(x)) for x in xs])
    np.testing.assert_allclose(np.asarray(f(xs)), each, atol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.vmap(f)(xs)), each, atol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(f))(xs)), each, atol=1e-12)
    assert np.all(each[1] == 0)
    np.testing.assert_allclose(each[0], ref.thesis_spectrum(xs[0]), atol=1e-6)


def test_custom_preset(x64):
    p = SpectrumPreset(
        window="hann", nperseg=128, noverlap=64, nfft=256, duration_s=0.2, n_freq=100, n_frames=50
    )
    x = _speechlike(4000, 16000)
    s = np.asarray(log_spectrum(x, fs=16000, preset=p))
    assert s.shape == (100, 50)
    _, _, z = scipy.signal.stft(x[:3200], window="hann", nperseg=128, noverlap=64, nfft=256)
    m = np.abs(z)[:100, :50]
    lg = np.log10(np.maximum(m, 1e-8 * m.max()))
    np.testing.assert_allclose(s, (lg - lg.min()) / (lg.max() - lg.min()), atol=1e-9)


@pytest.mark.parametrize(
    "x, kwargs, name",
    [
        (np.r_[np.zeros(100), np.nan], dict(fs=48000), "x"),
        (np.r_[np.zeros(100), np.inf], dict(fs=48000), "x"),
        (np.zeros(100), dict(fs=0), "fs"),
        (np.zeros(100), dict(fs=-16000), "fs"),
        (np.zeros(100), dict(fs=48000, preset="nope"), "preset"),
        (np.array(1.0), dict(fs=48000), "x"),
        (np.zeros(100, complex), dict(fs=48000), "x"),
    ],
)
def test_errors(x, kwargs, name):
    with pytest.raises(ValueError, match=name):
        log_spectrum(x, **kwargs)


def test_preset_validation():
    with pytest.raises(ValueError, match="noverlap"):
        SpectrumPreset(noverlap=256)
    with pytest.raises(ValueError, match="n_freq"):
        SpectrumPreset(n_freq=600)
    with pytest.raises(ValueError, match="window"):
        SpectrumPreset(window=[1.0] * 256)
