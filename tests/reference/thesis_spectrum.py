"""Plain NumPy/scipy re-implementation of the thesis log spectrum (reference for tests).

The original recipe (CIESSL-py, REFERENCE.md): scipy.signal.stft of the first
24000 samples at 48 kHz, window tukey(0.25), nperseg 256, noverlap 224,
nfft 1024; crop [:255, :255]; log10 of |Z|; min-max to [0, 1]. Written from the
recipe, not from jaxssl: the documented jaxssl conventions (sample count for
other rates, zero-padding, relative magnitude floor, constant input -> 0) are
restated here in NumPy.
"""

import numpy as np
import scipy.signal

# Fewest samples for which scipy.signal.stft(nperseg=256, noverlap=224) gives 255 frames
# (tests check this against scipy).
MIN_SAMPLES = 8097


def thesis_spectrum(x, fs=48000, rel_floor=1e-8):
    x = np.asarray(x, dtype=np.float64)
    n = max(int(round(0.5 * fs)), MIN_SAMPLES)
    x = x[:n]
    constant = x.max() == x.min()
    if len(x) < n:
        x = np.concatenate([x, np.zeros(n - len(x))])
    _, _, z = scipy.signal.stft(x, window=("tukey", 0.25), nperseg=256, noverlap=224, nfft=1024)
    mag = np.abs(z)[:255, :255]
    floor = max(mag.max() * rel_floor, np.finfo(np.float64).tiny)
    s = np.log10(np.maximum(mag, floor))
    lo, hi = s.min(), s.max()
    if constant or hi <= lo:
        return np.zeros_like(s)
    return (s - lo) / (hi - lo)
