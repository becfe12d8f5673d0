"""Frame-by-frame NumPy reference for MFCC / GFCC (the recipe of Lahemer & Rad, Sensors 2024), for tests.

Independent of jaxssl: own pre-emphasis, framing loop, np.hamming window,
np.fft.rfft, scalar-loop mel triangles, the gammatone magnitude formula, and
scipy.fft.dct(type=2, norm='ortho').
"""

import math

import numpy as np
import scipy.fft


def mel_triangles(n_mels, n_fft, fs, fmin, fmax):
    """Peak-1 triangles on mel = 1125 ln(1 + f/700), by scalar loops."""
    mel = lambda f: 1125.0 * math.log(1.0 + f / 700.0)  # noqa: E731
    imel = lambda m: 700.0 * (math.exp(m / 1125.0) - 1.0)  # noqa: E731
    m0, m1 = mel(fmin), mel(fmax)
    edges = [imel(m0 + (m1 - m0) * i / (n_mels + 1)) for i in range(n_mels + 2)]
    w = np.zeros((n_mels, n_fft // 2 + 1))
    for b in range(n_mels):
        lo, mid, hi = edges[b : b + 3]
        for k in range(n_fft // 2 + 1):
            f = k * fs / n_fft
            if lo < f <= mid:
                w[b, k] = (f - lo) / (mid - lo)
            elif mid < f < hi:
                w[b, k] = (hi - f) / (hi - mid)
    return w


def gammatone_mag(n_filters, n_fft, fs, fmin, fmax, order=4):
    """|H(f)| = (1 + ((f - fc)/b)^2)^(-order/2), fc ERB-rate spaced, b = 1.019 (24.7 + 0.108 fc)."""
    e = lambda f: 21.4 * math.log10(0.00437 * f + 1.0)  # noqa: E731
    ie = lambda v: (10 ** (v / 21.4) - 1.0) / 0.00437  # noqa: E731
    fcs = [ie(e(fmin) + (e(fmax) - e(fmin)) * i / (n_filters - 1)) for i in range(n_filters)]
    h = np.zeros((n_filters, n_fft // 2 + 1))
    for i, fc in enumerate(fcs):
        b = 1.019 * (24.7 + 0.108 * fc)
        for k in range(n_fft // 2 + 1):
            f = k * fs / n_fft
            h[i, k] = (1.0 + ((f - fc) / b) ** 2) ** (-order / 2)
    return h


def power_spectra(x, win_length, hop, nfft, preemph):
    x = np.asarray(x, dtype=np.float64)
    y = np.empty_like(x)
    y[0] = x[0]
    y[1:] = x[1:] - preemph * x[:-1]
    if len(y) < win_length:
        y = np.concatenate([y, np.zeros(win_length - len(y))])
    w = np.hamming(win_length)  # symmetric: 0.54 - 0.46 cos(2 pi n / (N - 1))
    n_frames = 1 + (len(y) - win_length) // hop
    out = np.zeros((nfft // 2 + 1, n_frames))
    for t in range(n_frames):
        seg = y[t * hop : t * hop + win_length] * w
        out[:, t] = np.abs(np.fft.rfft(seg, nfft)) ** 2
    return out


def _deltas(c):
    p = np.concatenate([c[:, :1], c, c[:, -1:]], axis=1)
    return (p[:, 2:] - p[:, :-2]) / 2.0


def _finish(energies, n_coef, compress, n_deltas):
    c = scipy.fft.dct(compress(energies), type=2, norm="ortho", axis=0)[:n_coef]
    parts = [c]
    for _ in range(n_deltas):
        parts.append(_deltas(parts[-1]))
    return np.concatenate(parts, axis=0)


def mfcc_ref(
    x,
    fs,
    n_mfcc=13,
    n_mels=26,
    nfft=512,
    win_length=400,
    hop=160,
    preemph=0.97,
    fmin=0.0,
    fmax=None,
    n_deltas=0,
    floor=1e-10,
):
    p = power_spectra(x, win_length, hop, nfft, preemph)
    w = mel_triangles(n_mels, nfft, fs, fmin, fs / 2 if fmax is None else fmax)
    return _finish(w @ p, n_mfcc, lambda e: np.log(np.maximum(e, floor)), n_deltas)


def gfcc_ref(
    x,
    fs,
    n_gfcc=13,
    n_filters=32,
    nfft=512,
    win_length=400,
    hop=160,
    preemph=0.97,
    fmin=50.0,
    fmax=None,
    compression="cube_root",
    n_deltas=0,
    floor=1e-10,
):
    p = power_spectra(x, win_length, hop, nfft, preemph)
    h = gammatone_mag(n_filters, nfft, fs, fmin, fs / 2 if fmax is None else fmax)
    comp = np.cbrt if compression == "cube_root" else (lambda e: np.log(np.maximum(e, floor)))
    return _finish((h**2) @ p, n_gfcc, comp, n_deltas)
