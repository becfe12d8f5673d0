"""Metrics on a hand-computed toy trace; intervals vs scipy and bootstrap coverage."""

import numpy as np
import pytest
import scipy.stats

from jaxssl.eval import (
    bootstrap_ci,
    cumulative_hit_rate,
    hierarchical_bootstrap_ci,
    hit_rate,
    normal_ci,
    random_expectation,
    summarize,
    wrong_visits_per_block,
)
from jaxssl.explore import EpisodeTrace


def _toy_trace():
    """2 orderings x 4 steps, R = 3, perfect detector; the last step of ordering 1 is padding."""
    hit_visit = np.array([[2, 1, 3, 1],
                          [1, 1, 2, 0]])
    valid = np.array([[1, 1, 1, 1], [1, 1, 1, 0]], bool)
    n_visits = np.where(valid, hit_visit, 0)
    wrong = np.where(valid, hit_visit - 1, 0)
    travel = np.array([[10.0, 8.0, 12.0, 8.0], [6.0, 8.0, 9.0, 0.0]])
    T = hit_visit.shape
    z = np.zeros(T + (3,), np.int32)
    return EpisodeTrace(scores=z.astype(float), ranking=z, visits=z, n_visits=n_visits,
                        hit_visit=hit_visit, wrong_visits=wrong, found=valid, correct=valid,
                        label=np.zeros(T, int), room=np.zeros(T, int), sample=np.zeros(T, int),
                        travel=travel, valid=valid)


def test_toy_trace_by_hand():
    tr = _toy_trace()
    # per step first hit: ordering0 [0,1,0,1], ordering1 [1,1,0,-] -> [0.5, 1, 0, 1]
    np.testing.assert_allclose(hit_rate(tr, 1), [0.5, 1.0, 0.0, 1.0])
    # second hit: o0 [1,1,0,1], o1 [1,1,1,-] -> [1, 1, 0.5, 1]
    np.testing.assert_allclose(hit_rate(tr, 2), [1.0, 1.0, 0.5, 1.0])
    # cumulative first hit: o0 [0, 1/2, 1/3, 2/4], o1 [1, 1, 2/3, 2/3 (padding repeats)]
    np.testing.assert_allclose(cumulative_hit_rate(tr, 1),
                               [[0, 0.5, 1 / 3, 0.5], [1, 1, 2 / 3, 2 / 3]])
    np.testing.assert_allclose(hit_rate(tr, 1, cumulative=True),
                               [0.5, 0.75, 0.5, (0.5 + 2 / 3) / 2])
    # blocks of 2: o0 wrong [1,0,2,0] -> [1, 2]; o1 [0,0,1,0] -> [0, 1]
    np.testing.assert_array_equal(wrong_visits_per_block(tr, 2), [[1, 2], [0, 1]])
    np.testing.assert_array_equal(wrong_visits_per_block(tr, 3), [[3], [1]])  # partial dropped
    rows, blocks = summarize(tr, arm="toy", block=2, n_boot=200)
    get = {(r["metric"], r["step"]): r for r in rows}
    assert get[("first_hit", 1)]["mean"] == 0.5 and get[("first_hit", 1)]["n"] == 2
    assert get[("first_hit", 4)]["n"] == 1 and get[("first_hit", 4)]["mean"] == 1.0
    assert get[("travel", 3)]["mean"] == pytest.approx(10.5)
    assert get[("wrong_visits", 3)]["mean"] == pytest.approx(1.5)
    assert get[("second_hit_cum", 3)]["mean"] == pytest.approx((2 / 3 + 1) / 2)
    # normal interval of step 1 first hit: values [0, 1]: sd = 0.7071, half = 1.96*0.5
    r = get[("first_hit", 1)]
    assert r["ci_high"] - r["mean"] == pytest.approx(scipy.stats.norm.ppf(0.975) * 0.5)
    assert [b["mean"] for b in blocks] == [0.5, 1.5]
    assert blocks[1]["median"] == 1.5 and blocks[0]["first_step"] == 1


def test_random_expectation():
    assert random_expectation(3) == {"first_hit": 1 / 3, "second_hit": 2 / 3,
                                     "wrong_visits_per_sample": 1.0, "wrong_visits_per_10": 10.0}
    assert random_expectation(2)["second_hit"] == 1.0
    with pytest.raises(ValueError, match="n_rooms"):
        random_expectation(0)


def test_normal_ci_matches_scipy_and_masks():
    rng = np.random.default_rng(0)
    v = rng.normal(2.0, 1.5, (50, 3))
    ci = normal_ci(v)
    for j in range(3):
        lo, hi = scipy.stats.norm.interval(0.95, loc=v[:, j].mean(),
                                           scale=scipy.stats.sem(v[:, j]))
        assert ci.low[j] == pytest.approx(lo) and ci.high[j] == pytest.approx(hi)
    mask = np.ones_like(v, bool)
    mask[:10, 0] = False
    cm = normal_ci(v, mask)
    ref = normal_ci(v[10:, :1])
    assert cm.mean[0] == pytest.approx(ref.mean[0]) and cm.n[0] == 40
    assert cm.low[0] == pytest.approx(ref.low[0])


def test_bootstrap_agrees_with_scipy():
    rng = np.random.default_rng(1)
    v = rng.exponential(1.0, 80)
    ours = bootstrap_ci(v[:, None], n_boot=4000, seed=3)
    ref = scipy.stats.bootstrap((v,), np.mean, n_resamples=4000, method="percentile",
                                random_state=4).confidence_interval
    se = v.std() / np.sqrt(len(v))
    assert abs(ours.low[0] - ref.low) < 0.3 * se and abs(ours.high[0] - ref.high) < 0.3 * se


def test_bootstrap_ci_coverage_nominal():
    # Known distribution: Bernoulli(0.7) hit indicators over 100 orderings (like a hit rate).
    rng = np.random.default_rng(2)
    n_rep, covered = 600, 0
    for rep in range(n_rep):
        v = (rng.uniform(size=(100, 1)) < 0.7).astype(float)
        ci = bootstrap_ci(v, n_boot=1000, seed=rep)
        covered += ci.low[0] <= 0.7 <= ci.high[0]
    assert abs(covered / n_rep - 0.95) <= 0.03, covered / n_rep


def test_normal_ci_coverage_nominal():
    rng = np.random.default_rng(3)
    v = rng.normal(1.0, 2.0, (100, 2000))  # 2000 independent datasets of 100 values
    ci = normal_ci(v)
    cov = np.mean((ci.low <= 1.0) & (1.0 <= ci.high))
    assert abs(cov - 0.95) <= 0.03


def test_hierarchical_bootstrap_coverage_and_width():
    rng = np.random.default_rng(4)
    n_rep, covered, wider = 120, 0, 0
    for rep in range(n_rep):
        # layout effect sd 1, ordering noise sd 1: the flat bootstrap undercovers badly.
        v = 0.5 + rng.normal(0, 1, (30, 1, 1)) + rng.normal(0, 1, (30, 20, 1))
        h = hierarchical_bootstrap_ci(v, n_boot=400, seed=rep)
        f = bootstrap_ci(v.reshape(-1, 1), n_boot=400, seed=rep)
        covered += h.low[0] <= 0.5 <= h.high[0]
        wider += (h.high[0] - h.low[0]) > (f.high[0] - f.low[0])
    assert 0.88 <= covered / n_rep <= 0.995, covered / n_rep
    assert wider == n_rep
    assert h.n[0] == 600


def test_bad_level():
    with pytest.raises(ValueError, match="level"):
        normal_ci(np.zeros((3, 1)), level=1.5)
