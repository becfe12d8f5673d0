"""Plain NumPy references for the GCC kernels of jaxssl.doa (loops, explicit sums).

Written from the definitions (pyroomacoustics ``sync.correlate`` semantics for
GCC-PHAT; apkit ``gcc_phat_fbanks`` / ``mel_freq_fbank_weight`` for GCCFB), not
from jaxssl's code: two-sided spectra, direct DFT sums, Python loops.
"""

from __future__ import annotations

import numpy as np
import scipy.signal


def _phat(X):
    mag = np.abs(X)
    return X / (mag + 1e-10 * mag.mean())


def gcc_phat_loop(x1, x2, max_lag, interp=1):
    """GCC-PHAT on lags -max_lag..max_lag (step 1/interp) by an explicit inverse DFT.

    Same spectra as pyroomacoustics (rfft of length N = N1 + N2 - 1, PHAT with
    the 1e-10·mean|X| guard); the inverse transform of the cross-spectrum,
    zero-padded to N·interp points, is summed term by term.
    """
    x1 = np.asarray(x1, np.float64)
    x2 = np.asarray(x2, np.float64)
    n = len(x1) + len(x2) - 1
    Y = _phat(np.fft.rfft(x1, n)) * np.conj(_phat(np.fft.rfft(x2, n)))
    n_out = n * interp
    out = []
    for k in range(-max_lag * interp, max_lag * interp + 1):
        idx = k % n_out
        acc = Y[0].real
        for b in range(1, len(Y)):
            term = (Y[b] * np.exp(2j * np.pi * b * idx / n_out)).real
            # a bin at the Nyquist frequency of the output length counts once
            acc += term if 2 * b == n_out else 2.0 * term
        out.append(acc / n_out)
    return np.array(out)


def mel_weights_apkit(n, freq, fs, fmax, fmin=0.0):
    """apkit ``mel_freq_fbank_weight`` on two-sided normalized frequencies ``freq``."""
    mel = lambda f: 1125.0 * np.log(1.0 + f / 700.0)  # noqa: E731
    mel_inv = lambda m: 700.0 * (np.exp(m / 1125.0) - 1.0)  # noqa: E731
    fls = mel_inv(np.linspace(mel(fmin), mel(fmax), n + 2))
    f = np.abs(fs * freq)
    w = np.zeros((n, len(freq)))
    for i in range(n):
        left = (f - fls[i]) / (fls[i + 1] - fls[i])
        left[(left < 0.0) | (left > 1.0)] = 0.0
        right = (fls[i + 2] - f) / (fls[i + 2] - fls[i + 1])
        right[(right < 0.0) | (right >= 1.0)] = 0.0
        w[i] = left + right
    return w


def gccfb_apkit(x, pairs, *, fs, n_mels, fmin, fmax, max_lag, nperseg, hop):
    """GCCFB as in apkit: two-sided Hann STFT, per-frame PHAT cross-spectra,
    mel weights normalized over the full spectrum, steering e^{-j2π f d},
    averaged over frames, then (g + 1) / 2."""
    _, _, X = scipy.signal.stft(np.asarray(x, np.float64), window="hann", nperseg=nperseg,
                                noverlap=nperseg - hop, nfft=nperseg, return_onesided=False)
    X = np.moveaxis(X, -1, -2)  # [M, T, F] two-sided
    freq = np.fft.fftfreq(nperseg)
    delay = np.arange(-max_lag, max_lag + 1, dtype=float)
    steer = np.exp(-2j * np.pi * np.outer(freq, delay))  # [F, D]
    fbw = mel_weights_apkit(n_mels, freq, fs, fmax, fmin)
    fbwn = fbw / fbw.sum(axis=1, keepdims=True)
    out = []
    for i, j in pairs:
        cpsd = X[i] * np.conj(X[j])
        p = np.zeros_like(cpsd)
        nz = cpsd != 0
        p[nz] = cpsd[nz] / np.abs(cpsd[nz])
        cc = np.zeros((n_mels, cpsd.shape[0], len(delay)))
        for b in range(n_mels):
            for f in np.nonzero(fbwn[b] > 0)[0]:
                cc[b] += fbwn[b, f] * np.outer(p[:, f], steer[f]).real
        out.append(0.5 * (cc.mean(axis=1) + 1.0))
    return np.array(out)
