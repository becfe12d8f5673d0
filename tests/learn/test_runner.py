"""run_ordering / run_orderings (vmap, jit reuse, chunked prefix) and validate."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl.learn import Learner, fill_chunks, haram, run_ordering, run_orderings, scan, validate
from jaxssl.learn import runner as R


def data(seed=0, n=24, dim=10, n_rooms=3):
    rng = np.random.default_rng(seed)
    c = rng.uniform(0.2, 0.8, (n_rooms, dim))
    rooms = rng.integers(0, n_rooms, n).astype(np.int32)
    X = np.clip(c[rooms] + 0.07 * rng.standard_normal((n, dim)), 0, 1).astype(np.float32)
    return X, rooms


def test_vmap_equals_python_loop():
    X, rooms = data()
    learner = haram(vigilance=0.9, capacity=32)
    rng = np.random.default_rng(1)
    orders = np.stack([rng.permutation(24) for _ in range(4)]).astype(np.int32)
    vs, vst = jax.vmap(lambda o: run_ordering(learner, X, rooms, o))(orders)
    bs, bst = run_orderings(learner, X, rooms, orders, batch_size=3)  # lax.map of vmaps
    np.testing.assert_array_equal(np.asarray(bs), np.asarray(vs))
    # a Python loop over orderings and steps, scores taken before each update
    scores, update = jax.jit(learner.scores), jax.jit(learner.update)
    for i, o in enumerate(orders):
        state = learner.init(10, 3)
        for t, j in enumerate(o):
            np.testing.assert_array_equal(np.asarray(scores(state, X[j])), np.asarray(vs[i, t]))
            state = update(state, X[j], rooms[j])
        for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(vst), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b[i]))


def test_vmap_does_not_recompile():
    X, rooms = data()
    base = haram(vigilance=0.9, capacity=32, hierarchical=False)
    traces = []

    def init(dim, n_rooms):
        traces.append(1)
        return base.init(dim, n_rooms)

    learner = Learner(init, base.update, base.scores)
    f = jax.vmap(lambda o: run_ordering(learner, X, rooms, o)[0])
    rng = np.random.default_rng(2)
    for _ in range(3):
        f(np.stack([rng.permutation(24) for _ in range(7)]).astype(np.int32))
    f(np.stack([rng.permutation(24) for _ in range(7)]).astype(np.int32))
    assert len(traces) == 1


def test_chunked_prefix_equals_full_scan(monkeypatch):
    X, rooms = data(3, n=70, dim=6)
    learner = haram(vigilance=0.995, capacity=48, hierarchical=True, top_clusters=2)
    assert fill_chunks(70, 48) == [(0, 32, 32), (32, 70, 48)]
    order = jnp.asarray(np.random.default_rng(4).permutation(70), jnp.int32)
    s_full, st_full = R._ordering(learner, jnp.asarray(X), jnp.asarray(rooms), order, 3)
    assert len(scan.chunk_plan(learner, learner.init(6, 3), 70)) == 1  # small: one scan
    monkeypatch.setattr(scan, "_CHUNK_MIN_ELEMENTS", 0)
    assert len(scan.chunk_plan(learner, learner.init(6, 3), 70)) == 2
    s, st = jax.jit(R._ordering, static_argnums=(0, 4))(learner, jnp.asarray(X),
                                                        jnp.asarray(rooms), order, 3)
    assert int(st.overflow) > 0  # the last chunk runs at full capacity
    np.testing.assert_array_equal(np.asarray(s), np.asarray(s_full))
    for a, b in zip(jax.tree.leaves(st), jax.tree.leaves(st_full), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_validate_errors():
    X, rooms = data()
    Xo, ro = validate(X, rooms, 3, dim=10)
    assert ro.dtype == np.int32 and Xo.shape == (24, 10)
    bad = X.copy()
    bad[3, 2] = 1.2
    with pytest.raises(ValueError, match=r"X: values must lie in \[0, 1\]"):
        validate(bad, rooms, 3)
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="X: contains 1 non-finite"):
        validate(bad, rooms, 3)
    with pytest.raises(ValueError, match="rooms: labels must lie in"):
        validate(X, np.where(rooms == 2, 3, rooms), 3)
    with pytest.raises(ValueError, match="rooms: labels must lie in"):
        validate(X, rooms - 1, 3)
    with pytest.raises(ValueError, match="X: expected feature dimension 12"):
        validate(X, rooms, 3, dim=12)
    with pytest.raises(ValueError, match="rooms: expected one label per sample"):
        validate(X, rooms[:-1], 3)
    with pytest.raises(ValueError, match="X: expected rank 2"):
        validate(X[0], rooms, 3)
    with pytest.raises(ValueError, match="order: indices"):
        validate(X, rooms, 3, order=np.array([0, 24]))
    # the runners validate before jit
    learner = haram(capacity=8)
    with pytest.raises(ValueError, match="X: contains"):
        run_ordering(learner, bad, rooms, np.arange(24))
    with pytest.raises(ValueError, match="rooms: labels"):
        run_ordering(learner, X, rooms, np.arange(24), n_rooms=2)
    with pytest.raises(ValueError, match="order"):
        run_orderings(learner, X, rooms, np.arange(24))
