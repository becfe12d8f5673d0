"""The auto-encoder's training recipe options: schedule, time-shift augmentation, denoising."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl.nn import autoencoder as ae
from jaxssl.nn import training
from jaxssl.nn.model import variables

TINY = ae.AEConfig("tiny", tuple((k, s, c) for (k, s), c in
                                 zip(ae.GEOMETRY, (2, 2, 4, 4, 8, 8, 16, 256), strict=True)))


def test_cosine_schedule_matches_formula():
    f = training.lr_schedule(2e-3, "cosine", steps=100, warmup_steps=10)
    for i in (0, 5, 10, 37, 99, 100):
        if i < 10:
            want = 2e-3 * i / 10
        else:
            want = 2e-3 * 0.5 * (1 + math.cos(math.pi * (i - 10) / 90))
        assert float(f(i)) == pytest.approx(want, rel=1e-4, abs=1e-9)
    assert training.lr_schedule(1e-3) == 1e-3
    with pytest.raises(ValueError, match="schedule"):
        training.lr_schedule(1e-3, "step")
    with pytest.raises(ValueError, match="warmup_steps"):
        training.lr_schedule(1e-3, "cosine", steps=10, warmup_steps=10)


def test_augment_shift_matches_numpy_loop():
    rng = np.random.default_rng(0)
    x = rng.random((3, 255, 255)).astype(np.float32)
    key = jax.random.key(4)
    got = np.asarray(training.augment(key, jnp.asarray(x), max_shift=5))
    s = np.asarray(jax.random.randint(key, (3,), -5, 6))
    for b in range(3):
        want = np.empty_like(x[b])
        for c in range(255):
            want[:, c] = x[b, :, min(max(c - s[b], 0), 254)]
        np.testing.assert_array_equal(got[b], want)
    assert training.augment(key, x, max_shift=0) is x
    # jit and vmap invariance (one spectrum = a batch of one)
    j = np.asarray(jax.jit(lambda k, v: training.augment(k, v, max_shift=5))(key, x))
    np.testing.assert_array_equal(j, got)


def _spectra(n=12):
    rng = np.random.default_rng(1)
    f = np.linspace(0, 1, 255)[:, None]
    x = [np.clip(rng.uniform(0.3, 0.7) + 0.2 * np.sin(6 * f + rng.uniform(0, 3))
                 + 0.02 * rng.standard_normal((255, 255)), 0, 1) for _ in range(n)]
    return np.round(np.stack(x) * 255).astype(np.uint8)


def test_recipe_options_enter_the_cache_key_only_when_set(tmp_path):
    x = _spectra()
    kw = dict(config=TINY, lr=1e-2, steps=2, eval_every=2, val_fraction=0.25, progress=False,
              cache_dir=tmp_path)
    ae.train(jax.random.key(0), x, **kw)
    base = ae.train.last_summary["cache_key"]
    ae.train(jax.random.key(0), x, schedule="constant", warmup_steps=0, noise_std=0.0,
             max_shift=0, **kw)
    assert ae.train.last_summary["cache_key"] == base and ae.train.last_summary["cache_hit"]
    keys = set()
    for extra in (dict(schedule="cosine"), dict(noise_std=0.05), dict(max_shift=3)):
        p = ae.train(jax.random.key(0), x, **extra, **kw)
        s = ae.train.last_summary
        assert not s["cache_hit"] and s["cache_key"] != base
        assert all(s["hyper"][k] == v for k, v in extra.items())
        keys.add(s["cache_key"])
        assert np.all(np.isfinite(np.asarray(ae.encode(p, x[:2]))))
    assert len(keys) == 3


def test_recipe_arguments_are_checked():
    x = _spectra(4)
    kw = dict(config=TINY, steps=4, use_cache=False, progress=False)
    for bad, match in ((dict(schedule="linear"), "schedule"), (dict(noise_std=-0.1), "noise_std"),
                       (dict(max_shift=-1), "max_shift"), (dict(max_shift=300), "max_shift"),
                       (dict(schedule="cosine", warmup_steps=4), "warmup_steps")):
        with pytest.raises(ValueError, match=match):
            ae.train(jax.random.key(0), x, **bad, **kw)


@pytest.mark.parametrize("c_in,k,s", [(1, 5, 2), (3, 4, 2), (1, 2, 2)])
def test_conv_valid_matches_scipy(c_in, k, s):
    """The encoder's convolution (the single-channel fast path and the general one) against
    scipy's 2-D cross-correlation, strided."""
    from scipy.signal import correlate2d

    from jaxssl.nn.model import conv_valid

    rng = np.random.default_rng(3)
    x = rng.random((2, 31, 31, c_in))
    w = rng.standard_normal((k, k, c_in, 5))
    got = np.asarray(conv_valid(jnp.asarray(x, jnp.float32), jnp.asarray(w, jnp.float32), s,
                                fast=True))
    slow = np.asarray(conv_valid(jnp.asarray(x, jnp.float32), jnp.asarray(w, jnp.float32), s))
    np.testing.assert_allclose(slow, got, rtol=1e-5, atol=1e-5)
    n = (31 - k) // s + 1
    assert got.shape == (2, n, n, 5)
    for b in range(2):
        for o in range(5):
            full = sum(correlate2d(x[b, :, :, i], w[:, :, i, o], mode="valid") for i in range(c_in))
            np.testing.assert_allclose(got[b, :, :, o], full[::s, ::s][:n, :n], rtol=1e-5,
                                       atol=1e-5)
    # jit and vmap invariance
    j = np.asarray(jax.jit(conv_valid, static_argnums=(2, 3))(jnp.asarray(x, jnp.float32),
                                                              jnp.asarray(w, jnp.float32), s,
                                                              True))
    np.testing.assert_allclose(j, got, rtol=1e-6, atol=1e-6)
    v = np.asarray(jax.vmap(lambda xi: conv_valid(xi, jnp.asarray(w, jnp.float32), s, True))(
        jnp.asarray(x, jnp.float32)))
    np.testing.assert_allclose(v, got, rtol=1e-6, atol=1e-6)


def test_training_arithmetic_is_flax_conv_and_encode_agrees():
    """The model's default (training) path is flax.linen.Conv's arithmetic bit for bit; the
    fast spectrum layer of ``encode`` agrees to float32 rounding."""
    import flax.linen as nn

    class FlaxConvEncoder(nn.Module):
        cfg: ae.AEConfig

        @nn.compact
        def __call__(self, x):
            n = len(self.cfg.layers)
            for i, (k, s, c) in enumerate(self.cfg.layers):
                x = nn.Conv(c, (k, k), strides=(s, s), padding="VALID", use_bias=False,
                            name=f"conv{i}")(x)
                x = nn.BatchNorm(use_running_average=True, name=f"bn{i}")(x)
                x = nn.sigmoid(x) if i == n - 1 else nn.leaky_relu(x, self.cfg.slope)
            return x.reshape(x.shape[:-3] + (x.shape[-1],))

    p = ae.init(jax.random.key(2), TINY)
    x = jnp.asarray(_spectra(3), jnp.float32) / 255.0
    ref = FlaxConvEncoder(TINY).apply({"params": p.params["encoder"],
                                       "batch_stats": p.batch_stats["encoder"]}, x[..., None])
    slow = ae.AutoEncoder(TINY).apply(variables(p), x[..., None], method="encode")
    np.testing.assert_array_equal(np.asarray(slow), np.asarray(ref))
    np.testing.assert_allclose(np.asarray(ae.encode(p, x)), np.asarray(ref), atol=1e-5)
