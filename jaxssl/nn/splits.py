"""Which spectra train the auto-encoder: the scene's held-out samples, their channels, and the
validation split used for early stopping.

Reference: Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
Incremental Learning Approach", M.S. thesis, UCLA, 2019
(chapter 4: 35 of the 155 samples train the auto-encoder, 120 stream).
"""

from __future__ import annotations

import jax
import numpy as np

from jaxssl._checks import check_choice
from jaxssl.nn.config import SPECTRUM_SHAPE

__all__ = ["select_training", "spectra_of", "validation_split"]


def select_training(policy: str, n_samples: int, *, key, n_held_out: int = 35):
    """Split a scene's samples into auto-encoder training samples and the stream.

    Args:
      policy: ``'held_out'`` (the thesis: ``n_held_out`` random samples of the scene train the
        auto-encoder and are excluded from the stream) or ``'pretrained'`` (the auto-encoder is
        trained on a pool of other layouts, e.g. ``spectra_of(pool_bank.features['spectrum'])``,
        then frozen: no sample of this scene is used for training, all of them stream).
      n_samples: samples in the scene's bank.
      key: ``jax.random`` key (the held-out draw).
      n_held_out: training samples for ``'held_out'``.
    Returns:
      ``(train_idx, stream_idx)`` int arrays, sorted, disjoint, together ``0..n_samples-1``.
    """
    check_choice("policy", policy, ("held_out", "pretrained"))
    if not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ValueError(f"n_samples: expected a positive int, got {n_samples!r}")
    if policy == "pretrained":
        return np.zeros(0, np.int64), np.arange(n_samples)
    if not isinstance(n_held_out, (int, np.integer)) or not 0 < n_held_out < n_samples:
        raise ValueError(f"n_held_out: expected an int in [1, {n_samples - 1}], got {n_held_out!r}")
    perm = np.asarray(jax.random.permutation(key, n_samples))
    return np.sort(perm[:n_held_out]), np.sort(perm[n_held_out:])


def spectra_of(bank_spectra, idx=None):
    """Flatten a bank's ``[n, n_mics, 255, 255]`` spectra (rows ``idx``) to ``[k*n_mics, 255, 255]``.

    Also returns the per-spectrum sample index (the ``groups`` argument of ``train``).
    """
    a = np.asarray(bank_spectra)
    if a.ndim != 4 or a.shape[-2:] != SPECTRUM_SHAPE:
        raise ValueError(f"bank_spectra: expected [n, n_mics, 255, 255], got {list(a.shape)}")
    idx = np.arange(a.shape[0]) if idx is None else np.asarray(idx)
    sub = a[idx]
    groups = np.repeat(idx, a.shape[1])
    return sub.reshape((-1,) + SPECTRUM_SHAPE), groups


def validation_split(key, n: int, val_fraction: float, groups=None):
    """Hold out ``val_fraction`` of ``n`` spectra (or of their ``groups``) for validation.

    Args:
      key: ``jax.random`` key (the permutation).
      n: number of spectra.
      val_fraction: in [0, 1); when > 0 at least one and at most all but one item is held out.
      groups: optional ``[n]`` ids; whole groups go to one side (the channels of a recording).
    Returns:
      ``(train_idx, val_idx)`` sorted int arrays.
    """
    if groups is None:
        perm = np.asarray(jax.random.permutation(key, n))
        n_val = int(round(val_fraction * n))
        if val_fraction > 0:
            n_val = min(max(n_val, 1), n - 1)
        return np.sort(perm[n_val:]), np.sort(perm[:n_val])
    groups = np.asarray(groups)
    if groups.shape != (n,):
        raise ValueError(f"groups: expected shape [{n}], got {list(groups.shape)}")
    uniq = np.unique(groups)
    perm = uniq[np.asarray(jax.random.permutation(key, len(uniq)))]
    n_val = int(round(val_fraction * len(uniq)))
    if val_fraction > 0:
        n_val = min(max(n_val, 1), len(uniq) - 1)
    val_g = perm[:n_val]
    is_val = np.isin(groups, val_g)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)
