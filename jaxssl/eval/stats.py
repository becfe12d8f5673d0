"""Confidence intervals over orderings (and layouts): normal approximation and bootstrap.

All functions take per-ordering values with the ordering axis first
(``[O, ...]``) or, for the hierarchical bootstrap, ``[L, O, ...]``, plus an
optional boolean mask of the same shape (False = missing, e.g. a padding step
of a layout with fewer samples). They are plain NumPy: the statistics are
cheap next to the episodes, and ``np.random.Generator`` seeds make them exact
and reproducible.

References: Efron & Tibshirani, "An Introduction to the Bootstrap" (1993),
ch. 13 (percentile interval); hierarchical (two-stage) resampling as in
Davison & Hinkley, "Bootstrap Methods and their Application" (1997), sec. 3.8.
The thesis figures' bands come from seaborn's lineplot, whose default is a
percentile bootstrap of the mean over trials.
"""

from __future__ import annotations

from statistics import NormalDist
from typing import NamedTuple

import numpy as np

__all__ = ["Interval", "normal_ci", "bootstrap_ci", "hierarchical_bootstrap_ci",
           "nested_bootstrap_ci", "z_value"]


class Interval(NamedTuple):
    """A mean with its interval, each shaped like the values minus the resampled axes."""

    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: np.ndarray


def z_value(level: float) -> float:
    """Two-sided standard-normal quantile: 1.959964 for ``level=0.95``."""
    if not 0 < level < 1:
        raise ValueError(f"level: expected a confidence level in (0, 1), got {level!r}")
    return NormalDist().inv_cdf(0.5 + level / 2)


def _prep(values, mask, n_axes):
    v = np.asarray(values, np.float64)
    if v.ndim < n_axes:
        raise ValueError(f"values: expected at least {n_axes} leading resampling axes, "
                         f"got shape {v.shape}")
    if mask is None:
        m = np.isfinite(v)
    else:
        m = np.broadcast_to(np.asarray(mask, bool), v.shape) & np.isfinite(v)
    return np.where(m, v, 0.0), m.astype(np.float64)


def normal_ci(values, mask=None, *, level: float = 0.95, axes: int = 1) -> Interval:
    """Mean +- z * s / sqrt(n) over the first ``axes`` axes (pooled).

    Args:
      values: ``[O, ...]`` (or ``[L, O, ...]`` with ``axes=2``, pooled as L*O draws).
      mask: optional bool like ``values``; False entries are ignored.
      level: confidence level.

    Returns:
      :class:`Interval` over the remaining axes; ``n`` = number of values used.
      With n < 2 the bounds equal the mean.
    """
    v, m = _prep(values, mask, axes)
    ax = tuple(range(axes))
    n = m.sum(ax)
    mean = np.divide(v.sum(ax), n, out=np.full(n.shape, np.nan), where=n > 0)
    dev = (v - mean) * m
    var = np.divide((dev**2).sum(ax), n - 1, out=np.zeros(n.shape), where=n > 1)
    half = z_value(level) * np.sqrt(var / np.maximum(n, 1))
    return Interval(mean, mean - half, mean + half, n.astype(np.int64))


def _counts(draws, n):
    """``[B, k]`` integer draws in ``[0, n)`` -> ``[B, n]`` float counts (resampling weights)."""
    b = draws.shape[0]
    flat = (np.arange(b)[:, None] * n + draws.reshape(b, -1)).ravel()
    return np.bincount(flat, minlength=b * n).reshape(b, n).astype(np.float64)


def _percentiles(num, den, level):
    with np.errstate(invalid="ignore", divide="ignore"):
        boot = num / den
    a = (1 - level) / 2
    if np.isnan(boot).any():  # nanquantile is slow: only where some replicate is empty
        lo, hi = np.nanquantile(boot, [a, 1 - a], axis=0)
    else:
        lo, hi = np.quantile(boot, [a, 1 - a], axis=0)
    return lo, hi


def bootstrap_ci(values, mask=None, *, level: float = 0.95, n_boot: int = 2000,
                 seed: int = 0) -> Interval:
    """Percentile bootstrap of the mean over the ordering axis (axis 0).

    Each replicate resamples the ``O`` orderings with replacement (as count
    weights, so ``[B, O] @ [O, T]`` does all replicates at once) and takes the
    (masked) mean; the interval is the ``(1-level)/2`` and ``(1+level)/2``
    quantiles of the replicates.

    Args:
      values: ``[O, ...]`` per-ordering values.
      mask: optional bool like ``values``.
      level, n_boot, seed: confidence level, replicates, NumPy seed.

    Returns:
      :class:`Interval` over ``values.shape[1:]`` (mean = the plain sample mean).
    """
    v, m = _prep(values, mask, 1)
    n_o = v.shape[0]
    rest = v.shape[1:]
    v2, m2 = v.reshape(n_o, -1), m.reshape(n_o, -1)
    rng = np.random.default_rng(seed)
    w = _counts(rng.integers(0, n_o, size=(n_boot, n_o)), n_o)
    lo, hi = _percentiles(w @ v2, w @ m2, level)
    n = m2.sum(0)
    mean = np.divide(v2.sum(0), n, out=np.full(n.shape, np.nan), where=n > 0)
    return Interval(mean.reshape(rest), lo.reshape(rest), hi.reshape(rest),
                    n.reshape(rest).astype(np.int64))


def hierarchical_bootstrap_ci(values, mask=None, *, level: float = 0.95, n_boot: int = 2000,
                              seed: int = 0) -> Interval:
    """Two-stage percentile bootstrap: resample layouts, then orderings within each.

    Args:
      values: ``[L, O, ...]`` values per layout and ordering.
      mask: optional bool like ``values``.
      level, n_boot, seed: as :func:`bootstrap_ci`.

    Returns:
      :class:`Interval` over ``values.shape[2:]`` (mean pooled over L*O).
    """
    v, m = _prep(values, mask, 2)
    n_l, n_o = v.shape[:2]
    rest = v.shape[2:]
    v2, m2 = v.reshape(n_l * n_o, -1), m.reshape(n_l * n_o, -1)
    rng = np.random.default_rng(seed)
    # Stage 1: L layout draws per replicate; stage 2: each drawn layout instance gets its
    # own resample of O orderings. Weight of (layout, ordering) = times it was drawn.
    lay = rng.integers(0, n_l, size=(n_boot, n_l))
    ords = rng.integers(0, n_o, size=(n_boot, n_l, n_o))
    w = _counts(lay[:, :, None] * n_o + ords, n_l * n_o)
    lo, hi = _percentiles(w @ v2, w @ m2, level)
    n = m2.sum(0)
    mean = np.divide(v2.sum(0), n, out=np.full(n.shape, np.nan), where=n > 0)
    return Interval(mean.reshape(rest), lo.reshape(rest), hi.reshape(rest),
                    n.reshape(rest).astype(np.int64))


def nested_bootstrap_ci(values, mask=None, *, levels: int, level: float = 0.95,
                        n_boot: int = 2000, seed: int = 0) -> Interval:
    """Percentile bootstrap over ``levels`` nested resampling axes, outermost first.

    Each replicate draws the first axis' ``n_1`` units with replacement; each drawn unit gets
    its own draw of ``n_2`` units of the second axis, and so on down to the last resampled
    axis (e.g. ``[K auto-encoders, L layouts, O orderings, ...]`` with ``levels=3``: a drawn
    auto-encoder gets its own draw of layouts, each drawn layout its own draw of orderings).
    The weight of a leaf is the number of times it was drawn; the replicate is the weighted
    (masked) mean. ``levels=1`` gives :func:`bootstrap_ci` and ``levels=2``
    :func:`hierarchical_bootstrap_ci`, bit for bit (the same draws in the same order).

    Args:
      values: ``[n_1, ..., n_levels, ...]`` values per unit of each level.
      mask: optional bool like ``values``; False (and non-finite) entries are ignored.
      levels: number of leading resampled axes, >= 1.
      level, n_boot, seed: confidence level, replicates, NumPy seed.

    Returns:
      :class:`Interval` over ``values.shape[levels:]`` (mean = the plain pooled mean).
    References: Davison & Hinkley, "Bootstrap Methods and their Application" (1997), sec. 3.8
      (multi-stage resampling of nested designs).
    """
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 1:
        raise ValueError(f"levels: expected an integer >= 1, got {levels!r}")
    v, m = _prep(values, mask, int(levels))
    sizes = v.shape[:levels]
    rest = v.shape[levels:]
    n_leaf = int(np.prod(sizes))
    v2, m2 = v.reshape(n_leaf, -1), m.reshape(n_leaf, -1)
    rng = np.random.default_rng(seed)
    # Draw level j for every drawn unit of the levels above it, then flatten the chosen path
    # to a leaf index: leaf = ((i_1 * n_2 + i_2) * n_3 + i_3) ...
    leaf = np.zeros((n_boot,), np.int64)
    for n_j in sizes:
        d = rng.integers(0, n_j, size=leaf.shape + (n_j,))
        leaf = leaf[..., None] * n_j + d
    w = _counts(leaf, n_leaf)
    lo, hi = _percentiles(w @ v2, w @ m2, level)
    n = m2.sum(0)
    mean = np.divide(v2.sum(0), n, out=np.full(n.shape, np.nan), where=n > 0)
    return Interval(mean.reshape(rest), lo.reshape(rest), hi.reshape(rest),
                    n.reshape(rest).astype(np.int64))
