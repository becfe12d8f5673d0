"""Exploration episodes: known answers, detector model, vmap == loop, masks, validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl.eval.metrics import wrong_visits_per_block
from jaxssl.eval.stats import normal_ci
from jaxssl.explore import Detector, episode, run_episodes

TRAVEL3 = np.array([[0, 4, 5, 7],
                    [4, 0, 3, 6],
                    [5, 3, 0, 2],
                    [7, 6, 2, 0]], np.float32)


def _bank(n_per_room=10, dim=4, n_rooms=3, seed=0):
    """Each room's samples identical, rooms distinct."""
    rng = np.random.default_rng(seed)
    protos = rng.uniform(0, 1, (n_rooms, dim)).astype(np.float32)
    rooms = np.repeat(np.arange(n_rooms), n_per_room)
    return protos[rooms], rooms.astype(np.int32)


def _orders(n_orderings, n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.permutation(n) for _ in range(n_orderings)]).astype(np.int32)


def _first_seen_mask(rooms, orders):
    """True at steps whose room already appeared earlier in the ordering."""
    seen = np.zeros(orders.shape, bool)
    for o in range(orders.shape[0]):
        s = set()
        for t, i in enumerate(orders[o]):
            seen[o, t] = rooms[i] in s
            s.add(rooms[i])
    return seen


def test_identical_room_bank_haram_first_hit_from_second_sample():
    learn = pytest.importorskip("jaxssl.learn")
    X, rooms = _bank()
    orders = _orders(64, len(rooms))
    tr = run_episodes(jax.random.key(1), learn.haram(), X, rooms, orders, TRAVEL3)
    seen = _first_seen_mask(rooms, orders)
    hv = np.asarray(tr.hit_visit)
    assert np.all(hv[seen] == 1)
    # Samples of a room never seen before can't be ranked first by an informed learner.
    assert np.mean(hv[~seen] == 1) < 0.6
    assert np.all(np.asarray(tr.label) == rooms[orders])


def test_identical_room_bank_toy_learner(nearest_learner):
    X, rooms = _bank()
    orders = _orders(64, len(rooms))
    tr = run_episodes(jax.random.key(0), nearest_learner, X, rooms, orders, TRAVEL3)
    seen = _first_seen_mask(rooms, orders)
    assert np.all(np.asarray(tr.hit_visit)[seen] == 1)
    assert np.all(np.asarray(tr.wrong_visits)[seen] == 0)


def _random_episodes(learner, X, rooms, n_orderings=10_000):
    orders = _orders(n_orderings, len(rooms), seed=3)
    tr = run_episodes(jax.random.key(0), learner, X, rooms, orders, TRAVEL3)
    return wrong_visits_per_block(tr, 10), np.asarray(tr.hit_visit)


def test_flat_scores_rank_randomly(constant_learner):
    # Flat scores: the episode's per-ordering, per-step random tie-breaking is the random guess.
    X, rooms = _bank()  # 30 samples, 3 rooms
    blocks, hv = _random_episodes(constant_learner, X, rooms)  # blocks [O, 3]
    ci = normal_ci(blocks.mean(1))
    assert ci.low <= 10.0 <= ci.high, (ci.low, ci.high)
    assert abs(np.mean(hv <= 2) - 2 / 3) < 0.005
    assert abs(np.mean(hv == 1) - 1 / 3) < 0.005


def test_random_learner_10k_orderings_expectations():
    learn = pytest.importorskip("jaxssl.learn")
    # jaxssl.learn.random_ranking draws from (key, update count, sample bits): orderings share
    # those draws, so its 10,000-ordering mean carries the noise of ~n_samples * n_steps
    # independent rankings (sd ~0.3 per 10 here) on top of the orderings' CI; distinct
    # samples are needed (identical samples would share one ranking per step).
    X, rooms = _bank()
    X = np.clip(X + np.random.default_rng(0).uniform(-0.05, 0.05, X.shape), 0, 1)
    blocks, hv = _random_episodes(learn.random_ranking(jax.random.key(5)), X.astype(np.float32),
                                  rooms)
    ci = normal_ci(blocks.mean(1))
    shared = 10 * 0.8165 / np.sqrt(X.shape[0] * X.shape[0])  # sd from the shared draws
    assert ci.low - 3 * shared <= 10.0 <= ci.high + 3 * shared, (ci.low, ci.high)
    assert abs(np.mean(hv <= 2) - 2 / 3) < 0.02
    assert abs(np.mean(hv == 1) - 1 / 3) < 0.02


def test_ranking_random_before_first_update(biased_learner):
    X, rooms = _bank()
    orders = _orders(10_000, len(rooms), seed=1)
    tr = run_episodes(jax.random.key(2), biased_learner, X, rooms, orders, TRAVEL3)
    first_room = np.asarray(tr.ranking)[:, 0, 0]
    freq = np.bincount(first_room, minlength=3) / len(first_room)
    np.testing.assert_allclose(freq, 1 / 3, atol=0.03)
    # After one update the learner's own (biased) ranking is used: room 0 first.
    assert np.all(np.asarray(tr.ranking)[:, 1:, 0] == 0)


def test_travel_and_visit_sequence_hand_computed(nearest_learner):
    X = np.array([[0.1, 0.1], [0.9, 0.9], [0.5, 0.1]], np.float32)
    rooms = np.array([0, 1, 2], np.int32)
    order = np.array([2, 0, 2, 1], np.int32)
    tr = episode(jax.random.key(3), nearest_learner, X, rooms, order, TRAVEL3)
    ranking, visits = np.asarray(tr.ranking), np.asarray(tr.visits)
    nv = np.asarray(tr.n_visits)
    for t in range(4):
        path = [0] + [int(r) + 1 for r in visits[t] if r >= 0] + [0]
        want = sum(TRAVEL3[a, b] for a, b in zip(path[:-1], path[1:], strict=False))
        assert float(tr.travel[t]) == pytest.approx(want)
        r = rooms[order[t]]
        assert visits[t][nv[t] - 1] == r
        assert list(visits[t][:nv[t]]) == list(ranking[t][:nv[t]])
        assert int(tr.hit_visit[t]) == list(ranking[t]).index(r) + 1
        assert int(tr.wrong_visits[t]) == nv[t] - 1
    fast = episode(jax.random.key(3), nearest_learner, X, rooms, order, TRAVEL3, always_found=True)
    for name in tr._fields:
        np.testing.assert_array_equal(np.asarray(getattr(tr, name)),
                                      np.asarray(getattr(fast, name)), err_msg=name)
    # Step 2 repeats sample 2, stored at step 0: found on the first visit.
    assert int(tr.hit_visit[2]) == 1 and float(tr.travel[2]) == pytest.approx(2 * 7)


def test_detector_never_fires_no_update_failure(biased_learner):
    X, rooms = _bank()
    orders = _orders(64, len(rooms))
    tr = run_episodes(jax.random.key(0), biased_learner, X, rooms, orders, TRAVEL3,
                      detector=Detector(p_detect=0.0, p_false=0.0))
    assert not np.any(np.asarray(tr.found))
    assert np.all(np.asarray(tr.label) == -1)
    assert np.all(np.asarray(tr.n_visits) == 3) and np.all(np.asarray(tr.wrong_visits) == 3)
    assert np.all(np.asarray(tr.hit_visit) == 0)
    # No update ever happened: every ranking stays random (room 0 first ~1/3 of the time).
    assert 0.15 < np.mean(np.asarray(tr.ranking)[..., 0] == 0) < 0.5
    # Full round trip through every room each time.
    assert np.all(np.asarray(tr.travel) > 0)


def test_detector_false_detection_labels_first_room(nearest_learner):
    X, rooms = _bank()
    orders = _orders(64, len(rooms))
    tr = run_episodes(jax.random.key(4), nearest_learner, X, rooms, orders, TRAVEL3,
                      detector=Detector(p_detect=1.0, p_false=1.0))
    ranking, label = np.asarray(tr.ranking), np.asarray(tr.label)
    room = rooms[orders]
    assert np.all(label == ranking[..., 0]) and np.all(np.asarray(tr.n_visits) == 1)
    wrong = label != room
    assert wrong.any()
    assert np.all(np.asarray(tr.correct) == ~wrong)
    assert np.all(np.asarray(tr.hit_visit)[wrong] == 0)
    assert np.all(np.asarray(tr.wrong_visits)[wrong] == 1)
    assert np.all(np.asarray(tr.found))


def test_detector_miss_rate(constant_learner):
    X, rooms = _bank()
    orders = _orders(10_000, len(rooms))
    tr = run_episodes(jax.random.key(9), constant_learner, X, rooms, orders, TRAVEL3,
                      detector=Detector(p_detect=0.7, p_false=0.0))
    found = np.asarray(tr.found)
    assert abs(found.mean() - 0.7) < 0.01
    assert np.all(np.asarray(tr.label)[found] == rooms[orders][found])
    assert np.all(np.asarray(tr.label)[~found] == -1)
    # Misses search every room.
    assert np.all(np.asarray(tr.n_visits)[~found] == 3)


def test_vmapped_equals_python_loop(nearest_learner):
    X, rooms = _bank(seed=2)
    X = np.clip(X + np.random.default_rng(0).uniform(-0.2, 0.2, X.shape), 0, 1).astype(np.float32)
    orders = _orders(64, len(rooms), seed=5)
    det = Detector(0.9, 0.05)
    key = jax.random.key(11)
    tr = run_episodes(key, nearest_learner, X, rooms, orders, TRAVEL3, detector=det)
    keys = jax.random.split(key, len(orders))
    one = jax.jit(lambda k, o: episode(k, nearest_learner, X, rooms, o, TRAVEL3, detector=det))
    for i in range(0, len(orders), 8):
        ref = one(keys[i], orders[i])
        for name in ref._fields:
            np.testing.assert_array_equal(np.asarray(getattr(tr, name))[i],
                                          np.asarray(getattr(ref, name)), err_msg=name)


def test_capacity_chunked_scan_equals_full(monkeypatch):
    learn = pytest.importorskip("jaxssl.learn")
    from jaxssl.learn import scan
    X, rooms = _bank(n_per_room=24, seed=4)  # 72 samples: chunks of 32, 64, 72 slots
    X = np.clip(X + np.random.default_rng(1).uniform(-0.3, 0.3, X.shape), 0, 1).astype(np.float32)
    order = _orders(1, len(rooms), seed=2)[0]
    lr = learn.haram(capacity=72, hierarchical=False)
    ref = jax.jit(lambda k, o: episode(k, lr, X, rooms, o, TRAVEL3))(jax.random.key(0), order)
    monkeypatch.setattr(scan, "_CHUNK_MIN_ELEMENTS", 1)
    assert len(scan.chunk_plan(lr, lr.init(4, 3), 72)) == 3
    got = jax.jit(lambda k, o: episode(k, lr, X, rooms, o, TRAVEL3))(jax.random.key(0), order)
    # always_found (perfect detector): unconditional updates, HARAM's fused scores+update.
    fast = jax.jit(lambda k, o: episode(k, lr, X, rooms, o, TRAVEL3, always_found=True))(
        jax.random.key(0), order)
    for name in ref._fields:
        np.testing.assert_array_equal(np.asarray(getattr(ref, name)),
                                      np.asarray(getattr(got, name)), err_msg=name)
        if name != "scores":
            np.testing.assert_array_equal(np.asarray(getattr(ref, name)),
                                          np.asarray(getattr(fast, name)), err_msg=name)
    np.testing.assert_allclose(np.asarray(ref.scores), np.asarray(fast.scores), rtol=1e-5,
                               atol=1e-6)


def test_chunked_orderings_equal_one_batch(nearest_learner):
    X, rooms = _bank(seed=2)
    orders = _orders(64, len(rooms), seed=5)
    key = jax.random.key(3)
    full = run_episodes(key, nearest_learner, X, rooms, orders, TRAVEL3)
    chunked = run_episodes(key, nearest_learner, X, rooms, orders, TRAVEL3, batch_size=24)
    seq = run_episodes(key, nearest_learner, X, rooms, orders, TRAVEL3, sequential=True)
    for name in full._fields:
        np.testing.assert_array_equal(np.asarray(getattr(full, name)),
                                      np.asarray(getattr(chunked, name)), err_msg=name)
        np.testing.assert_array_equal(np.asarray(getattr(full, name)),
                                      np.asarray(getattr(seq, name)), err_msg=name)


def test_mlp_two_orderings_at_a_time_equals_one_vmap():
    """The runner's MLP mode (jaxssl.eval.steps.episode_mode: sequential groups of 2
    orderings) gives the one-vmap results; noisy inputs so the rankings vary."""
    from jaxssl.eval.spec import ArmSpec
    from jaxssl.eval.steps import episode_mode
    from jaxssl.learn import online_mlp

    X, rooms = _bank(n_per_room=8, dim=96, seed=4)
    X = np.clip(X + np.random.default_rng(1).normal(0, 0.2, X.shape), 0, 1).astype(np.float32)
    orders = _orders(9, len(rooms), seed=6)
    lrn = online_mlp(hidden=16, learning_rate=1e-2, key=jax.random.key(0))
    key = jax.random.key(4)
    mode = episode_mode(ArmSpec(name="MLP", features=("ae",), mics=None, learner="mlp",
                                params=(), groups=()))
    assert mode == {"sequential": True, "batch_size": 2}
    full = run_episodes(key, lrn, X, rooms, orders, TRAVEL3)
    two = run_episodes(key, lrn, X, rooms, orders, TRAVEL3, **mode)
    assert len(np.unique(np.asarray(full.visits)[:, -1, 0])) > 1  # not one fixed ranking
    for name in full._fields:
        if name != "scores":
            np.testing.assert_array_equal(np.asarray(getattr(full, name)),
                                          np.asarray(getattr(two, name)), err_msg=name)
    np.testing.assert_allclose(np.asarray(full.scores), np.asarray(two.scores), rtol=1e-5,
                               atol=1e-6)


def test_room_mask_and_stacked_layouts(nearest_learner):
    # Layout A: 3 rooms; layout B: 2 rooms (room 2 masked, padded travel).
    Xa, ra = _bank(n_per_room=4, dim=4, seed=0)
    Xb, rb = _bank(n_per_room=6, dim=4, n_rooms=2, seed=1)
    travel_b = TRAVEL3.copy()
    travel_b[3, :] = travel_b[:, 3] = 0
    X = np.stack([Xa, Xb])
    rooms = np.stack([ra, rb])
    mask = np.array([[True, True, True], [True, True, False]])
    travel = np.stack([TRAVEL3, travel_b])
    orders = np.stack([_orders(5, 12, seed=0), _orders(5, 12, seed=1)])
    orders[0, :, 10:] = -1  # layout A streams only 10 samples: padding steps
    key = jax.random.key(5)
    tr = run_episodes(key, nearest_learner, X, rooms, orders, travel, room_mask=mask)
    assert np.asarray(tr.valid).shape == (2, 5, 12)
    assert not np.any(np.asarray(tr.visits)[1] == 2)
    assert np.all(np.asarray(tr.ranking)[1, ..., 2] == 2)  # masked room ranked last
    assert np.all(np.asarray(tr.n_visits)[1] <= 2)
    assert not np.any(np.asarray(tr.valid)[0, :, 10:])
    assert np.all(np.asarray(tr.n_visits)[0, :, 10:] == 0)
    assert np.all(np.asarray(tr.travel)[0, :, 10:] == 0)
    keys = jax.random.split(key, 10).reshape(2, 5)
    one = jax.jit(lambda k, X, r, o, t, m: episode(k, nearest_learner, X, r, o, t, room_mask=m))
    for l in range(2):
        for o in range(5):
            ref = one(keys[l, o], X[l], rooms[l], orders[l, o], travel[l], mask[l])
            np.testing.assert_array_equal(np.asarray(tr.hit_visit)[l, o], np.asarray(ref.hit_visit))
            np.testing.assert_allclose(np.asarray(tr.travel)[l, o], np.asarray(ref.travel))


@pytest.mark.parametrize("hierarchical", [False, True])
def test_haram_stacked_sequential_equals_single_episodes(hierarchical):
    """HARAM's fill-bounded loops under two vmaps (layouts x ordering groups), lax.map
    and the split over cores give exactly the single-episode results."""
    learn = pytest.importorskip("jaxssl.learn")
    rng = np.random.default_rng(3)
    X = rng.integers(0, 256, (2, 12, 6)).astype(np.float32) / 255
    rooms = np.stack([np.arange(12) % 3, np.arange(12) % 2]).astype(np.int32)
    mask = np.array([[True, True, True], [True, True, False]])
    travel_b = TRAVEL3.copy()
    travel_b[3, :] = travel_b[:, 3] = 0
    travel = np.stack([TRAVEL3, travel_b])
    orders = np.stack([_orders(5, 12, seed=0), _orders(5, 12, seed=1)])
    lrn = learn.haram(vigilance=0.9, capacity=12, hierarchical=hierarchical,
                      cluster_vigilance=0.6, top_clusters=1, quantized=True)
    key = jax.random.key(2)
    tr = run_episodes(key, lrn, X, rooms, orders, travel, room_mask=mask, sequential=True,
                      batch_size=2)
    keys = jax.random.split(key, 10).reshape(2, 5)
    one = jax.jit(lambda k, X, r, o, t, m: episode(k, lrn, X, r, o, t, room_mask=m,
                                                    always_found=True))
    for l in range(2):
        for o in range(5):
            ref = one(keys[l, o], X[l], rooms[l], orders[l, o], travel[l], mask[l])
            np.testing.assert_array_equal(np.asarray(tr.hit_visit)[l, o],
                                          np.asarray(ref.hit_visit))
            np.testing.assert_array_equal(np.asarray(tr.scores)[l, o], np.asarray(ref.scores))


def test_no_recompile_per_ordering(nearest_learner):
    X, rooms = _bank()
    orders = _orders(64, 30)
    run_episodes(jax.random.key(0), nearest_learner, X, rooms, orders, TRAVEL3)
    from jaxssl.explore.batch import _program
    from jaxssl.learn import as_learner
    # perfect detector (unconditional updates), 64 episodes in one group, one layout
    f = _program(as_learner(nearest_learner), True, 64, False, 64)
    before = f._cache_size()
    run_episodes(jax.random.key(1), nearest_learner, X, rooms, _orders(64, 30, seed=4), TRAVEL3)
    assert f._cache_size() == before


@pytest.mark.parametrize("kwargs, match", [
    (dict(rooms=np.array([0, 1, 3])), "rooms"),
    (dict(X=np.full((3, 2), 1.5, np.float32)), "X"),
    (dict(orders=np.array([[0, 1, 3]])), "orders"),
    (dict(travel=np.zeros((3, 4), np.float32)), "travel"),
    (dict(detector=Detector(p_detect=1.2)), "p_detect"),
    (dict(X=np.array([[np.nan, 0], [0, 0], [0, 0]], np.float32)), "X"),
])
def test_bad_inputs_raise_before_jit(constant_learner, kwargs, match):
    args = dict(X=np.zeros((3, 2), np.float32), rooms=np.array([0, 1, 2]),
                orders=np.array([[0, 1, 2]]), travel=TRAVEL3, detector=Detector())
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        run_episodes(jax.random.key(0), constant_learner, args["X"], args["rooms"],
                     args["orders"], args["travel"], detector=args["detector"])


def test_jnp_inputs_and_x64(nearest_learner, x64):
    X, rooms = _bank(n_per_room=3, dim=3)
    tr = run_episodes(jax.random.key(0), nearest_learner, jnp.asarray(X, jnp.float64), rooms,
                      _orders(4, 9), TRAVEL3.astype(np.float64))
    assert tr.travel.dtype == jnp.float64
