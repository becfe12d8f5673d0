"""Synthetic speech-like log spectra (thesis STFT recipe) for tests, figures and benchmarks.

Each spectrum is the thesis recipe applied to a synthetic voiced utterance: a harmonic source
with a gliding pitch, shaped by three random formants, switched on and off by syllable-like
envelopes, smeared by a random exponential "reverberation" tail and buried in white noise;
``scipy.signal.stft`` (tukey(0.25), nperseg 256, noverlap 224, nfft 1024) on the first 24000
samples at 48 kHz, crop ``[:255, :255]``, ``log10``, min-max to [0, 1], quantised to uint8 like
``SampleBank.features['spectrum']``.

References: Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
Incremental Learning Approach", M.S. thesis, UCLA, 2019
(Sec. 2.1, the spectrum recipe).
"""

from __future__ import annotations

import numpy as np
import scipy.signal

__all__ = ["synthetic_spectra", "thesis_log_spectrum"]


def thesis_log_spectrum(x: np.ndarray, fs: int = 48000) -> np.ndarray:
    """The thesis log spectrum of one channel (NumPy/scipy): ``[T] -> [255, 255]`` in [0, 1]."""
    _, _, z = scipy.signal.stft(x[:24000], fs=fs, window=("tukey", 0.25), nperseg=256,
                                noverlap=224, nfft=1024)
    a = np.log10(np.abs(z[:255, :255]) + 1e-12)
    lo, hi = a.min(), a.max()
    return np.zeros_like(a) if hi <= lo else (a - lo) / (hi - lo)


def synthetic_spectra(seed: int, n: int, *, n_mics: int = 1, fs: int = 48000) -> np.ndarray:
    """``n`` synthetic utterances heard by ``n_mics`` channels -> uint8 ``[n, n_mics, 255, 255]``.

    Channels of one utterance share the source and differ by gain, delay, reverberation tail and
    noise, like the mics of one array. ``n_mics=1`` still returns the channel axis.
    """
    rng = np.random.default_rng(seed)
    T = 24000
    t = np.arange(T) / fs
    out = np.empty((n, n_mics, 255, 255), np.uint8)
    for i in range(n):
        f0 = rng.uniform(90, 240) * (1 + rng.uniform(-0.2, 0.2) * t / t[-1])
        phase = 2 * np.pi * np.cumsum(f0) / fs
        formants = np.sort(rng.uniform([300, 900, 2000], [900, 2500, 4000]))
        src = np.zeros(T)
        for h in range(1, int(8000 / f0.max())):
            fh = h * f0
            amp = sum(np.exp(-0.5 * ((fh - fm) / (80 + 0.1 * fm)) ** 2) for fm in formants)
            src += (amp + 0.02) / h ** 0.5 * np.sin(h * phase + rng.uniform(0, 2 * np.pi))
        env = np.zeros(T)
        start = rng.integers(0, 2000)
        while start < T:
            length = rng.integers(2000, 7000)
            win = np.hanning(min(length, T - start))
            env[start:start + len(win)] += win
            start += length + rng.integers(500, 3000)
        src *= env
        src += 0.3 * env * rng.standard_normal(T) * (rng.random() < 0.5)  # some fricative noise
        for m in range(n_mics):
            tail = np.exp(-np.arange(int(fs * rng.uniform(0.01, 0.05))) / (fs * 0.01))
            tail *= rng.standard_normal(len(tail))
            tail[0] = 3.0
            y = scipy.signal.fftconvolve(src, tail)[:T]
            y = np.roll(y, rng.integers(0, 20)) * rng.uniform(0.5, 1.5)
            y += rng.uniform(0.005, 0.05) * np.std(y) * rng.standard_normal(T)
            out[i, m] = np.round(thesis_log_spectrum(y, fs) * 255).astype(np.uint8)
    return out
