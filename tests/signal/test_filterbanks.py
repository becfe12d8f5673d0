"""mel and gammatone filterbanks vs NumPy loops and the ERB formula."""

import math

import numpy as np
import pytest

from jaxssl.signal import (
    erb,
    erb_number_to_hz,
    erb_space,
    gammatone_filterbank,
    hz_to_erb_number,
    hz_to_mel,
    mel_filterbank,
    mel_to_hz,
)


def _mel_loop(n_mels, n_fft, fs, fmin, fmax, normalize):
    """Scalar loop straight from the definition (apkit-style triangles)."""
    mel = lambda f: 1125.0 * math.log(1.0 + f / 700.0)  # noqa: E731
    imel = lambda m: 700.0 * (math.exp(m / 1125.0) - 1.0)  # noqa: E731
    m0, m1 = mel(fmin), mel(fmax)
    edges = [imel(m0 + (m1 - m0) * i / (n_mels + 1)) for i in range(n_mels + 2)]
    w = np.zeros((n_mels, n_fft // 2 + 1))
    for b in range(n_mels):
        lo, mid, hi = edges[b], edges[b + 1], edges[b + 2]
        for k in range(n_fft // 2 + 1):
            f = k * fs / n_fft
            if lo < f <= mid:
                w[b, k] = (f - lo) / (mid - lo)
            elif mid < f < hi:
                w[b, k] = (hi - f) / (hi - mid)
        if normalize == "sum":
            w[b] /= w[b].sum()
        elif normalize == "slaney":
            w[b] *= 2.0 / (hi - lo)
    return w


@pytest.mark.parametrize(
    "n_mels, n_fft, fs, fmin, fmax, normalize",
    [
        (40, 8192, 48000, 100, 8000, "sum"),  # GCCFB (He et al. 2018)
        (26, 512, 16000, 0, None, "sum"),
        (26, 512, 16000, 0, 8000, None),
        (20, 400, 16000, 300, 7000, "slaney"),
    ],
)
def test_mel_matches_loop(n_mels, n_fft, fs, fmin, fmax, normalize):
    w = mel_filterbank(n_mels, n_fft, fs, fmin, fmax, normalize=normalize)
    ref = _mel_loop(n_mels, n_fft, fs, fmin, fs / 2 if fmax is None else fmax, normalize)
    assert w.shape == (n_mels, n_fft // 2 + 1) and w.dtype == np.float64
    np.testing.assert_allclose(w, ref, rtol=1e-12, atol=1e-14)
    assert np.all(w >= 0)
    if normalize == "sum":
        np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-12)


def test_mel_scale():
    assert hz_to_mel(700.0) == pytest.approx(1125.0 * math.log(2.0))
    f = np.array([0.0, 100.0, 1000.0, 8000.0])
    np.testing.assert_allclose(mel_to_hz(hz_to_mel(f)), f, atol=1e-9)


def test_mel_peaks_at_centres():
    fs, n_fft = 16000, 4096
    w = mel_filterbank(10, n_fft, fs, 0, 8000, normalize=None)
    centres = mel_to_hz(np.linspace(hz_to_mel(0), hz_to_mel(8000), 12))[1:-1]
    peak_hz = np.argmax(w, axis=1) * fs / n_fft
    np.testing.assert_allclose(peak_hz, centres, atol=fs / n_fft)
    np.testing.assert_allclose(w.max(axis=1), 1.0, atol=0.01)


@pytest.mark.parametrize(
    "args, name",
    [
        ((0, 512, 16000), "n_mels"),
        ((10, 512, -1.0), "fs"),
        ((10, 512, 16000, 100, 9000), "fmax"),
        ((10, 512, 16000, 5000, 4000), "fmin"),
        ((200, 64, 16000), "n_fft"),  # bands narrower than a bin
    ],
)
def test_mel_errors(args, name):
    with pytest.raises(ValueError, match=name):
        mel_filterbank(*args)
    with pytest.raises(ValueError, match="normalize"):
        mel_filterbank(10, 512, 16000, normalize="area")


def test_erb_scale():
    np.testing.assert_allclose(erb(1000.0), 24.7 + 108.0)
    f = np.array([50.0, 1000.0, 7000.0])
    np.testing.assert_allclose(erb_number_to_hz(hz_to_erb_number(f)), f, rtol=1e-12)
    c = erb_space(8, 100.0, 6000.0)
    assert c[0] == pytest.approx(100.0) and c[-1] == pytest.approx(6000.0)
    np.testing.assert_allclose(np.diff(hz_to_erb_number(c)), np.diff(hz_to_erb_number(c))[0])


def test_gammatone_peak_and_bandwidth():
    fs, n_fft = 16000, 1 << 16  # fine grid: 0.24 Hz bins
    h = gammatone_filterbank(6, n_fft, fs, 200.0, 6000.0)
    freqs = np.arange(n_fft // 2 + 1) * fs / n_fft
    fc = erb_space(6, 200.0, 6000.0)
    df = fs / n_fft
    # centre-frequency peak, unit gain
    np.testing.assert_allclose(freqs[np.argmax(h, axis=1)], fc, atol=df)
    np.testing.assert_allclose(h.max(axis=1), 1.0, atol=1e-5)  # grid offset
    for i, f0 in enumerate(fc):
        b = 1.019 * (24.7 + 0.108 * f0)
        # -3 dB (half power) bandwidth of an order-4 gammatone: 2 b sqrt(2^(1/4) - 1)
        above = freqs[h[i] ** 2 >= 0.5]
        bw3 = above[-1] - above[0]
        assert bw3 == pytest.approx(2 * b * math.sqrt(2**0.25 - 1), abs=2 * df)
        # equivalent rectangular bandwidth of |H|^2 equals ERB(fc) (Patterson's 1.019)
        erb_num = np.sum(h[i] ** 2) * df
        assert erb_num == pytest.approx(24.7 + 0.108 * f0, rel=2e-3)


def test_gammatone_order_and_norm():
    h2 = gammatone_filterbank(4, 1024, 16000, 100, 4000, order=2)
    h4 = gammatone_filterbank(4, 1024, 16000, 100, 4000, order=4)
    np.testing.assert_allclose(h4, h2**2, rtol=1e-12)  # (1+u^2)^(-n/2)
    hs = gammatone_filterbank(4, 1024, 16000, 100, 4000, normalize="sum")
    np.testing.assert_allclose(hs.sum(axis=1), 1.0)
    with pytest.raises(ValueError, match="order"):
        gammatone_filterbank(4, 1024, 16000, order=0)
    with pytest.raises(ValueError, match="fmax"):
        gammatone_filterbank(4, 1024, 16000, 100, 9000)


def test_gammatone_matches_impulse_response_spectrum():
    """|FFT| of the sampled real gammatone t^3 exp(-2 pi b t) cos(2 pi fc t) (Lahemer & Rad,
    Sensors 2024, eq. 17)."""
    fs, n_fft = 16000, 8192
    fc = erb_space(5, 500.0, 5000.0)
    h = gammatone_filterbank(5, n_fft, fs, 500.0, 5000.0)
    t = np.arange(n_fft) / fs
    for i, f0 in enumerate(fc):
        b = 1.019 * erb(f0)
        g = t**3 * np.exp(-2 * np.pi * b * t) * np.cos(2 * np.pi * f0 * t)
        mag = np.abs(np.fft.rfft(g))
        mag /= mag.max()
        band = h[i] > 1e-2  # within 40 dB of the peak
        np.testing.assert_allclose(h[i][band], mag[band], atol=5e-3)
