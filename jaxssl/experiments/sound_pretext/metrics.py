"""Test-set metrics of Fig. 6 and their intervals over seeds.

``MAE_xy`` (px): mean absolute error of the image coordinates, averaged over
u and v; ``MAE_d`` (cm); ``R2_x``, ``R2_y``, ``R2_d`` (%): the coefficient of
determination ``1 - SS_res / SS_tot`` of each component on the test set (a
model predicting the test mean scores 0). Intervals over seeds are Student-t
95 % intervals of the mean.

References: M. Nava et al., IEEE RA-L 7(2), 2022, Sec. V; scikit-learn
``r2_score`` (same definition).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

__all__ = ["METRICS", "position_metrics", "seed_interval"]

#: Metric names in the order of Fig. 6.
METRICS = ("MAE_xy", "MAE_d", "R2_x", "R2_y", "R2_d")


def _r2(y, y_hat):
    ss_res = np.sum((y - y_hat) ** 2, axis=-1)
    ss_tot = np.sum((y - y.mean(-1, keepdims=True)) ** 2, axis=-1)
    return 1.0 - ss_res / np.maximum(ss_tot, 1e-12)


def position_metrics(pred, truth) -> dict[str, np.ndarray]:
    """Fig. 6 metrics of predictions.

    Args:
      pred: ``[..., N, 3]`` (u px, v px, distance m), any leading (seed) axes.
      truth: ``[N, 3]``.

    Returns:
      name -> ``[...]`` values: MAE_xy in px, MAE_d in cm, R2 in %.
    """
    pred = np.asarray(pred, np.float64)
    truth = np.asarray(truth, np.float64)
    if pred.shape[-2:] != truth.shape or truth.shape[-1] != 3:
        raise ValueError(f"pred: expected [..., {truth.shape[0]}, 3], got {pred.shape}")
    err = np.abs(pred - truth)
    return {
        "MAE_xy": err[..., :2].mean(axis=(-1, -2)),
        "MAE_d": 100.0 * err[..., 2].mean(axis=-1),
        "R2_x": 100.0 * _r2(truth[:, 0], pred[..., 0]),
        "R2_y": 100.0 * _r2(truth[:, 1], pred[..., 1]),
        "R2_d": 100.0 * _r2(truth[:, 2], pred[..., 2]),
    }


def seed_interval(values, level: float = 0.95) -> dict[str, float]:
    """``{mean, low, high}`` of per-seed values: mean +- t_{n-1} s / sqrt(n) (n = 1: no width)."""
    v = np.asarray(values, np.float64).ravel()
    m = float(v.mean())
    if v.size < 2:
        return {"mean": m, "low": m, "high": m}
    half = float(stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))
    return {"mean": m, "low": m - half, "high": m + half}
