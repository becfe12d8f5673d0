"""Per-ordering metrics of exploration episodes and their tidy summaries.

Definitions (steps are 1-based: step ``t`` = the ``t``-th streamed sample,
ranked by a learner that has been updated with the ``t-1`` samples before it):

- **hit within k visits** at step t: the user was detected in their own room
  at visit ``<= k`` (``1 <= hit_visit <= k``). k = 1: *first hit*, k = 2:
  *second hit* (thesis section 4.2).
- **per-step hit rate**: the mean over orderings of that indicator at step t.
- **cumulative hit rate** (the original CIESSL-py ``Evaluator.acc_history_``
  definition, used for the thesis's curves): per ordering, the fraction of
  samples 1..t found within k visits; then averaged over orderings.
- **wrong visits per block of 10**: per ordering, the sum of
  ``wrong_visits`` over steps 10b+1..10b+10 (thesis Fig. 4.5; the original
  ``error_history_`` differences). A trailing partial block is dropped.
- **travel per sample**: metres driven for step t (station -> rooms -> station).
- **random-guess expectation** with R rooms: first hit 1/R, second hit
  min(2/R, 1), (R-1)/2 wrong visits per sample, i.e. 10 per 10 samples for R = 3.

References: Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
Incremental Learning Approach", M.S. thesis, UCLA, 2019, section 4.2 and Figs. 4.5, 4.7, 4.8;
CIESSL-py ``ciessl_app/model/evaluator.py`` (scoreboard / error history).
"""

from __future__ import annotations

import numpy as np

from jaxssl.eval.stats import bootstrap_ci, hierarchical_bootstrap_ci, normal_ci

__all__ = [
    "hits_within",
    "hit_rate",
    "cumulative_hit_rate",
    "wrong_visits_per_block",
    "travel_per_sample",
    "random_expectation",
    "per_ordering_metrics",
    "summarize",
    "summarize_values",
    "block_sums",
    "summarize_blocks",
    "STEP_METRICS",
]

STEP_METRICS = ("first_hit", "second_hit", "first_hit_cum", "second_hit_cum",
                "wrong_visits", "travel", "found")


def _np(trace):
    return {k: np.asarray(v) for k, v in trace._asdict().items()}


def hits_within(trace, k: int) -> np.ndarray:
    """Indicator ``[..., T]`` (float, NaN at padding steps) of 'found within k visits'."""
    t = _np(trace)
    hit = ((t["hit_visit"] >= 1) & (t["hit_visit"] <= k)).astype(np.float64)
    return np.where(t["valid"], hit, np.nan)


def cumulative_hit_rate(trace, k: int) -> np.ndarray:
    """Per-ordering running fraction ``[..., T]`` of samples 1..t found within k visits.

    Padding steps do not count; the value at a padding step repeats the last
    valid one (NaN before the first valid step).
    """
    t = _np(trace)
    hit = ((t["hit_visit"] >= 1) & (t["hit_visit"] <= k)) & t["valid"]
    n = np.cumsum(t["valid"], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.cumsum(hit, axis=-1) / n, np.nan)


def hit_rate(trace, k: int, *, cumulative: bool = False) -> np.ndarray:
    """Mean over the ordering axes of the per-step (or cumulative) hit-within-k: ``[T]``."""
    v = cumulative_hit_rate(trace, k) if cumulative else hits_within(trace, k)
    return np.nanmean(v.reshape(-1, v.shape[-1]), axis=0)


def wrong_visits_per_block(trace, block: int = 10) -> np.ndarray:
    """Wrong visits summed per block of ``block`` steps: ``[..., T // block]``."""
    t = _np(trace)
    w = np.where(t["valid"], t["wrong_visits"], 0).astype(np.float64)
    n_blocks = w.shape[-1] // block
    w = w[..., : n_blocks * block]
    return w.reshape(w.shape[:-1] + (n_blocks, block)).sum(-1)


def travel_per_sample(trace) -> np.ndarray:
    """Metres driven per step ``[..., T]`` (NaN at padding steps)."""
    t = _np(trace)
    return np.where(t["valid"], t["travel"].astype(np.float64), np.nan)


def random_expectation(n_rooms: int) -> dict:
    """Expected metrics of a uniformly random ranking over ``n_rooms`` rooms (perfect detector)."""
    r = int(n_rooms)
    if r < 1:
        raise ValueError(f"n_rooms: expected >= 1, got {n_rooms!r}")
    return {"first_hit": 1.0 / r, "second_hit": min(2.0 / r, 1.0),
            "wrong_visits_per_sample": (r - 1) / 2.0, "wrong_visits_per_10": 10 * (r - 1) / 2.0}


def per_ordering_metrics(trace) -> dict[str, np.ndarray]:
    """Every step metric per ordering: name -> ``[..., T]`` (NaN = padding)."""
    t = _np(trace)
    valid = t["valid"]
    return {
        "first_hit": hits_within(trace, 1),
        "second_hit": hits_within(trace, 2),
        "first_hit_cum": cumulative_hit_rate(trace, 1),
        "second_hit_cum": cumulative_hit_rate(trace, 2),
        "wrong_visits": np.where(valid, t["wrong_visits"].astype(np.float64), np.nan),
        "travel": travel_per_sample(trace),
        "found": np.where(valid, t["found"].astype(np.float64), np.nan),
    }


def block_sums(values, block: int = 10) -> np.ndarray:
    """Sums over blocks of ``block`` steps of ``[..., T]`` values: ``[..., T // block]``.

    A block with any NaN (padding) step is NaN; a trailing partial block is dropped.
    """
    v = np.asarray(values, np.float64)
    n_blocks = v.shape[-1] // block
    v = v[..., : n_blocks * block]
    return v.reshape(v.shape[:-1] + (n_blocks, block)).sum(-1)


def _interval_rows(values: dict, lead: int, level, n_boot, seed):
    """Normal and bootstrap intervals of every ``[*lead, T]`` array of ``values`` at once.

    The metrics are stacked on one axis so a single bootstrap call (one set of resampling
    weights) serves them all; the draws depend only on the leading shape, so each metric's
    interval equals a separate call with the same seed.
    """
    names = list(values)
    v = np.stack([np.asarray(values[k], np.float64) for k in names], axis=lead)
    boot = hierarchical_bootstrap_ci if lead == 2 else bootstrap_ci
    nci = normal_ci(v, axes=lead, level=level)
    bci = boot(v, level=level, n_boot=n_boot, seed=seed)
    return names, nci, bci


def summarize_values(values: dict, *, lead: int, extra=None, level: float = 0.95,
                     n_boot: int = 2000, seed: int = 0) -> list[dict]:
    """Tidy rows of per-ordering step values.

    Args:
      values: ``{metric: [O, T]}`` (``lead=1``) or ``{metric: [L, O, T]}`` (``lead=2``:
        hierarchical bootstrap layouts -> orderings; normal CI pooled over L*O); NaN =
        padding (not counted).
      extra: dict of columns put first in every row (e.g. ``{"arm": ..., "n_rooms": ...}``).
      level, n_boot, seed: interval settings.

    Returns:
      one dict per metric x step: ``**extra, metric, step, mean, ci_low, ci_high,
      boot_low, boot_high, n`` (n = values used).
    """
    if lead not in (1, 2):
        raise ValueError(f"lead: expected 1 ([O, T]) or 2 ([L, O, T]), got {lead!r}")
    extra = dict(extra or {})
    names, nci, bci = _interval_rows(values, lead, level, n_boot, seed)
    rows = []
    for j, name in enumerate(names):
        for s in range(nci.mean.shape[-1]):
            rows.append({**extra, "metric": name, "step": s + 1,
                         "mean": float(nci.mean[j, s]), "ci_low": float(nci.low[j, s]),
                         "ci_high": float(nci.high[j, s]), "boot_low": float(bci.low[j, s]),
                         "boot_high": float(bci.high[j, s]), "n": int(nci.n[j, s])})
    return rows


def _block_rows(w, lead, extra, block, level, n_boot, seed):
    names, nci, bci = _interval_rows({"w": w}, lead, level, n_boot, seed)
    flat = w.reshape(-1, w.shape[-1])
    blocks = []
    for b in range(w.shape[-1]):
        col = flat[:, b][np.isfinite(flat[:, b])]
        q25, med, q75 = np.quantile(col, [0.25, 0.5, 0.75]) if col.size else (np.nan,) * 3
        blocks.append({**extra, "block": b + 1, "first_step": b * block + 1,
                       "last_step": (b + 1) * block, "mean": float(nci.mean[0, b]),
                       "ci_low": float(nci.low[0, b]), "ci_high": float(nci.high[0, b]),
                       "boot_low": float(bci.low[0, b]), "boot_high": float(bci.high[0, b]),
                       "q25": float(q25), "median": float(med), "q75": float(q75),
                       "n": int(nci.n[0, b])})
    return blocks


def summarize_blocks(wrong_visits, *, lead: int, extra=None, block: int = 10,
                     level: float = 0.95, n_boot: int = 2000, seed: int = 0) -> list[dict]:
    """Rows of wrong visits per block (:func:`block_sums` of ``[*lead, T]`` per-step values)."""
    w = block_sums(wrong_visits, block)
    return _block_rows(w, lead, dict(extra or {}), block, level, n_boot, seed)


def summarize(trace, *, arm: str = "arm", level: float = 0.95, n_boot: int = 2000,
              seed: int = 0, block: int = 10) -> tuple[list[dict], list[dict]]:
    """Tidy rows of every step metric and of the wrong-visit blocks.

    Args:
      trace: an ``EpisodeTrace`` with leading ``[O, T]`` (one layout) or
        ``[L, O, T]`` (stacked layouts: hierarchical bootstrap layouts ->
        orderings; normal CI pooled over L*O).
      arm: arm name written in each row.
      level, n_boot, seed: interval settings.
      block: block length for wrong visits.

    Returns:
      ``(step_rows, block_rows)``. ``step_rows``: one dict per metric x step with
      ``arm, metric, step, mean, ci_low, ci_high`` (normal approximation),
      ``boot_low, boot_high`` (percentile bootstrap) and ``n``.
      ``block_rows``: one per block with ``arm, block, first_step, last_step``,
      mean / interval fields as above plus the quartiles and median over
      orderings (``q25, median, q75``).
    """
    lead = np.asarray(trace.valid).ndim - 1
    if lead not in (1, 2):
        raise ValueError(f"trace: expected leading [O, T] or [L, O, T], got {np.shape(trace.valid)}")
    rows = summarize_values(per_ordering_metrics(trace), lead=lead, extra={"arm": arm},
                            level=level, n_boot=n_boot, seed=seed)
    w = wrong_visits_per_block(trace, block)
    blocks = _block_rows(w, lead, {"arm": arm}, block, level, n_boot, seed)
    return rows, blocks
