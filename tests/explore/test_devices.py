"""run_episodes(sequential=True): whole vmapped groups per part and one SPMD program over
the CPU devices give exactly the previous path's (threads, remainder group) and the single
episodes' traces."""

import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from jaxssl.explore import EpisodeTrace, episode, run_episodes

ep = sys.modules["jaxssl.explore.batch"]

TRAVEL3 = np.array([[0, 4, 5, 7],
                    [4, 0, 3, 6],
                    [5, 3, 0, 2],
                    [7, 6, 2, 0]], np.float32)


def _inputs(n_layouts=3, n=12, n_orderings=5, pad_steps=True, seed=3):
    """Stacked layouts (the last with 2 rooms, room 2 masked), 1/255 features, orders
    with -1 padding steps in layout 0 when ``pad_steps``."""
    rng = np.random.default_rng(seed)
    X = rng.integers(0, 256, (n_layouts, n, 6)).astype(np.float32) / 255
    rooms = np.stack([np.arange(n) % (3 if l < n_layouts - 1 else 2)
                      for l in range(n_layouts)]).astype(np.int32)
    mask = np.ones((n_layouts, 3), bool)
    mask[-1, 2] = False
    travel_b = TRAVEL3.copy()
    travel_b[3, :] = travel_b[:, 3] = 0
    travel = np.stack([TRAVEL3] * (n_layouts - 1) + [travel_b])
    orders = np.stack([np.stack([rng.permutation(n) for _ in range(n_orderings)])
                       for _ in range(n_layouts)]).astype(np.int32)
    if pad_steps:
        orders[0, :, n - 3:] = -1
    return X, rooms, orders, travel, mask


def _haram(hierarchical=False):
    learn = pytest.importorskip("jaxssl.learn")
    return learn.haram(vigilance=0.9, capacity=12, hierarchical=hierarchical,
                       cluster_vigilance=0.6, top_clusters=1, quantized=True)


def _assert_same(a, b):
    for name in EpisodeTrace._fields:
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)),
                                      err_msg=name)


def _previous(monkeypatch, *args, **kwargs):
    monkeypatch.setattr(ep, "_SPMD", False)
    out = run_episodes(*args, **kwargs)
    monkeypatch.setattr(ep, "_SPMD", True)
    return out


@pytest.mark.parametrize("pad_steps", [True, False])
@pytest.mark.parametrize("batch_size", [4, 16])
def test_whole_groups_equal_previous_and_single_episodes(monkeypatch, pad_steps, batch_size):
    """15 episodes in groups of 4 (padded to 16, no remainder group) or of 15 (16 > 15):
    every field equals the previous path (groups of 4 + a remainder of 3) and the single
    jitted episodes; with and without padding steps (-1: the conditional-update path)."""
    lrn = _haram()
    X, rooms, orders, travel, mask = _inputs(pad_steps=pad_steps)
    key = jax.random.key(2)
    args = (key, lrn, X, rooms, orders, travel)
    kw = dict(room_mask=mask, sequential=True, batch_size=batch_size)
    tr = run_episodes(*args, **kw)
    _assert_same(tr, _previous(monkeypatch, *args, **kw))
    keys = jax.random.split(key, orders.shape[0] * orders.shape[1]).reshape(orders.shape[:2])
    one = jax.jit(lambda k, X, r, o, t, m: episode(k, lrn, X, r, o, t, room_mask=m,
                                                    always_found=not pad_steps))
    for l in range(orders.shape[0]):
        for o in (0, orders.shape[1] - 1):
            ref = one(keys[l, o], X[l], rooms[l], orders[l, o], travel[l], mask[l])
            got = jax.tree_util.tree_map(lambda a, l=l, o=o: np.asarray(a)[l, o], tr)
            _assert_same(got, ref)


def test_one_layout_whole_groups_equal_previous(monkeypatch):
    """Unstacked orders [O, T] (the single-scene runner): 7 orderings in groups of 3."""
    lrn = _haram(hierarchical=True)
    X, rooms, orders, travel, _ = _inputs(n_layouts=2, n_orderings=7, pad_steps=False)
    args = (jax.random.key(7), lrn, X[0], rooms[0], orders[0], travel[0])
    tr = run_episodes(*args, sequential=True, batch_size=3)
    assert np.asarray(tr.hit_visit).shape == (7, 12)
    _assert_same(tr, _previous(monkeypatch, *args, sequential=True, batch_size=3))
    _assert_same(tr, run_episodes(*args))  # one vmap over all orderings, no lax.map


_MULTI_DEVICE = r"""
import sys
import jax
import numpy as np
sys.path.insert(0, sys.argv[1])
import test_devices as T
from jaxssl.explore import run_episodes

assert jax.local_device_count() == 2
lrn = T._haram()
for pad_steps in (True, False):
    X, rooms, orders, travel, mask = T._inputs(n_layouts=3, n_orderings=7, pad_steps=pad_steps)
    args = (jax.random.key(4), lrn, X, rooms, orders, travel)
    kw = dict(room_mask=mask, sequential=True, batch_size=4)
    T.ep._SPMD = False
    prev = run_episodes(*args, **kw)  # threads, one jitted call per device
    T.ep._SPMD = True
    cur = run_episodes(*args, **kw)  # 21 episodes: 2 parts of 12 (3 groups of 4)
    T._assert_same(cur, prev)
    assert all(a.devices() == {jax.devices()[0]} for a in cur)
    # a second call with other keys and orders reuses the one compiled program
    run_episodes(jax.random.key(5), lrn, X, rooms, orders[:, ::-1], travel, **kw)
    always = not pad_steps
    spmd = T.ep._spmd(T.ep._program(lrn, always, 4, True, 7), 2, (True,) * 3 + (False,) * 5)
    assert spmd._cache_size() == 1, spmd._cache_size()
    one = run_episodes(*args[:2], X[0], rooms[0], orders[0], travel[0], sequential=True,
                       batch_size=3)
    T.ep._SPMD = False
    T._assert_same(one, run_episodes(*args[:2], X[0], rooms[0], orders[0], travel[0],
                                     sequential=True, batch_size=3))
    T.ep._SPMD = True
print("ok")
"""


def test_split_over_two_devices_equals_previous_path():
    """Two CPU devices: one SPMD program (compiled once) equals the previous per-device
    threads exactly, stacked (with and without padding steps) and unstacked; outputs on
    device 0."""
    pytest.importorskip("jaxssl.learn")
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAXSSL_THREADS="2",
               XLA_FLAGS=os.environ.get("XLA_FLAGS", "")
               + " --xla_force_host_platform_device_count=2")
    r = subprocess.run([sys.executable, "-c", _MULTI_DEVICE, os.path.dirname(__file__)],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-3000:]
