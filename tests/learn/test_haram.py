"""HARAM vs scikit-multilearn-ng MLARAM, the thesis-equation reference, and the cluster layer."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl.learn import haram, run_ordering
from tests.reference import fuzzy_art, haram_loop


def clustered(seed, n, dim, n_rooms=3, per_room=2, noise=0.05, quant=False):
    """Samples around ``per_room`` random centres per room, clipped to [0, 1]."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.15, 0.85, (n_rooms, per_room, dim))
    rooms = rng.integers(0, n_rooms, n)
    which = rng.integers(0, per_room, n)
    X = np.clip(centres[rooms, which] + noise * rng.standard_normal((n, dim)), 0, 1)
    if quant:
        X = np.round(X * 255) / 255
    return X, rooms.astype(np.int32)


def orders_for(seed, n_orderings, n):
    rng = np.random.default_rng(seed)
    return np.stack([rng.permutation(n) for _ in range(n_orderings)]).astype(np.int32)


class _StableNumpy:
    """numpy with a stable argsort, for MLARAM's module namespace.

    MLARAM breaks ties between equal activations by ``numpy.argsort``, whose
    default quicksort (introsort) is not stable, so the order among ties is an
    implementation accident. With ``kind='stable'`` its reversed argsort tries
    tied nodes highest index first, the rule jaxssl implements.
    """

    def __getattr__(self, name):
        return getattr(np, name)

    @staticmethod
    def argsort(a, *args, **kwargs):
        return np.argsort(a, kind="stable")


@pytest.fixture
def mlaram_cls(monkeypatch):
    from skmultilearn.adapt import MLARAM, mlaram

    monkeypatch.setattr(mlaram, "numpy", _StableNumpy())
    return MLARAM


def _mlaram_fit(MLARAM, X, Y, vigilance, threshold):
    m = MLARAM(vigilance=vigilance, threshold=threshold)
    m.fit(X, Y.copy())  # MLARAM mutates y (node labels alias its rows)
    return m


@pytest.mark.parametrize("dim,vigilances,n", [(20, (0.8, 0.93), 32), (500, (0.9,), 24)])
def test_matches_mlaram(x64, mlaram_cls, dim, vigilances, n):
    X, rooms = clustered(dim, n, dim)
    Y = np.eye(3, dtype=np.int64)[rooms]
    orders = orders_for(1, 16, n)
    n_upd = 0
    for vig in vigilances:
        learner = haram(vigilance=vig, threshold=0.02, capacity=64, hierarchical=False)
        scores, st = jax.vmap(lambda o, lr=learner: run_ordering(lr, X, rooms, o))(orders)
        scores = np.asarray(scores)
        for i, order in enumerate(orders):
            # scores at every 3rd step of each ordering (a fresh fit per prefix)
            for t in [*range(1 + i % 3, n, 3), n]:
                m = _mlaram_fit(mlaram_cls, X[order[:t]], Y[order[:t]], vig, 0.02)
                if t < n:
                    if len(m.neurons) == 1:  # MLARAM's predict_proba fails on one node
                        ref = m.neurons[0].label.astype(float)  # what its formula gives
                    else:
                        ref = m.predict_proba(X[order[t]][None])[0]
                    np.testing.assert_allclose(scores[i, t], ref, rtol=0, atol=1e-10)
            k = int(st.n[i])
            assert k == len(m.neurons)
            np.testing.assert_array_equal(np.asarray(st.w[i, :k]), np.stack([q.vc for q in m.neurons]))
            np.testing.assert_array_equal(np.asarray(st.labels[i, :k]),
                                          np.stack([q.label for q in m.neurons]))
            n_upd += n - k
        assert not np.any(np.asarray(st.overflowed))
    assert n_upd > 0  # some samples resonated with existing nodes


def _reference_run(X, rooms, order, n_rooms, **kw):
    ref = haram_loop.ThesisHARAM(n_rooms, **kw)
    out = []
    for o in order:
        out.append(ref.scores(X[o]))
        ref.update(X[o], int(rooms[o]))
    return np.array(out), ref


THESIS_CASES = [
    dict(gamma=1.0, rho_phi=0.9, rho_r=1.0, lambda_phi=1.0, lambda_r=1.0),
    dict(gamma=0.6, rho_phi=0.88, rho_r=1.0, lambda_phi=0.5, lambda_r=1.0),
    dict(gamma=0.8, rho_phi=0.85, rho_r=0.3, lambda_phi=0.7, lambda_r=0.4),
]


@pytest.mark.parametrize("case,hier", [(0, False), (1, False), (2, False), (2, True)])
def test_thesis_rule_matches_reference(x64, case, hier):
    kw = dict(THESIS_CASES[case], alpha_phi=1e-3, alpha_r=0.5)
    n, dim = 30, 12
    X, rooms = clustered(100 + case, n, dim, noise=0.08)
    learner = haram(rule="thesis", capacity=40, hierarchical=hier, cluster_vigilance=0.8,
                    top_clusters=2, predict_alpha=1e-6, **kw)
    for order in orders_for(7, 3, n):
        scores, st = run_ordering(learner, X, rooms, order)
        ref_s, ref = _reference_run(X, rooms, order, 3, capacity=40, hierarchical=hier,
                                    cluster_vigilance=0.8, cluster_alpha=1e-6, top_clusters=2,
                                    **kw)
        k = len(ref.w)
        assert int(st.n) == k
        np.testing.assert_allclose(np.asarray(st.w[:k]), np.stack(ref.w), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(st.wr[:k]), np.stack(ref.v), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(st.room[:k]), ref.room)
        np.testing.assert_array_equal(np.asarray(st.count[:k]), ref.count)
        np.testing.assert_allclose(np.asarray(scores), ref_s, rtol=0, atol=1e-10)
        if hier:
            np.testing.assert_array_equal(np.asarray(st.cluster[:k]), ref.cluster)
            nc = len(ref.art.w)
            assert int(st.n_clusters) == nc
            np.testing.assert_allclose(np.asarray(st.cw[:nc]), np.stack(ref.art.w), atol=1e-12)


def test_thesis_overflow_matches_reference(x64):
    X, rooms = clustered(5, 20, 8, noise=0.1)
    kw = dict(gamma=0.9, alpha_phi=1e-3, alpha_r=0.5, rho_phi=0.97, rho_r=1.0, lambda_phi=0.6,
              lambda_r=1.0)
    order = np.arange(20)
    scores, st = run_ordering(haram(rule="thesis", capacity=5, hierarchical=False, **kw),
                              X, rooms, order)
    ref_s, ref = _reference_run(X, rooms, order, 3, capacity=5, **kw)
    assert int(st.overflow) == ref.overflow > 0 and bool(st.overflowed)
    np.testing.assert_allclose(np.asarray(st.w), np.stack(ref.w), atol=1e-12)
    np.testing.assert_array_equal(np.asarray(st.count), ref.count)
    np.testing.assert_allclose(np.asarray(scores), ref_s, atol=1e-10)


def test_mlaram_overflow_flag():
    X, rooms = clustered(3, 12, 6)
    rooms = (np.arange(12) % 2).astype(np.int32)
    learner = haram(vigilance=1.0, capacity=4, hierarchical=False)  # strict >1: never resonates
    _, st = run_ordering(learner, X, rooms, np.arange(12), n_rooms=3)
    assert int(st.n) == 4 and int(st.overflow) == 8 and bool(st.overflowed)
    # every sample was written somewhere, always into a node of its own room
    assert int(st.count.sum()) == 12
    np.testing.assert_array_equal(np.asarray(st.room), [0, 1, 0, 1])
    room0 = np.minimum(np.asarray(st.w[0, :6]), np.asarray(st.w[2, :6]))
    np.testing.assert_array_equal(room0, X[0::2].min(0).astype(np.float32))
    # a room without any node: counted, nothing written
    _, st2 = run_ordering(learner, X[:6], np.array([0, 0, 0, 0, 2, 2], np.int32), np.arange(6))
    assert int(st2.overflow) == 2 and int(st2.count.sum()) == 4


def test_hierarchical_exhaustive_equals_flat(x64):
    X, rooms = clustered(11, 40, 16, noise=0.08)
    flat = haram(vigilance=0.9, hierarchical=False)
    full = haram(vigilance=0.9, hierarchical=True, top_clusters=256)
    orders = orders_for(2, 4, 40)
    s0, st0 = jax.vmap(lambda o: run_ordering(flat, X, rooms, o))(orders)
    s1, st1 = jax.vmap(lambda o: run_ordering(full, X, rooms, o))(orders)
    np.testing.assert_array_equal(np.asarray(s0), np.asarray(s1))
    np.testing.assert_array_equal(np.asarray(st0.w), np.asarray(st1.w))
    assert int(st1.n_clusters.min()) > 3  # more clusters than the default top 3


def test_hierarchical_ranks_right_room_first():
    X, rooms = clustered(21, 200, 32, per_room=2, noise=0.04)
    learner = haram(vigilance=0.9, hierarchical=True, top_clusters=3, cluster_vigilance=0.7,
                    capacity=160)
    scores, st = run_ordering(learner, X[:150], rooms[:150], np.arange(150), n_rooms=3)
    assert int(st.n_clusters) > 3  # the layer actually prunes
    test = jax.vmap(lambda x: learner.scores(st, x))(jnp.asarray(X[150:]))
    acc = np.mean(np.argmax(np.asarray(test), 1) == rooms[150:])
    assert acc >= 0.95


def test_cluster_assignment_matches_fuzzy_art(x64):
    # vigilance 1 with the strict MLARAM test: every sample commits, so the
    # prototypes are the complement-coded inputs presented to the ART in order.
    X, rooms = clustered(31, 40, 10, noise=0.1)
    order = orders_for(4, 1, 40)[0]
    learner = haram(vigilance=1.0, hierarchical=True, cluster_vigilance=0.75, capacity=48)
    _, st = run_ordering(learner, X, rooms, order)
    art = fuzzy_art.FuzzyART(0.75, 1e-13)
    assign = [art.present(haram_loop.code(X[o])) for o in order]
    np.testing.assert_array_equal(np.asarray(st.cluster[:40]), assign)
    assert int(st.n_clusters) == len(art.w) > 1
    np.testing.assert_array_equal(np.asarray(st.cw[: len(art.w)]), np.stack(art.w))


@pytest.mark.parametrize("rule,kw,hier", [("mlaram", {}, True), ("thesis", {"gamma": 0.7}, False)])
def test_quantized_equals_float(x64, rule, kw, hier):
    X, rooms = clustered(41, 40, 24, noise=0.06, quant=True)  # multiples of 1/255
    orders = orders_for(5, 4, 40)
    # thresholds chosen so no ratio of integer overlaps hits them exactly: the
    # uint8 path is exact arithmetic, the float path rounds, so an exact tie at
    # a threshold could be decided differently.
    common = dict(vigilance=0.90371, rule=rule, hierarchical=hier, capacity=48,
                  cluster_vigilance=0.70137, **kw)
    f, q = haram(**common), haram(quantized=True, **common)
    sf, stf = jax.vmap(lambda o: run_ordering(f, X, rooms, o))(orders)
    Xq = np.round(X * 255).astype(np.uint8)
    sq, stq = jax.vmap(lambda o: run_ordering(q, Xq, rooms, o))(orders)
    assert stq.w.dtype == jnp.uint8
    wq = np.asarray(stq.w).astype(np.float64)
    d = X.shape[1]
    # the float path stores 1 - max(x); the uint8 path 255 - max(q)
    expect = np.concatenate([wq[..., :d] / 255, 1 - (255 - wq[..., d:]) / 255], axis=-1)
    np.testing.assert_array_equal(expect, np.asarray(stf.w))
    np.testing.assert_array_equal(np.asarray(stq.count), np.asarray(stf.count))
    np.testing.assert_array_equal(np.asarray(stq.cluster), np.asarray(stf.cluster))
    np.testing.assert_allclose(np.asarray(sq), np.asarray(sf), rtol=1e-12, atol=1e-12)
    # float inputs are rounded to the same uint8 codes
    sq2, _ = run_ordering(q, X, rooms, orders[0])
    np.testing.assert_array_equal(np.asarray(sq2), np.asarray(sq[0]))


def test_unseen_rooms_score_finite_and_zero():
    X, rooms = clustered(51, 10, 8)
    rooms = np.zeros(10, np.int32)
    for learner in (haram(capacity=16), haram(rule="thesis", gamma=0.5, capacity=16)):
        scores, _ = run_ordering(learner, X, rooms, np.arange(10), n_rooms=5)
        scores = np.asarray(scores)
        assert np.all(np.isfinite(scores))
        np.testing.assert_array_equal(scores[0], 0)  # before the first update
        np.testing.assert_array_equal(scores[1:, 1:], 0)  # rooms never seen
        assert np.all(scores[1:, 0] > 0)


def test_bad_parameters():
    with pytest.raises(ValueError, match="vigilance"):
        haram(vigilance=1.5)
    with pytest.raises(ValueError, match="rule"):
        haram(rule="art")
    with pytest.raises(ValueError, match="gamma"):
        haram(gamma=0.5)  # thesis keyword with the mlaram rule
    with pytest.raises(ValueError, match="unknown"):
        haram(rule="thesis", gama=0.5)
    with pytest.raises(ValueError, match="quantized"):
        haram(quantized=True, learning_rate=0.5)
    with pytest.raises(ValueError, match="capacity"):
        haram(capacity=0)


def test_runner_paths_agree(monkeypatch):
    """run_orderings (vmapped groups in a lax.map, split over threads, nodes that are
    copies of an input looked up in the per-bank table) == vmap(run_ordering) == the
    same learner with the table disabled, on data with both singleton and merged nodes."""
    import importlib

    from jaxssl.learn import run_orderings

    H = importlib.import_module("jaxssl.learn.haram_step")

    monkeypatch.setenv("JAXSSL_THREADS", "2")
    X, rooms = clustered(43, 40, 24, noise=0.06, quant=True)
    orders = orders_for(6, 7, 40)
    common = dict(vigilance=0.93, hierarchical=True, cluster_vigilance=0.7, quantized=True)
    q = haram(capacity=40, **common)
    s1, st1 = run_orderings(q, X, rooms, orders, batch_size=2)
    s2, st2 = jax.vmap(lambda o: run_ordering(q, X, rooms, o))(orders)
    monkeypatch.setattr(H, "_TABLE_MAX", 0)
    q0 = haram(capacity=41, **common)  # a distinct learner: traced without the table
    s3, st3 = run_orderings(q0, X, rooms, orders, batch_size=2)
    singles = np.asarray(st1.src) >= 0
    assert singles.any() and (~singles & (np.asarray(st1.count) > 1)).any()
    assert np.all(np.asarray(st3.src) == -1)
    for s in (s2, s3):
        np.testing.assert_array_equal(np.asarray(s1), np.asarray(s))
    for st in (st2, st3):
        np.testing.assert_array_equal(np.asarray(st1.w)[:, :40], np.asarray(st.w)[:, :40])
        np.testing.assert_array_equal(np.asarray(st1.count)[:, :40], np.asarray(st.count)[:, :40])


@pytest.mark.parametrize("kw", [
    # wide selection band (threshold) and a small capacity (overflow)
    dict(vigilance=0.9, threshold=0.3, capacity=12, hierarchical=False),
    # a full cluster layer, two clusters activated
    dict(vigilance=0.93, threshold=0.05, capacity=40, hierarchical=True, cluster_capacity=4,
         cluster_vigilance=0.75, top_clusters=2),
    dict(vigilance=0.9, threshold=0.02, capacity=40, hierarchical=True, cluster_vigilance=0.6,
         top_clusters=1),
])
def test_bounded_step_equals_full_pass(monkeypatch, kw):
    """The runners' bounded step (exact overlaps only for nodes and clusters whose
    table bounds leave an output open) == the full overlap pass, bit for bit."""
    import importlib

    from jaxssl.learn import run_orderings

    H = importlib.import_module("jaxssl.learn.haram_step")
    X, rooms = clustered(47, 40, 24, noise=0.08, per_room=3, quant=True)
    orders = orders_for(8, 8, 40)
    learner = haram(quantized=True, **kw)
    cap = kw["capacity"]
    s1, st1 = run_orderings(learner, X, rooms, orders, batch_size=4)
    monkeypatch.setattr(H, "_BOUNDED", False)
    jax.clear_caches()  # retrace the same learner without the bounds
    s0, st0 = run_orderings(learner, X, rooms, orders, batch_size=4)
    jax.clear_caches()
    np.testing.assert_array_equal(np.asarray(s1), np.asarray(s0))
    for f in ("w", "w_sum", "count", "room", "cluster", "src", "rep"):
        np.testing.assert_array_equal(np.asarray(getattr(st1, f))[:, :cap],
                                      np.asarray(getattr(st0, f))[:, :cap], err_msg=f)
    for f in ("n", "overflow", "n_clusters", "cluster_overflow"):
        np.testing.assert_array_equal(np.asarray(getattr(st1, f)), np.asarray(getattr(st0, f)))
    if kw["hierarchical"]:
        nc = min(cap, kw.get("cluster_capacity", cap))
        np.testing.assert_array_equal(np.asarray(st1.cw)[:, :nc], np.asarray(st0.cw)[:, :nc])
