"""scan_filled: a user's fill-bounded learner (declared ``bounded``) scans in chunks on
narrowed states and gives exactly the one-scan result."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.learn import Bounded, Learner, chunk_plan, run_ordering, scan

CAP = 40


class Protos(NamedTuple):
    """The first ``CAP`` samples as prototypes (slot ``t`` filled by update ``t``)."""

    w: jax.Array  # [CAP, dim]
    room: jax.Array  # [CAP], -1 empty
    n: jax.Array


def _init(dim, n_rooms):
    return Protos(jnp.zeros((CAP, dim)), jnp.full((CAP,), -1, jnp.int32), jnp.zeros((), jnp.int32))


def _update(s, x, room):
    k = jnp.minimum(s.n, s.w.shape[0] - 1)
    keep = s.n < s.w.shape[0]
    return Protos(s.w.at[k].set(jnp.where(keep, x, s.w[k])),
                  s.room.at[k].set(jnp.where(keep, room, s.room[k])), s.n + 1)


def _scores(s, x):
    d = jnp.where(s.room >= 0, -jnp.sum((s.w - x) ** 2, -1), -jnp.inf)
    oh = s.room[:, None] == jnp.arange(3)[None]
    best = jnp.max(jnp.where(oh, d[:, None], -jnp.inf), 0)
    return jnp.where(jnp.isfinite(best), best, -1e6)


BOUNDED = Bounded(capacity=lambda s: s.w.shape[0],
                  narrow=lambda s, k: Protos(s.w[:k], s.room[:k], s.n),
                  widen=lambda full, sub: Protos(full.w.at[:sub.w.shape[0]].set(sub.w),
                                                 full.room.at[:sub.w.shape[0]].set(sub.room),
                                                 sub.n))


def test_user_bounded_learner_chunked_equals_one_scan(monkeypatch):
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (70, 4)).astype(np.float32)
    rooms = rng.integers(0, 3, 70).astype(np.int32)
    order = rng.permutation(70).astype(np.int32)
    plain = Learner(_init, _update, _scores)
    bounded = Learner(_init, _update, _scores, bounded=BOUNDED)
    s0, st0 = run_ordering(plain, X, rooms, order, n_rooms=3)
    assert chunk_plan(plain, _init(4, 3), 70) == [(0, 70, None)]
    monkeypatch.setattr(scan, "_CHUNK_MIN_ELEMENTS", 0)
    assert chunk_plan(bounded, _init(4, 3), 70) == [(0, 32, 32), (32, 70, 40)]
    assert chunk_plan(plain, _init(4, 3), 70) == [(0, 70, None)]  # not declared: one scan
    s1, st1 = run_ordering(bounded, X, rooms, order, n_rooms=3)
    np.testing.assert_array_equal(np.asarray(s1), np.asarray(s0))
    for a, b in zip(st1, st0, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(st1.n) == 70 and np.all(np.asarray(st1.room) >= 0)  # filled past capacity
