"""jaxssl._parallel.over_cores: splitting a batch over threads gives f(*args) exactly."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl._parallel import n_workers, over_cores


@jax.jit
def _f(keys, w, x):
    # per-item work that depends on the item's key and data, plus an unsplit argument
    noise = jax.vmap(lambda k: jax.random.uniform(k, (3,)))(keys)
    return {"a": x * w + noise, "b": jnp.sum(x, axis=-1)}


@pytest.mark.parametrize("threads,n", [(1, 7), (2, 7), (3, 7), (4, 9), (8, 3)])
def test_over_cores_equals_direct(monkeypatch, threads, n):
    monkeypatch.setenv("JAXSSL_THREADS", str(threads))
    keys = jax.random.split(jax.random.key(0), n)
    x = jnp.asarray(np.random.default_rng(1).normal(size=(n, 3)), jnp.float32)
    w = jnp.float32(2.5)
    want = _f(keys, w, x)
    got = over_cores(_f, (keys, w, x), (True, False, True), min_per_part=1)
    for k in want:
        assert got[k].shape == want[k].shape
        np.testing.assert_array_equal(np.asarray(got[k]), np.asarray(want[k]))


def test_over_cores_axis_1(monkeypatch):
    monkeypatch.setenv("JAXSSL_THREADS", "2")
    x = jnp.arange(2 * 5 * 3.0).reshape(2, 5, 3)
    f = jax.jit(lambda x: (x * 2, x.sum(-1)))
    got = over_cores(f, (x,), (True,), axis=1, min_per_part=1)
    want = f(x)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))


def test_over_cores_errors(monkeypatch):
    with pytest.raises(ValueError, match="disagree"):
        over_cores(_f, (jnp.zeros(3), 1.0, jnp.zeros((4, 3))), (True, False, True))
    with pytest.raises(ValueError, match="split flags"):
        over_cores(_f, (jnp.zeros(3),), (True, False))
    monkeypatch.setenv("JAXSSL_THREADS", "zero")
    with pytest.raises(ValueError, match="JAXSSL_THREADS"):
        n_workers()
