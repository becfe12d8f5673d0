"""random_ranking, frequency_prior and online_mlp."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from jaxssl.learn import frequency_prior, online_mlp, random_ranking, run_ordering


def test_random_ranking_uniform():
    learner = random_ranking(jax.random.key(0))
    n, R = 10_000, 3
    X = np.random.default_rng(0).random((n, 4)).astype(np.float32)
    st = learner.init(4, R)
    s = jax.vmap(lambda x, t: learner.scores(st._replace(step=t), x))(jnp.asarray(X),
                                                                     jnp.arange(n))
    order = np.argsort(-np.asarray(s), axis=1)
    perms = {p: i for i, p in enumerate(itertools.permutations(range(R)))}
    counts = np.bincount([perms[tuple(o)] for o in order], minlength=len(perms))
    assert scipy.stats.chisquare(counts).pvalue > 1e-3
    first = np.bincount(order[:, 0], minlength=R)
    assert scipy.stats.chisquare(first).pvalue > 1e-3
    # deterministic, and different orderings of the same samples differ
    s1, _ = run_ordering(learner, X[:20], np.zeros(20, np.int32), np.arange(20), n_rooms=R)
    s2, _ = run_ordering(learner, X[:20], np.zeros(20, np.int32), np.arange(20), n_rooms=R)
    s3, _ = run_ordering(learner, X[:20], np.zeros(20, np.int32), np.arange(20)[::-1],
                         n_rooms=R)
    np.testing.assert_array_equal(np.asarray(s1), np.asarray(s2))
    assert not np.array_equal(np.asarray(s1), np.asarray(s3))


def test_frequency_prior_counts():
    rooms = np.array([2, 0, 2, 1, 2, 0], np.int32)
    X = np.zeros((6, 3), np.float32)
    s, st = run_ordering(frequency_prior(), X, rooms, np.arange(6), n_rooms=4)
    expect = np.zeros((6, 4))
    for t in range(1, 6):
        expect[t] = np.bincount(rooms[:t], minlength=4)
    np.testing.assert_array_equal(np.asarray(s), expect)
    np.testing.assert_array_equal(np.asarray(st.counts), [2, 1, 3, 0])


def test_online_mlp_learns_separable_in_one_pass():
    rng = np.random.default_rng(0)
    dim, n = 8, 900
    W = rng.standard_normal((dim, 3))
    X = rng.random((n, dim)).astype(np.float32)
    rooms = np.argmax((X - 0.5) @ W, axis=1).astype(np.int32)
    margin = np.sort((X - 0.5) @ W, axis=1)
    keep = (margin[:, -1] - margin[:, -2]) > 0.1  # a clear margin
    X, rooms = X[keep], rooms[keep]
    n_train = len(X) * 2 // 3
    learner = online_mlp(hidden=32, learning_rate=1e-2, steps_per_sample=2, replay=8,
                         key=jax.random.key(1))
    _, st = run_ordering(learner, X[:n_train], rooms[:n_train], np.arange(n_train), n_rooms=3)
    p = jax.vmap(lambda x: learner.scores(st, x))(jnp.asarray(X[n_train:]))
    np.testing.assert_allclose(np.asarray(p).sum(1), 1, rtol=1e-5)
    acc = np.mean(np.argmax(np.asarray(p), 1) == rooms[n_train:])
    assert acc >= 0.95, acc
    # the defaults (sklearn's partial_fit setting) also run and update
    default = online_mlp(key=jax.random.key(2))
    s, st2 = run_ordering(default, X[:10], rooms[:10], np.arange(10), n_rooms=3)
    assert np.all(np.isfinite(np.asarray(s))) and int(st2.step) == 10
