"""jaxssl.data.mixing: the per-batch mixing against the per-sample mix_sample, the counter
noise generator against a NumPy loop and its target statistics, batch invariance."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxssl import arrays
from jaxssl.data import mixing
from jaxssl.scene import noise

FS = 16000


def _np_hash(x):
    x = x ^ (x >> np.uint32(16))
    x = x * np.uint32(0x7FEB352D)
    x = x ^ (x >> np.uint32(15))
    x = x * np.uint32(0x846CA68B)
    return x ^ (x >> np.uint32(16))


def _np_counter_normal(key, n):
    """A NumPy loop-free reference of counter_normal (float64 Box-Muller, numpy cos/sin)."""
    i = np.arange(n, dtype=np.uint32)
    k0, k1 = np.uint32(key[0]), np.uint32(key[1])
    with np.errstate(over="ignore"):
        a = _np_hash(_np_hash(i ^ k0) + k1)
        b = _np_hash(_np_hash(i + k1) ^ (k0 + np.uint32(0x9E3779B9)))
    u1 = ((a >> np.uint32(8)).astype(np.float64) + 1) * 2.0**-24
    u2 = (b >> np.uint32(8)).astype(np.float64) * 2.0**-24
    r = np.sqrt(-2 * np.log(u1))
    return r * np.cos(2 * np.pi * u2), r * np.sin(2 * np.pi * u2)


def test_counter_normal_equals_numpy_reference_and_is_normal():
    key = np.array([12345, 678], np.uint32)
    x, y = (np.asarray(v) for v in mixing.counter_normal(jnp.asarray(key), (4, 5000)))
    rx, ry = _np_counter_normal(key, 20000)
    np.testing.assert_allclose(x.ravel(), rx, atol=2e-5)
    np.testing.assert_allclose(y.ravel(), ry, atol=2e-5)
    for v in (x.ravel(), y.ravel()):
        assert stats.kstest(v, "norm").pvalue > 1e-3
        assert abs(v.mean()) < 0.03 and abs(v.var() - 1) < 0.04
    assert abs(np.corrcoef(x.ravel(), y.ravel())[0, 1]) < 0.03
    x2, _ = mixing.counter_normal(jnp.asarray([12346, 678], jnp.uint32), (4, 5000))
    assert abs(np.corrcoef(x.ravel(), np.asarray(x2).ravel())[0, 1]) < 0.03
    # pure function of (key, index): same key, same numbers, alone or in a vmapped batch
    keys = jnp.asarray(np.array([[1, 2], [12345, 678], [3, 4]], np.uint32))
    f = jax.jit(lambda k: mixing.counter_normal(k, (4, 5000))[0])
    v = jax.jit(jax.vmap(lambda k: mixing.counter_normal(k, (4, 5000))[0]))(keys)
    assert np.array_equal(np.asarray(v[1]), np.asarray(f(keys[1])))
    np.testing.assert_allclose(np.asarray(v[1]), x, atol=1e-6)  # eager: op by op


def test_counter_noise_cross_spectrum_is_the_mixing_target():
    mic = arrays.uca(4, 0.05)
    n = 512
    g_d, g_s = 0.3, 0.01
    b = noise.noise_mixing(mic, FS, n, g_d, g_s)
    keys = mixing.noise_keys(np.stack([np.arange(400), np.ones(400)], 1).astype(np.uint32))
    y = np.asarray(jax.jit(jax.vmap(lambda k: mixing.counter_noise(
        k, jnp.asarray(b, jnp.float32), n)))(keys), np.float64)  # [K, M, n]
    assert np.allclose(np.mean(y**2), g_d + g_s, rtol=0.03)
    spec = np.fft.rfft(y, axis=-1)
    cov = np.einsum("kmf,knf->fmn", spec, spec.conj()).real / len(y) / n  # [F, M, M]
    want = g_d * noise.diffuse_coherence(mic, np.fft.rfftfreq(n, 1 / FS)) + g_s * np.eye(4)
    band = slice(20, 120)  # average bins: each bin's estimate has 400 draws
    np.testing.assert_allclose(cov[band].mean(0), want[band].mean(0), atol=0.02)
    assert np.allclose(b @ np.swapaxes(b, 1, 2), want, atol=1e-9)


def _scene_and_rirs(n=6, taps=1200, m=4):
    from pathlib import Path

    from jaxssl.acoustics.rirs import rir_plan
    from jaxssl.scene import load_scene

    root = Path(__file__).resolve().parents[2]
    s = load_scene(root / "scenes" / "test_home.toml")
    s = dataclasses.replace(s, samples_per_spot=1, n_samples=n)
    plan = rir_plan(s)
    rng = np.random.default_rng(0)
    rirs = (rng.standard_normal((n, len(plan["mic_xyz"]), taps)) *
            np.exp(-np.arange(taps) / 200.0)).astype(np.float32)
    rirs[:, :, 30] += 1.0
    return s, plan, rirs


def test_numpy_draws_equal_mix_sample():
    from jaxssl.data.bank import mix_sample

    s, plan, rirs = _scene_and_rirs()
    out = mixing.mix_batch([s], [plan["keys"]], [plan["mic_xyz"]], [rirs], chunk=4)[0]
    assert out.dropped == [] and out.kept == list(range(6))
    for i in out.kept:
        rec, cut, info = mix_sample(plan["keys"][i], rirs[i].astype(np.float64),
                                    plan["mic_xyz"], s)
        np.testing.assert_allclose(out.cuts[i], cut, atol=2e-6)


def test_counter_draws_batch_invariant_and_levels():
    s, plan, rirs = _scene_and_rirs()
    keys, mic = plan["keys"], plan["mic_xyz"]
    one = mixing.mix_batch([s], [keys[:2]], [mic], [rirs[:2]], draws="counter", chunk=4)[0]
    both = mixing.mix_batch([s, s], [keys[2:], keys[:2]], [mic, mic], [rirs[2:], rirs[:2]],
                            draws="counter", chunk=16)
    # the same samples at other positions of a chunk of another shape: bit-identical cuts
    assert np.array_equal(one.cuts, both[1].cuts)
    assert one.clips == both[1].clips
    numpy_cuts = mixing.mix_batch([s], [keys[:2]], [mic], [rirs[:2]], chunk=4)[0].cuts
    assert not np.allclose(one.cuts, numpy_cuts)  # another random stream
    # the noise level: the LEAD_S silence holds only noise at g_d + g_s of the speech power
    from jaxssl.acoustics.rirs import TAG_SPEECH, sample_rng
    from jaxssl.scene.sources import LEAD_S, draw_speech

    srcs = [draw_speech(sample_rng(k, TAG_SPEECH), s.speech, s.fs, scene_path=s.path)[0]
            for k in keys]
    idx = [i for i, x in enumerate(srcs) if len(x) == len(srcs[0])]  # one chunk, one length
    src = np.stack([srcs[i] for i in idx])
    lead = int(round(LEAD_S * s.fs))
    g_d, g_s = 10 ** (-s.noise.snr_db / 10), 10 ** (s.noise.sensor_noise_db / 10)
    b = noise.noise_mixing(mic, s.fs, mixing.fast_len(src.shape[1] + rirs.shape[2] - 1), g_d,
                           g_s)
    rec, p, gain = mixing.mix_chunk(src, rirs[idx], s, b, lead=lead, draws="counter",
                                    keys=keys[idx])
    quiet = np.mean(np.asarray(rec)[:, :, :lead] ** 2, axis=(1, 2))
    np.testing.assert_allclose(quiet, np.asarray(p * gain**2) * (g_d + g_s), rtol=0.15)


def test_bad_input_names_the_argument():
    s, plan, rirs = _scene_and_rirs(n=2)
    args = ([s], [plan["keys"]], [plan["mic_xyz"]], [rirs])
    with pytest.raises(ValueError, match="draws"):
        mixing.mix_batch(*args, draws="philox")
    with pytest.raises(ValueError, match=r"rirs\[0\]"):
        mixing.mix_batch([s], [plan["keys"]], [plan["mic_xyz"]], [rirs[:1]])
    with pytest.raises(ValueError, match="leading zeros"):
        mixing.mix_chunk(np.ones((2, 100)), rirs, s, None, lead=10, draws="counter",
                         keys=plan["keys"])
    with pytest.raises(ValueError, match="keys"):
        mixing.mix_chunk(np.zeros((2, 100)), rirs, s, None, lead=10, draws="counter")
    with pytest.raises(ValueError, match="diffuse_gain"):
        noise.noise_mixing(plan["mic_xyz"], 16000, 64, -1.0, 0.0)
