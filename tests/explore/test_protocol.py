"""The Learner protocol from outside the package: a user's own learner through run_episodes
equals a plain NumPy loop of the same rule and the same episode, and declared extras
(``step``) take their one path."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl.explore import Detector, run_episodes
from jaxssl.learn import Learner, run_ordering

TRAVEL3 = np.array([[0, 4, 5, 7],
                    [4, 0, 3, 6],
                    [5, 3, 0, 2],
                    [7, 6, 2, 0]], np.float64)
UNSEEN = -1e6  # score of a room without samples (finite, as the protocol asks)


class Centroids(NamedTuple):
    """A user's learner, not a jaxssl.learn.Learner: the nearest room centroid."""

    init: object
    update: object
    scores: object


def _init(dim, n_rooms):
    return jnp.zeros((n_rooms, dim)), jnp.zeros((n_rooms,))


def _update(state, x, room):
    sums, counts = state
    return sums.at[room].add(x), counts.at[room].add(1.0)


def _scores(state, x):
    sums, counts = state
    mean = sums / jnp.maximum(counts, 1.0)[:, None]
    return jnp.where(counts > 0, -jnp.sum((mean - x) ** 2, -1), UNSEEN)


CENTROIDS = Centroids(_init, _update, _scores)


def _numpy_episodes(X, rooms, orders, keys, p_detect, p_false):
    """The episode (rank by score, ties and the first step by the draws, visit until the
    detector fires, travel, update with the detected room) and the centroid rule as
    plain NumPy loops; the draws are the episode's ``uniform(key, (T, 2, R))``."""
    n_rooms = TRAVEL3.shape[0] - 1
    out = {k: [] for k in ("scores", "ranking", "hit_visit", "label", "travel")}
    for o, key in zip(orders, keys, strict=True):
        u = np.asarray(jax.random.uniform(key, (len(o), 2, n_rooms), dtype=jnp.float64))
        sums, counts, n_up = np.zeros((n_rooms, X.shape[1])), np.zeros(n_rooms), 0
        rows = {k: [] for k in out}
        for t, i in enumerate(o):
            x, r = X[i], rooms[i]
            s = np.array([-np.sum((sums[k] / max(counts[k], 1.0) - x) ** 2) if counts[k] > 0
                          else UNSEEN for k in range(n_rooms)])
            primary = -s if n_up > 0 else np.zeros(n_rooms)
            ranking = np.lexsort((u[t, 0], primary))
            fires = u[t, 1] < np.where(ranking == r, p_detect, p_false)
            found = bool(fires.any())
            pos = int(np.argmax(fires)) if found else n_rooms - 1
            label = int(ranking[pos]) if found else -1
            path = [0] + [int(k) + 1 for k in ranking[:pos + 1]] + [0]
            legs = zip(path[:-1], path[1:], strict=True)
            rows["travel"].append(sum(TRAVEL3[a, b] for a, b in legs))
            rows["hit_visit"].append(pos + 1 if found and label == r else 0)
            rows["label"].append(label)
            rows["ranking"].append(ranking)
            rows["scores"].append(s)
            if found:
                sums[label] += x
                counts[label] += 1
                n_up += 1
        for k in out:
            out[k].append(np.asarray(rows[k]))
    return {k: np.stack(v) for k, v in out.items()}


def _data(seed=0, n=18, dim=3):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.2, 0.8, (3, dim))
    rooms = (np.arange(n) % 3).astype(np.int32)
    X = np.clip(centres[rooms] + 0.15 * rng.standard_normal((n, dim)), 0, 1)
    orders = np.stack([rng.permutation(n) for _ in range(4)]).astype(np.int32)
    return X, rooms, orders


@pytest.mark.parametrize("p_detect, p_false", [(1.0, 0.0), (0.8, 0.1)])
def test_user_learner_equals_numpy_loop(x64, p_detect, p_false):
    """Perfect detector (the unconditional scores-then-update step) and a noisy one (the
    conditional update, false detections as label noise): every step's ranking, hit,
    label and travel equal the NumPy loop; scores to rounding."""
    X, rooms, orders = _data()
    key = jax.random.key(3)
    tr = run_episodes(key, CENTROIDS, X, rooms, orders, TRAVEL3,
                      detector=Detector(p_detect, p_false))
    ref = _numpy_episodes(X, rooms, orders, jax.random.split(key, len(orders)), p_detect,
                          p_false)
    for name in ("ranking", "hit_visit", "label"):
        np.testing.assert_array_equal(np.asarray(getattr(tr, name)), ref[name], err_msg=name)
    np.testing.assert_allclose(np.asarray(tr.travel), ref["travel"], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(tr.scores), ref["scores"], rtol=1e-12, atol=1e-12)
    if p_false:  # false detections and misses happened
        assert (ref["label"] >= 0).any() and (ref["label"] != rooms[orders]).any()
        assert (ref["label"] == -1).any()
    else:  # it learns (chance: 1/3): a non-trivial case
        assert (ref["hit_visit"][:, -6:] == 1).mean() > 0.6


def test_declared_step_is_the_perfect_detector_path(x64):
    """A declared ``step`` runs exactly when every step updates (perfect detector, no
    padding); otherwise scores then the conditional update. Here the step doubles the
    scores (the ranking is unchanged), which shows which path ran."""
    X, rooms, orders = _data(1)

    def step(state, x, room, i, table):
        assert table is None  # nothing declared to prepare
        return _update(state, x, room), 2 * _scores(state, x)

    with_step = Learner(_init, _update, _scores, step=step)
    key = jax.random.key(5)
    plain = run_episodes(key, CENTROIDS, X, rooms, orders, TRAVEL3)
    fused = run_episodes(key, with_step, X, rooms, orders, TRAVEL3)
    np.testing.assert_array_equal(np.asarray(fused.scores), 2 * np.asarray(plain.scores))
    np.testing.assert_array_equal(np.asarray(fused.ranking), np.asarray(plain.ranking))
    noisy = Detector(0.9, 0.0)
    np.testing.assert_array_equal(
        np.asarray(run_episodes(key, with_step, X, rooms, orders, TRAVEL3, detector=noisy).scores),
        np.asarray(run_episodes(key, CENTROIDS, X, rooms, orders, TRAVEL3, detector=noisy).scores))
    # the ordering runner uses the declared step too
    s, _ = run_ordering(with_step, X, rooms, orders[0])
    s0, _ = run_ordering(CENTROIDS, X, rooms, orders[0])
    np.testing.assert_array_equal(np.asarray(s), 2 * np.asarray(s0))


def test_not_a_learner_is_named():
    X, rooms, orders = _data()
    with pytest.raises(ValueError, match="learner: expected a jaxssl.learn.Learner"):
        run_episodes(jax.random.key(0), object(), X, rooms, orders, TRAVEL3)
    with pytest.raises(ValueError, match="learner: expected"):
        run_ordering((_init, _update), X, rooms, orders[0])
