"""The auto-encoder's reconstruction loss: squared error weighted by frequency.

References: Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
Incremental Learning Approach", M.S. thesis, UCLA, 2019
(Sec. 2.1), after Engel et al., "Neural Audio Synthesis of Musical Notes with WaveNet
Autoencoders", ICML 2017.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxssl._checks import check_int, check_positive
from jaxssl.nn.config import SPECTRUM_SHAPE

__all__ = ["freq_weights", "weighted_loss"]


def freq_weights(n_bins: int = SPECTRUM_SHAPE[0], *, fs: float = 48000, nfft: int = 1024,
                 cutoff_hz: float = 6000.0, w0: float = 10.0) -> np.ndarray:
    """Per-row loss weights: ``w0`` at 0 Hz falling linearly to 1 at ``cutoff_hz``, 1 above.

    Bin ``k`` is at ``k * fs / nfft`` Hz.

    Returns:
      ``[n_bins]`` float64.
    """
    check_positive("fs", fs)
    check_positive("cutoff_hz", cutoff_hz)
    check_int("nfft", nfft, min_value=1)
    f = np.arange(n_bins) * (float(fs) / nfft)
    return np.where(f < cutoff_hz, w0 - (w0 - 1.0) * f / cutoff_hz, 1.0)


def weighted_loss(recon, target, weights):
    """Frequency-weighted squared error, averaged over pixels (and the batch).

    Args:
      recon, target: ``[..., n_bins, n_frames]``.
      weights: ``[n_bins]`` from :func:`freq_weights`.
    """
    w = jnp.asarray(weights, recon.dtype)[:, None]
    return jnp.mean(w * (recon - target) ** 2)
