"""A linear per-channel spectrum code: PCA fitted on training spectra, scores mapped to [0, 1].

The linear counterpart of :mod:`jaxssl.nn.autoencoder` (same input, ``[..., 255, 255]`` log
spectra; a ``k``-d code per channel). On the thesis lab (``evals/diag_ae_arm.py``) 8 components
per channel fitted on the 35 held-out samples give a leave-one-out 1-NN room accuracy of 98 % on
the 120 streamed samples and HARAM first/second hit 58/79 % -> 88/94 % (20 -> 120 samples),
where the compact auto-encoder's 256-d codes give 53 % and 38/69 -> 47/74 %.

The map to [0, 1] is a fixed function of the fit: ``clip((score - lo) / (hi - lo), 0, 1)`` with
``lo``/``hi`` the per-component minimum/maximum over the training spectra, so a sample's code never
depends on the other samples being encoded (samples arrive one at a time in an episode).

Reference: Jolliffe, "Principal Component Analysis" (2002); components = right singular vectors
of the centred training matrix (as ``sklearn.decomposition.PCA``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxssl._checks import check_int

__all__ = ["PCAParams", "fit_pca", "encode_pca"]

_SHAPE = (255, 255)


class PCAParams(NamedTuple):
    """A fitted linear code.

    Attributes:
      mean: ``[F]`` float32 mean training spectrum (``F = 255 * 255``, row-major).
      components: ``[k, F]`` float32 principal axes, largest variance first; each axis' sign is
        fixed so that its largest-magnitude entry is positive.
      lo, hi: ``[k]`` float32 minimum / maximum training score per component.
    """

    mean: np.ndarray
    components: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def _flat(name, spectra):
    a = np.asarray(spectra)
    if a.ndim < 2 or a.shape[-2:] != _SHAPE:
        raise ValueError(f"{name}: expected shape [..., 255, 255], got {list(a.shape)}")
    if a.dtype == np.uint8:
        a = a.astype(np.float32) / 255.0
    elif np.issubdtype(a.dtype, np.floating):
        a = a.astype(np.float32)
    else:
        raise ValueError(f"{name}: expected float in [0, 1] or uint8, got dtype {a.dtype}")
    return a.reshape(a.shape[:-2] + (-1,))


def fit_pca(spectra, k: int = 8) -> PCAParams:
    """Fit ``k`` principal components to training spectra.

    Args:
      spectra: ``[N, 255, 255]`` float in [0, 1] or uint8 (value / 255), e.g. every channel of
        the held-out samples (``jaxssl.nn.autoencoder.spectra_of``).
      k: code size, ``1 <= k <= N``.
    Returns:
      :class:`PCAParams`.
    """
    x = _flat("spectra", spectra)
    if x.ndim != 2:
        raise ValueError(f"spectra: expected [N, 255, 255], got {list(np.shape(spectra))}")
    k = check_int("k", k, min_value=1)
    if k > x.shape[0]:
        raise ValueError(f"k: at most the number of spectra ({x.shape[0]}), got {k}")
    x = x.astype(np.float64)
    mean = x.mean(0)
    _, _, vt = np.linalg.svd(x - mean, full_matrices=False)
    comp = vt[:k]
    comp *= np.sign(comp[np.arange(k), np.argmax(np.abs(comp), axis=1)])[:, None]
    scores = (x - mean) @ comp.T
    return PCAParams(mean=mean.astype(np.float32), components=comp.astype(np.float32),
                     lo=scores.min(0).astype(np.float32), hi=scores.max(0).astype(np.float32))


def encode_pca(params: PCAParams, spectra):
    """Code spectra: ``[..., 255, 255]`` -> ``[..., k]`` in [0, 1] (see the module docstring)."""
    x = jnp.asarray(_flat("spectra", spectra))
    z = (x - params.mean) @ jnp.asarray(params.components).T
    span = jnp.maximum(jnp.asarray(params.hi) - jnp.asarray(params.lo), 1e-12)
    return jnp.clip((z - params.lo) / span, 0.0, 1.0)
