"""Speaker identification for the cocktail-party robot: MFCC features and one diagonal GMM
per enrolled speaker, trained by EM on the speakers' own utterances.

The voiceprint stage of AV-SSLT (Tse-FV features in the paper) is played here by the
classic text-independent recipe: MFCC (c1..c19, deltas), cepstral mean normalization,
energy-based frame selection, a diagonal-covariance GMM per speaker, and a closed-set score
normalized by the best competing speaker (cohort normalization).

References: D. A. Reynolds, R. C. Rose, "Robust text-independent speaker identification
using Gaussian mixture speaker models", IEEE TSAP 3(1), 1995; A. P. Dempster, N. M. Laird,
D. B. Rubin, "Maximum likelihood from incomplete data via the EM algorithm", JRSS-B 1977;
scikit-learn ``GaussianMixture(covariance_type='diag')`` (same EM and ``reg_covar``).
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.io.wavfile
import scipy.signal

from jaxssl import signal as jsig

__all__ = ["GMM", "load_utterances", "features", "fit_gmm", "gmm_loglik", "speaker_scores",
           "train_speakers", "FS"]

#: Working sample rate (Hz): the FSDD's 8 kHz recordings are resampled to it.
FS = 16000
_LOG_2PI = float(np.log(2 * np.pi))


class GMM(NamedTuple):
    """Diagonal-covariance Gaussian mixture (stack along a leading axis for many speakers).

    Attributes:
      weights: ``[C]``; means: ``[C, D]``; variances: ``[C, D]``.
    """

    weights: jax.Array
    means: jax.Array
    variances: jax.Array


def load_utterances(root, speaker: str, indices, digits=range(10)) -> dict:
    """``{(digit, index): float32 signal at 16 kHz, RMS 1}`` of one FSDD speaker.

    Files are ``<root>/<speaker>/<digit>_<speaker>_<index>.wav`` (8 kHz, 16-bit), resampled
    by 2 (polyphase) and normalised to unit RMS (the speakers recorded at very different
    levels).

    Raises:
      ValueError: a missing folder or file, named.
    """
    root = Path(root)
    folder = root / speaker
    if not folder.is_dir():
        raise ValueError(f"speaker {speaker!r}: no folder {folder}")
    out = {}
    for d in digits:
        for i in indices:
            path = folder / f"{d}_{speaker}_{i}.wav"
            if not path.is_file():
                raise ValueError(f"speaker {speaker!r}: missing file {path}")
            fs, x = scipy.io.wavfile.read(path)
            x = x.astype(np.float64)
            if x.ndim > 1:
                x = x.mean(axis=1)
            if fs != FS:
                g = np.gcd(int(fs), FS)
                x = scipy.signal.resample_poly(x, FS // g, int(fs) // g)
            x = x - x.mean()
            rms = np.sqrt(np.mean(x**2))
            out[(d, i)] = (x / max(rms, 1e-12)).astype(np.float32)
    return out


@partial(jax.jit, static_argnames=("n_mfcc",))
def features(x, *, n_mfcc: int = 19, floor_db: float = 30.0):
    """MFCC frames ``[n_frames, 2 n_mfcc]`` (c1..c_n and deltas) and a frame mask ``[n_frames]``.

    25 ms Hamming frames every 10 ms, 26 mel bands 100-4000 Hz (the FSDD band), c0 dropped,
    the cepstral mean of the kept frames removed; a frame is kept when its energy is within
    ``floor_db`` dB of the loudest frame.

    Args:
      x: signal ``[T]`` at 16 kHz.
    """
    c = jsig.mfcc(x, fs=FS, n_mfcc=n_mfcc + 1, n_mels=26, fmin=100.0, fmax=4000.0, deltas=1)
    c = jnp.concatenate([c[1:n_mfcc + 1], c[n_mfcc + 2:]], axis=0).T  # drop c0 and its delta
    p = jsig.power_frames(x, fs=FS)
    e = 10 * jnp.log10(jnp.sum(p, axis=0) + 1e-20)
    mask = e >= jnp.max(e) - floor_db
    w = mask.astype(c.dtype)
    mean = jnp.sum(c * w[:, None], axis=0) / jnp.maximum(jnp.sum(w), 1.0)
    return (c - mean) * w[:, None], mask


def gmm_loglik(gmm: GMM, X):
    """Per-frame log-likelihood ``[N]`` of ``X [N, D]`` under a diagonal GMM."""
    lp = _component_logp(gmm, X)
    return jax.scipy.special.logsumexp(lp, axis=1)


def _component_logp(gmm: GMM, X):
    prec = 1.0 / gmm.variances
    quad = jnp.sum((X[:, None, :] - gmm.means[None]) ** 2 * prec[None], axis=-1)  # [N, C]
    logdet = jnp.sum(jnp.log(gmm.variances), axis=1)
    D = X.shape[1]
    return jnp.log(gmm.weights)[None] - 0.5 * (D * _LOG_2PI + logdet[None] + quad)


def _em_step(gmm: GMM, X, w, reg_covar):
    lp = _component_logp(gmm, X)
    resp = jnp.exp(lp - jax.scipy.special.logsumexp(lp, axis=1, keepdims=True)) * w[:, None]
    nk = jnp.sum(resp, axis=0) + 10 * jnp.finfo(X.dtype).eps
    means = resp.T @ X / nk[:, None]
    var = resp.T @ (X**2) / nk[:, None] - means**2 + reg_covar
    return GMM(nk / jnp.sum(nk), means, jnp.maximum(var, reg_covar))


@partial(jax.jit, static_argnames=("n_iter",))
def _em(gmm0: GMM, X, w, reg_covar, *, n_iter: int):
    return jax.lax.fori_loop(0, n_iter, lambda _, g: _em_step(g, X, w, reg_covar), gmm0)


def fit_gmm(key, X, mask, *, n_components: int, n_iter: int = 40, reg_covar: float = 1e-3,
            init: GMM | None = None) -> GMM:
    """EM fit of a diagonal GMM to the masked rows of ``X``.

    Args:
      key: PRNG key of the initial means (``n_components`` distinct masked rows).
      X: ``[N, D]`` frames; mask: bool ``[N]`` (False rows are ignored).
      n_components: mixture size; n_iter: EM iterations (no early stop).
      reg_covar: added to every variance (as scikit-learn's ``reg_covar``).
      init: start from these parameters instead (scikit-learn's ``*_init``).

    Returns:
      :class:`GMM`.
    """
    X = jnp.asarray(X)
    w = jnp.asarray(mask, X.dtype)
    if init is None:
        p = w / jnp.sum(w)
        idx = jax.random.choice(key, X.shape[0], (n_components,), replace=False, p=p)
        var = jnp.sum(w[:, None] * (X - jnp.sum(w[:, None] * X, 0) / jnp.sum(w)) ** 2, 0) \
            / jnp.sum(w)
        init = GMM(jnp.full((n_components,), 1.0 / n_components, X.dtype), X[idx],
                   jnp.broadcast_to(var + reg_covar, (n_components, X.shape[1])))
    return _em(init, X, w, jnp.asarray(reg_covar, X.dtype), n_iter=n_iter)


@jax.jit
def speaker_scores(gmms: GMM, X, mask):
    """Mean log-likelihood of the masked frames under each speaker's GMM, ``[n_speakers]``.

    Args:
      gmms: stacked :class:`GMM` (leading speaker axis).
      X: ``[N, D]`` frames; mask: bool ``[N]``.
    """
    w = mask.astype(X.dtype)
    ll = jax.vmap(gmm_loglik, in_axes=(0, None))(gmms, X)  # [S, N]
    return jnp.sum(ll * w[None], axis=1) / jnp.maximum(jnp.sum(w), 1.0)


def train_speakers(key, utterances: list[list[np.ndarray]], *, n_components: int = 16,
                   n_iter: int = 40) -> GMM:
    """One GMM per speaker from its training utterances (16 kHz), stacked ``[S, ...]``.

    Each speaker's utterances are joined into one signal and zero-padded to the longest
    speaker's length (one compiled feature program; padding frames fall below the energy
    floor and are masked out).
    """
    joined = [np.concatenate(u) for u in utterances]
    n = max(len(j) for j in joined)
    sig = jnp.asarray(np.stack([np.pad(j, (0, n - len(j))) for j in joined]))
    Xs, Ms = jax.vmap(features)(sig)
    keys = jax.random.split(key, len(joined))
    fit = jax.vmap(lambda k, X, m: fit_gmm(k, X, m, n_components=n_components, n_iter=n_iter))
    return fit(keys, Xs, Ms)
