"""The batched bank path (build_banks, JAX backend) against the per-sample build_bank."""

import dataclasses
import warnings

import numpy as np
import pytest

from jaxssl.data import build_bank, build_banks, load_bank


def _jax_scene(make_scene, seed):
    # ARCTIC excerpts: one signal length, so one mixing compile (synthetic wake words vary)
    s = make_scene(ray_tracing=True, rir_max_len_s=0.1)
    return dataclasses.replace(s, seed=seed,
                               acoustics=dataclasses.replace(s.acoustics, backend="jax"),
                               speech=dataclasses.replace(s.speech, source="arctic"))


@pytest.fixture(scope="module")
def pair(make_scene, tmp_path_factory):
    """Two layouts (sample seeds 0 and 1) built per sample and batched, in two caches."""
    scenes = [_jax_scene(make_scene, seed) for seed in (0, 1)]
    ref_root = tmp_path_factory.mktemp("per_sample")
    new_root = tmp_path_factory.mktemp("batched")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no sample may be dropped here
        ref = [build_bank(s, cache_dir=ref_root, progress=False) for s in scenes]
        new = build_banks(scenes, cache_dir=new_root, progress=False, layout_batch=1)
    return scenes, ref, new, new_root


def test_batched_equals_per_sample_path(pair):
    scenes, ref, new, _ = pair
    for s, a, b in zip(scenes, ref, new, strict=True):
        assert b.meta["pipeline"] == "batched" and not b.meta["cache_hit"]
        assert a.meta["bank_key"] == b.meta["bank_key"]  # the same cache entry
        assert a.meta["sample_index"] == b.meta["sample_index"] == list(range(s.n_samples))
        for f in ("room", "spot", "keys", "positions", "travel", "mic_xyz"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        assert a.meta["clips"] == b.meta["clips"]
        for k in a.features:
            assert a.features[k].dtype == b.features[k].dtype
            assert a.features[k].shape == b.features[k].shape
        # float32 round-off (RIRs batched differently, float32 mixing): GCC to 1e-3, the
        # uint8 spectra off by at most a few steps in a tiny fraction of the bins (log10 of
        # near-zero magnitudes amplifies the round-off)
        np.testing.assert_allclose(b.feature("gcc"), a.feature("gcc"), atol=1e-3)
        np.testing.assert_allclose(b.feature("gccfb"), a.feature("gccfb"), atol=2e-3)
        np.testing.assert_array_equal(b.features["geometry"], a.features["geometry"])
        d = np.abs(b.features["spectrum"].astype(int) - a.features["spectrum"].astype(int))
        assert np.mean(d > 1) < 1e-3 and np.mean(d) < 0.01, (np.mean(d > 1), np.mean(d))


def test_layouts_share_mixing_and_feature_chunks(pair, tmp_path):
    """Two layouts in one batch (mixing and feature chunks run across them) give the
    banks of one layout per batch (to float32 round-off; same samples, same draws)."""
    scenes, _, new, _ = pair
    both = build_banks(scenes, cache_dir=tmp_path, progress=False, layout_batch=2)
    for a, b in zip(new, both, strict=True):
        assert b.meta["layout_batch"] == 2 and a.meta["bank_key"] == b.meta["bank_key"]
        assert a.meta["sample_index"] == b.meta["sample_index"]
        assert a.meta["clips"] == b.meta["clips"]
        np.testing.assert_allclose(b.feature("gcc"), a.feature("gcc"), atol=1e-3)
        np.testing.assert_allclose(b.feature("gccfb"), a.feature("gccfb"), atol=2e-3)
        np.testing.assert_array_equal(b.features["geometry"], a.features["geometry"])
        d = np.abs(b.features["spectrum"].astype(int) - a.features["spectrum"].astype(int))
        assert np.mean(d > 1) < 1e-3, np.mean(d > 1)
    shares = [b.meta["cpu_seconds"]["mixing"] for b in both]
    assert all(v > 0 for v in shares)


def test_resume_and_paths(pair, tmp_path, monkeypatch):
    import shutil

    import jaxssl.data.batched as batched

    scenes, _, new, _ = pair
    # a cached layout is not rebuilt; a new one is (the cache now holds the first only)
    shutil.copy(new[0].meta["path"], tmp_path / "x.npz")
    (tmp_path / "banks").mkdir()
    shutil.move(tmp_path / "x.npz", tmp_path / "banks" / f"{new[0].meta['bank_key']}.npz")
    seen = []
    real = batched.render_layouts

    def spy(plans, **kw):
        seen.append(len(plans))
        return real(plans, **kw)

    monkeypatch.setattr(batched, "render_layouts", spy)
    out = build_banks(scenes, cache_dir=tmp_path, progress=False)
    assert out[0].meta["cache_hit"] and not out[1].meta["cache_hit"] and seen == [1]
    for a, b in zip(new, out, strict=True):
        np.testing.assert_array_equal(a.features["gcc"], b.features["gcc"])
    # keep=False: paths only, all hits now
    paths = build_banks(scenes, cache_dir=tmp_path, progress=False, keep=False)
    assert paths == [b.meta["path"] for b in out] and seen == [1]
    assert load_bank(paths[1]).meta["bank_key"] == out[1].meta["bank_key"]
    with pytest.raises(ValueError, match="scenes"):
        build_banks([], cache_dir=tmp_path)
    with pytest.raises(ValueError, match="layout_batch"):
        build_banks(scenes, cache_dir=tmp_path, layout_batch=0)
    with pytest.raises(ValueError, match="jobs"):
        build_banks(scenes, cache_dir=tmp_path, jobs=0)
    # jobs=2 (JAX backend): a spawned worker process plans the layouts (cache hits here:
    # the plumbing, not the compiles) and the paths come back in the scenes' order
    procs = build_banks(scenes, cache_dir=tmp_path, progress=False, jobs=2)
    assert [b.meta["path"] for b in procs] == paths and seen == [1]
    np.testing.assert_array_equal(procs[1].features["gcc"], out[1].features["gcc"])


def test_diffuse_noise_jax_equals_numpy_reference():
    import jax.numpy as jnp

    from jaxssl import arrays
    from jaxssl.data.batched import diffuse_noise_jax
    from jaxssl.scene import noise

    mic = arrays.uca(8, 0.05)
    fs, n = 16000, 3001
    a = noise.diffuse_mixing(mic, fs, 1024)
    ref = noise.diffuse_noise(np.random.default_rng(3), mic, n, fs, mixing=a)
    white = np.random.default_rng(3).standard_normal((8, n + 1024))
    out = np.asarray(diffuse_noise_jax(jnp.asarray(white, jnp.float32),
                                       jnp.asarray(a, jnp.float32), n))
    assert out.shape == ref.shape
    np.testing.assert_allclose(out, ref, atol=2e-5 * np.abs(ref).max())


def test_log_spectrum_frames_equals_log_spectrum():
    import jax.numpy as jnp

    from jaxssl.data.features import log_spectrum_frames
    from jaxssl.signal import log_spectrum

    rng = np.random.default_rng(0)
    x = rng.standard_normal((3, 8000)).astype(np.float32)
    x[1] *= np.linspace(0, 1, 8000, dtype=np.float32) ** 4  # a wide dynamic range
    x[2] = 0.25  # DC: all zeros by rule
    ref = np.asarray(log_spectrum(x, fs=16000))
    out = np.asarray(log_spectrum_frames(jnp.asarray(x), fs=16000))
    assert out.shape == (3, 255, 255)
    np.testing.assert_allclose(np.swapaxes(out, -1, -2), ref, atol=2e-5)
    assert np.all(out[2] == 0)


def test_gccfb_pairs_equals_gccfb():
    import jax.numpy as jnp

    from jaxssl import arrays, doa
    from jaxssl.data.features import gccfb_pairs

    rng = np.random.default_rng(1)
    x = rng.standard_normal((2, 4, 4000)).astype(np.float32)
    x[:, 1] = np.roll(x[:, 0], 3, axis=-1) + 0.3 * x[:, 1]  # a real delay between mics 0, 1
    x[0, 3] = 0.0  # a silent mic: its pairs' PHAT is 0 by rule
    pairs = arrays.mic_pairs(4)
    kw = dict(fs=16000, n_mels=20, fmin=100.0, fmax=8000.0, max_lag=8, nperseg=1024, hop=512)
    ref = np.stack([np.asarray(doa.gccfb(xi, pairs, **kw)) for xi in x])
    out = np.asarray(gccfb_pairs(jnp.asarray(x), **kw))
    assert out.shape == ref.shape == (2, 6, 20, 17)
    np.testing.assert_allclose(out, ref, atol=2e-6)
    assert np.all(out[0, [2, 4, 5]] == 0.5)  # pairs with the silent mic: no correlation


def test_gcc_all_pairs_equals_gcc_features():
    import jax.numpy as jnp

    from jaxssl import arrays, doa
    from jaxssl.data.features import gcc_all_pairs

    rng = np.random.default_rng(2)
    x = rng.standard_normal((2, 5, 3000)).astype(np.float32)
    x[:, 2] = np.roll(x[:, 0], -4, axis=-1) + 0.2 * x[:, 2]
    x[1, 4] = 0.0  # silence: flat GCC maps to zeros
    pairs = arrays.mic_pairs(5)
    ref = np.stack([np.asarray(doa.gcc_features(xi, pairs, max_lag=7)) for xi in x])
    out = np.asarray(gcc_all_pairs(jnp.asarray(x), max_lag=7))
    assert out.shape == ref.shape == (2, 10, 15)
    np.testing.assert_allclose(out, ref, atol=1e-5)
    assert np.argmax(out[0, 1]) == np.argmax(ref[0, 1])  # pair (0, 2): the delay's lag


def test_feature_fns_equal_reference_chunk_functions():
    """The batched path's jitted chunk functions vs the per-sample path's (stored dtypes)."""
    from jaxssl import arrays
    from jaxssl.data.bank import _feature_fns, feature_params
    from jaxssl.data.features import feature_fns

    rng = np.random.default_rng(3)
    x = rng.standard_normal((2, 6, 8000)).astype(np.float32)
    x[1] *= np.exp(-np.arange(8000) / 1500.0).astype(np.float32)
    p = feature_params(arrays.uca(6, 0.09), 16000)
    args = (("spectrum", "gcc", "gccfb"), 16000, 6, p["max_lag"],
            tuple(sorted(p["gccfb"].items())))
    new, ref = feature_fns(*args), _feature_fns(*args)
    for k in ("gcc", "gccfb"):
        np.testing.assert_allclose(np.asarray(new[k](x)), np.asarray(ref[k](x)), atol=1e-5)
    a, b = np.asarray(new["spectrum"](x)), np.asarray(ref["spectrum"](x)).astype(np.uint8)
    assert a.dtype == np.uint8 and a.shape == b.shape == (2, 6, 255, 255)
    d = np.abs(a.astype(int) - b.astype(int))
    assert d.max() <= 1 and np.mean(d > 0) < 1e-3  # a rounding step at most, rarely


def test_ae_feature_is_the_encoded_spectrum(pair, tmp_path):
    """Feature 'ae' (auto-encoder embeddings computed as the bank is built, spectra not
    kept) equals jaxssl.nn.autoencoder.encode of the same bank's uint8 spectra, on the
    batched and the per-sample path; the encoder's weights are part of the bank key."""
    import pickle

    import jax

    from jaxssl.data import bank_path
    from jaxssl.data.bank import host_encoder
    from jaxssl.nn import autoencoder as ae

    scenes, _, new, _ = pair
    enc = ae.init(jax.random.key(0), "compact")
    banks = build_banks(scenes, ("ae", "geometry"), cache_dir=tmp_path, progress=False,
                        layout_batch=2, encoder=enc)
    for b, ref in zip(banks, new, strict=True):
        assert set(b.features) == {"ae", "geometry"}  # no spectra stored
        want = np.asarray(ae.encode(enc, ref.features["spectrum"]))
        assert b.features["ae"].dtype == np.float32
        assert b.features["ae"].shape == ref.features["spectrum"].shape[:2] + (ae.EMBED_DIM,)
        np.testing.assert_allclose(b.features["ae"], want, atol=2e-5)
        assert b.meta["feature_params"]["ae"]["sha256"]
        np.testing.assert_array_equal(b.features["geometry"], ref.features["geometry"])
    one = build_bank(scenes[0], ("ae",), cache_dir=tmp_path, progress=False, encoder=enc)
    np.testing.assert_allclose(one.features["ae"], banks[0].features["ae"], atol=2e-5)
    # reloaded from the cache: the same arrays
    again = build_banks(scenes, ("ae", "geometry"), cache_dir=tmp_path, progress=False,
                        encoder=enc)
    assert all(a.meta["cache_hit"] for a in again)
    np.testing.assert_array_equal(again[1].features["ae"], banks[1].features["ae"])
    # another auto-encoder is another bank; the worker copy (NumPy leaves) is the same one
    other = ae.init(jax.random.key(1), "compact")
    p0 = bank_path(scenes[0], ("ae", "geometry"), cache_dir=tmp_path, encoder=enc)
    assert p0 != bank_path(scenes[0], ("ae", "geometry"), cache_dir=tmp_path, encoder=other)
    host = pickle.loads(pickle.dumps(host_encoder(enc)))
    assert p0 == bank_path(scenes[0], ("ae", "geometry"), cache_dir=tmp_path, encoder=host)
    assert p0.exists()


def test_ae_feature_needs_an_encoder(pair, tmp_path):
    scenes = pair[0]
    with pytest.raises(ValueError, match="'ae' .* needs encoder="):
        build_bank(scenes[0], ("ae", "gcc"), cache_dir=tmp_path, progress=False)
    with pytest.raises(TypeError, match="encoder: expected jaxssl.nn.autoencoder.AEParams"):
        build_banks(scenes, ("ae",), cache_dir=tmp_path, progress=False, encoder={"w": 1})


def test_pra_hybrid_setting_reaches_the_batched_path(make_scene, pair, tmp_path):
    """``acoustics.jax_pra_hybrid`` renders the same RIRs on both paths (GCC to float32
    round-off), under another bank key than the default's."""
    s0 = pair[0][0]
    s = dataclasses.replace(s0, acoustics=dataclasses.replace(s0.acoustics,
                                                              jax_pra_hybrid=True))
    feats = ("gcc", "geometry")
    a = build_bank(s, feats, cache_dir=tmp_path / "a", progress=False)
    (b,) = build_banks([s], feats, cache_dir=tmp_path / "b", progress=False, layout_batch=1)
    assert a.meta["bank_key"] == b.meta["bank_key"] != pair[1][0].meta["bank_key"]
    np.testing.assert_allclose(b.feature("gcc"), a.feature("gcc"), atol=1e-3)
    assert np.max(np.abs(a.feature("gcc") - pair[1][0].feature("gcc"))) > 1e-2
