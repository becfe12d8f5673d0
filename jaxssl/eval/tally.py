"""Bounded-memory statistics of many homes: exact integer tallies and a two-stage bootstrap.

A multi-home run keeps, per home and arm, only small integer results of its episodes
(:class:`HomeResult`: the visit that found the user, wrong visits, metres driven and
whether the detector fired, per ordering and step). :class:`Tally` folds homes in one at a
time; its memory does not depend on the number of homes, and the intervals it reports are
those of :func:`jaxssl.eval.metrics.summarize_values` / ``summarize_blocks``:

* every step metric is an integer per (home, ordering, step): hits are 0/1, the cumulative
  hit rate at step ``t`` is ``hits(1..t) / t`` (numerator kept), travel is kept in
  millimetres. Sums of such integers are exact in float64 below 2**53 (here < 1e12), so a
  tally does not depend on the order homes are added: runs of home ranges, resumed runs
  and Dask runs give bit-identical files;
* the normal interval pools every (home, ordering) value (sums of values and squares);
* the percentile bootstrap is two-stage (homes, then orderings within each drawn home) in
  its Poisson form: replicate ``b`` draws home ``l`` ``c ~ Poisson(1)`` times and its
  orderings ``n ~ Multinomial(c * O, 1/O)`` (the sum of ``c`` ordering resamples), from a
  generator seeded by ``(stats seed, home seed)`` alone, so a home's weights are the same
  whichever other homes run, and the same for every arm (paired comparison);
* wrong visits per block keep a histogram per block for the quartiles.

References: Davison & Hinkley, "Bootstrap Methods and their Application" (1997), sec. 3.8
(two-stage resampling); Hanley & MacGibbon, "Creating non-parametric bootstrap samples using
Poisson frequencies", Comput. Methods Programs Biomed. (2006); Chamandy et al., "Estimating
uncertainty for massive data streams", Google technical report (2012).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxssl.eval.metrics import STEP_METRICS
from jaxssl.eval.stats import z_value

__all__ = ["HomeResult", "home_result", "home_weights", "Tally", "TRAVEL_SCALE"]

#: Travel is tallied in integer millimetres.
TRAVEL_SCALE = 1000
_HIST = 256  # wrong visits per block: histogram bins (a block of 10 steps of <= 25 rooms)


class HomeResult(NamedTuple):
    """One home's episodes of one arm, padded to ``T`` steps (``k`` of them streamed).

    Attributes:
      hit_visit: int8 ``[O, T]``, 1-based visit that found the user (0: not found).
      wrong_visits: uint8 ``[O, T]``.
      travel: float32 ``[O, T]`` metres.
      found: bool ``[O, T]``, the detector fired.
      k: streamed steps (steps ``k..T-1`` are padding).
    """

    hit_visit: np.ndarray
    wrong_visits: np.ndarray
    travel: np.ndarray
    found: np.ndarray
    k: int


def home_result(trace, n_steps: int) -> HomeResult:
    """The :class:`HomeResult` of a ``jaxssl.explore.EpisodeTrace`` with leading ``[O, k]``
    (``k <= n_steps``), padded to ``n_steps``."""
    valid = np.asarray(trace.valid, bool)
    k = int(valid[0].sum()) if valid.size else 0
    if valid.ndim != 2 or not np.all(valid[:, :k]) or np.any(valid[:, k:]):
        raise ValueError(f"trace: expected [O, T] steps valid up to a common k, got valid of "
                         f"shape {valid.shape}")
    if k > n_steps:
        raise ValueError(f"trace: {k} streamed steps, more than n_steps = {n_steps}")
    hv = np.asarray(trace.hit_visit)[:, :k]
    wv = np.asarray(trace.wrong_visits)[:, :k]
    if hv.size and (hv.max() > 127 or wv.max() > 255):
        raise ValueError("trace: more than 127 rooms visited in one step")
    o = valid.shape[0]

    def pad(v, dtype):
        out = np.zeros((o, n_steps), dtype)
        out[:, :k] = v
        return out

    return HomeResult(pad(hv, np.int8), pad(wv, np.uint8),
                      pad(np.asarray(trace.travel, np.float32)[:, :k], np.float32),
                      pad(np.asarray(trace.found, bool)[:, :k], bool), k)


def _values(r: HomeResult, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer values ``[O, M*T]`` of the step metrics (order of ``STEP_METRICS``) and
    ``[O, T // block]`` wrong-visit block sums; padding steps are 0 (masked by ``k``)."""
    o, t = r.hit_visit.shape
    valid = np.arange(t) < r.k
    hv = r.hit_visit.astype(np.int64)
    first = (hv == 1) & valid
    second = (hv >= 1) & (hv <= 2) & valid
    wv = np.where(valid, r.wrong_visits, 0).astype(np.int64)
    travel = np.where(valid, np.rint(r.travel.astype(np.float64) * TRAVEL_SCALE), 0)
    vals = {"first_hit": first, "second_hit": second,
            "first_hit_cum": np.cumsum(first, 1) * valid,
            "second_hit_cum": np.cumsum(second, 1) * valid,
            "wrong_visits": wv, "travel": travel.astype(np.int64),
            "found": r.found & valid}
    v = np.concatenate([np.asarray(vals[m], np.int64) for m in STEP_METRICS], axis=1)
    nb = t // block
    blocks = wv[:, : nb * block].reshape(o, nb, block).sum(-1)
    return v, blocks


def home_weights(seed: int, home_seed: int, n_boot: int, n_orderings: int) -> np.ndarray:
    """Bootstrap counts ``[n_boot, O]`` float64 of one home's orderings: ``c ~ Poisson(1)``
    draws of the home, ``Multinomial(c * O, 1/O)`` orderings (see the module docstring)."""
    rng = np.random.default_rng([int(seed), 0x686F6D65, int(home_seed)])
    c = rng.poisson(1.0, n_boot)
    return rng.multinomial(c * n_orderings, np.full(n_orderings, 1.0 / n_orderings)
                           ).astype(np.float64)


class _Group:
    """Exact sums of one (arm, room count) group."""

    def __init__(self, n_metrics, n_steps, n_blocks, n_boot):
        f = n_metrics * n_steps
        self.s1 = np.zeros(f, np.int64)
        self.s2 = np.zeros(f, np.int64)
        self.n = np.zeros(n_steps, np.int64)
        self.b1 = np.zeros(n_blocks, np.int64)
        self.b2 = np.zeros(n_blocks, np.int64)
        self.bn = np.zeros(n_blocks, np.int64)
        self.hist = np.zeros((n_blocks, _HIST), np.int64)
        self.num = np.zeros((n_boot, f + n_blocks))
        self.den = np.zeros((n_boot, n_steps + n_blocks))
        self.homes = 0

    def add(self, other: _Group):
        for k in ("s1", "s2", "n", "b1", "b2", "bn", "hist", "num", "den"):
            setattr(self, k, getattr(self, k) + getattr(other, k))
        self.homes += other.homes


class Tally:
    """Running tallies of every arm and room count (and all homes pooled).

    Args:
      arms: arm names.
      n_orderings, n_steps: ``O`` and ``T`` of every :class:`HomeResult`.
      block: steps per wrong-visit block.
      n_boot, seed, level: bootstrap replicates, its seed, the interval level.
    """

    def __init__(self, arms, *, n_orderings: int, n_steps: int, block: int = 10,
                 n_boot: int = 2000, seed: int = 0, level: float = 0.95):
        self.arms = list(arms)
        self.o, self.t, self.block = int(n_orderings), int(n_steps), int(block)
        self.nb = self.t // self.block
        self.n_boot, self.seed, self.level = int(n_boot), int(seed), float(level)
        self.groups: dict = {}  # (arm, n_rooms) -> _Group
        self.m = len(STEP_METRICS)

    def _group(self, arm, r):
        g = self.groups.get((arm, r))
        if g is None:
            g = self.groups[(arm, r)] = _Group(self.m, self.t, self.nb, self.n_boot)
        return g

    def add_home(self, home_seed: int, n_rooms: int, results: dict) -> None:
        """Fold in one home: ``results`` maps every arm to its :class:`HomeResult`."""
        if set(results) != set(self.arms):
            raise ValueError(f"results: arms {sorted(results)}, expected {sorted(self.arms)}")
        w = home_weights(self.seed, home_seed, self.n_boot, self.o)
        copies = w.sum(1)  # c * O per replicate
        for arm, r in results.items():
            if r.hit_visit.shape != (self.o, self.t):
                raise ValueError(f"results[{arm!r}]: shape {r.hit_visit.shape}, expected "
                                 f"{(self.o, self.t)}")
            v, blocks = _values(r, self.block)
            g = self._group(arm, int(n_rooms))
            g.homes += 1
            valid = np.arange(self.t) < r.k
            bvalid = (np.arange(self.nb) + 1) * self.block <= r.k
            g.s1 += v.sum(0)
            g.s2 += (v * v).sum(0)
            g.n += self.o * valid
            bm = blocks * bvalid
            g.b1 += bm.sum(0)
            g.b2 += (bm * bm).sum(0)
            g.bn += self.o * bvalid
            if blocks.size and blocks.max() >= _HIST:
                raise ValueError(f"results[{arm!r}]: {blocks.max()} wrong visits in a block")
            for b in np.nonzero(bvalid)[0]:
                g.hist[b] += np.bincount(blocks[:, b], minlength=_HIST)
            g.num += w @ np.concatenate([v, bm], axis=1).astype(np.float64)
            g.den += copies[:, None] * np.concatenate([valid, bvalid]).astype(np.float64)

    def n_rooms(self) -> list[int]:
        """Room counts seen (sorted)."""
        return sorted({r for _, r in self.groups})

    def pooled(self, arm) -> _Group:
        """The tallies of ``arm`` over every room count."""
        g = _Group(self.m, self.t, self.nb, self.n_boot)
        for (a, _), x in sorted(self.groups.items(), key=lambda kv: kv[0][1]):
            if a == arm:
                g.add(x)
        return g

    def _scale(self):
        steps = np.arange(1, self.t + 1, dtype=np.float64)
        per = {"first_hit_cum": steps, "second_hit_cum": steps,
               "travel": np.full(self.t, float(TRAVEL_SCALE))}
        return np.concatenate([per.get(m, np.ones(self.t)) for m in STEP_METRICS])

    def _intervals(self, s1, s2, n, num, den, scale):
        """mean, normal low/high, bootstrap low/high of exact sums (``scale`` divides)."""
        nf = n.astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(n > 0, s1 / nf, np.nan) / scale
            ss = s2.astype(np.float64) - s1.astype(np.float64) ** 2 / np.maximum(nf, 1)
            var = np.where(n > 1, np.maximum(ss, 0) / (nf - 1), 0.0) / scale**2
            half = z_value(self.level) * np.sqrt(var / np.maximum(nf, 1))
            boot = num / den / scale
        a = (1 - self.level) / 2
        if np.isnan(boot).any():
            with np.errstate(invalid="ignore"):
                import warnings

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    lo, hi = np.nanquantile(boot, [a, 1 - a], axis=0)
        else:
            lo, hi = np.quantile(boot, [a, 1 - a], axis=0)
        return mean, mean - half, mean + half, lo, hi

    def step_rows(self, g: _Group, extra: dict) -> list[dict]:
        """steps.csv rows (as :func:`jaxssl.eval.metrics.summarize_values`) of a group."""
        f = self.m * self.t
        n = np.tile(g.n, self.m)
        den = np.tile(g.den[:, : self.t], (1, self.m))
        mean, lo, hi, blo, bhi = self._intervals(g.s1, g.s2, n, g.num[:, :f], den,
                                                 self._scale())
        rows = []
        for j, name in enumerate(STEP_METRICS):
            for s in range(self.t):
                i = j * self.t + s
                rows.append({**extra, "metric": name, "step": s + 1, "mean": float(mean[i]),
                             "ci_low": float(lo[i]), "ci_high": float(hi[i]),
                             "boot_low": float(blo[i]), "boot_high": float(bhi[i]),
                             "n": int(n[i])})
        return rows

    def block_rows(self, g: _Group, extra: dict) -> list[dict]:
        """blocks.csv rows (as :func:`jaxssl.eval.metrics.summarize_blocks`) of a group."""
        f = self.m * self.t
        mean, lo, hi, blo, bhi = self._intervals(g.b1, g.b2, g.bn, g.num[:, f:],
                                                 g.den[:, self.t:], np.ones(self.nb))
        rows = []
        for b in range(self.nb):
            q25, med, q75 = _hist_quantiles(g.hist[b], (0.25, 0.5, 0.75))
            rows.append({**extra, "block": b + 1, "first_step": b * self.block + 1,
                         "last_step": (b + 1) * self.block, "mean": float(mean[b]),
                         "ci_low": float(lo[b]), "ci_high": float(hi[b]),
                         "boot_low": float(blo[b]), "boot_high": float(bhi[b]),
                         "q25": q25, "median": med, "q75": q75, "n": int(g.bn[b])})
        return rows


def _hist_quantiles(hist, qs) -> list[float]:
    """``np.quantile`` (linear method) of the integers a histogram counts."""
    n = int(hist.sum())
    if n == 0:
        return [float("nan")] * len(qs)
    cum = np.cumsum(hist)

    def at(i):  # the i-th smallest value (0-based)
        return float(np.searchsorted(cum, i, side="right"))

    out = []
    for q in qs:
        h = (n - 1) * q
        lo = int(np.floor(h))
        hi = min(lo + 1, n - 1)
        out.append(at(lo) + (h - lo) * (at(hi) - at(lo)))
    return out
