"""The pretext targets: band log-magnitudes and log-mel values of a stereo window.

Three feature sets of one 0.15 s stereo window ``[2, n]`` (44.1 kHz: 6615
samples), as in Nava et al. (the paper this experiment follows):

* :func:`band_features` (9): per channel the log of the mean DFT magnitude in
  1-2, 2-5 and 5-15 kHz, then the left minus right differences;
* :func:`mono_features` (3): the mean of the left and right band values
  (a mono microphone);
* :func:`mel_features` (64 x 3 = 192): per channel a 64-band log-mel power
  in 1-15 kHz of the same window, then the differences.

Kernels work on one window; ``jax.vmap`` batches them.

References: M. Nava, A. Paolillo, J. Guzzi, L. M. Gambardella, A. Giusti,
"Learning Visual Localization of a Quadrotor Using Its Noise as
Self-Supervision", IEEE Robotics and Automation Letters 7(2), 2022.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.signal import mel_filterbank

__all__ = [
    "BANDS_HZ",
    "EPS",
    "band_masks",
    "band_features",
    "mono_features",
    "mel_features",
    "feature_dim",
    "all_features",
]

#: The paper's three frequency bands, Hz.
BANDS_HZ = ((1000.0, 2000.0), (2000.0, 5000.0), (5000.0, 15000.0))
#: Floor added to magnitudes/powers before the log (silence gives a finite value).
EPS = 1e-8


@functools.lru_cache(maxsize=16)
def band_masks(n: int, fs: float, bands=BANDS_HZ) -> np.ndarray:
    """Averaging weights of the bands on the one-sided DFT grid of ``n`` samples.

    Args:
      n: window length (samples); fs: sample rate (Hz); bands: ``((lo, hi), ...)`` Hz,
        a bin ``k`` belongs to a band when ``lo <= k fs / n < hi``.

    Returns:
      float64 ``[n_bands, n//2 + 1]``, each row sums to 1.

    Raises:
      ValueError: a band holds no DFT bin or exceeds ``fs / 2``.
    """
    freqs = np.arange(n // 2 + 1) * fs / n
    rows = []
    for lo, hi in bands:
        if not 0 <= lo < hi <= fs / 2:
            raise ValueError(f"bands: ({lo}, {hi}) Hz must satisfy 0 <= lo < hi <= fs/2 = {fs / 2}")
        m = ((freqs >= lo) & (freqs < hi)).astype(np.float64)
        if m.sum() == 0:
            raise ValueError(f"bands: ({lo}, {hi}) Hz holds no DFT bin of a {n}-sample window")
        rows.append(m / m.sum())
    return np.stack(rows)


def _check(window):
    if window.ndim != 2 or window.shape[0] != 2:
        raise ValueError(f"window: expected a stereo window [2, n_samples], got shape "
                         f"{tuple(window.shape)}")


def band_features(window, fs: float = 44100.0):
    """The 9 stereo features: log mean |DFT| in 1-2, 2-5, 5-15 kHz per channel, and L - R.

    Args:
      window: ``[2, n]`` samples (left, right), any unit (a gain shifts every
        per-channel value by its log and leaves the differences unchanged).
      fs: sample rate, Hz (static).

    Returns:
      ``[9]``: ``[L_1, L_2, L_3, R_1, R_2, R_3, L_1 - R_1, L_2 - R_2, L_3 - R_3]``, natural log.
    """
    _check(window)
    mag = jnp.abs(jnp.fft.rfft(window, axis=-1))  # [2, n//2+1]
    w = jnp.asarray(band_masks(window.shape[-1], float(fs)), mag.dtype)
    lr = jnp.log(mag @ w.T + EPS)  # [2, 3]
    return jnp.concatenate([lr[0], lr[1], lr[0] - lr[1]])


def mono_features(window, fs: float = 44100.0):
    """SaP-Mono's 3 features: the mean of the left and right band values.

    Args/Returns: as :func:`band_features`; returns ``[3]``.
    """
    f = band_features(window, fs)
    return 0.5 * (f[0:3] + f[3:6])


@functools.lru_cache(maxsize=8)
def _mel(n: int, fs: float, n_mels: int, fmin: float, fmax: float) -> np.ndarray:
    return mel_filterbank(n_mels, n, fs, fmin, fmax, normalize=None)


def mel_features(window, fs: float = 44100.0, n_mels: int = 64, fmin: float = 1000.0,
                 fmax: float = 15000.0):
    """SaP-Mel's 64 x 3 features: log-mel power per channel in 1-15 kHz, and L - R.

    One Hann-windowed frame over the whole window (the paper samples a
    0.15 s-window mel spectrogram at the frame's time).

    Args:
      window: ``[2, n]`` samples; fs: Hz; n_mels, fmin, fmax: the mel bank
        (:func:`jaxssl.signal.mel_filterbank`, peak-1 triangles).

    Returns:
      ``[3 * n_mels]``: ``[left mels, right mels, left - right]``, natural log.
    """
    _check(window)
    n = window.shape[-1]
    hann = jnp.asarray(np.hanning(n), window.dtype)
    power = jnp.abs(jnp.fft.rfft(window * hann, axis=-1)) ** 2
    fb = jnp.asarray(_mel(n, float(fs), int(n_mels), float(fmin), float(fmax)), power.dtype)
    lm = jnp.log(power @ fb.T + EPS)  # [2, n_mels]
    return jnp.concatenate([lm[0], lm[1], lm[0] - lm[1]])


def feature_dim(kind: str) -> int:
    """Size of a feature set: ``'band'`` 9, ``'mono'`` 3, ``'mel'`` 192."""
    dims = {"band": 9, "mono": 3, "mel": 192}
    if kind not in dims:
        raise ValueError(f"audio feature kind: expected one of {sorted(dims)}, got {kind!r}")
    return dims[kind]


@functools.partial(jax.jit, static_argnames=("fs",))
def all_features(window, fs: float = 44100.0):
    """``(band [9], mono [3], mel [192])`` of one window (shares nothing; convenience)."""
    return band_features(window, fs), mono_features(window, fs), mel_features(window, fs)
