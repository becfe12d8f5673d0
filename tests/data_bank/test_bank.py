"""build_bank end to end on the test home; cache behaviour; drops; stacking; the CLI."""

import shutil
import warnings

import numpy as np
import pytest

import jaxssl.data.bank as bank_mod
from jaxssl.data import build_bank, load_bank, stack_banks


@pytest.fixture(scope="module")
def built(make_scene, tmp_path_factory):
    root = tmp_path_factory.mktemp("cache")
    scene = make_scene()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no sample may be dropped here
        bank = build_bank(scene, jobs=1, cache_dir=root, progress=False)
    return scene, bank, root


def test_shapes_dtypes_ranges_labels(built):
    scene, b, _ = built
    n, m = scene.n_samples, scene.array.n_mics
    p = m * (m - 1) // 2
    lag = b.meta["feature_params"]["max_lag"]
    assert lag == round(0.18 * 16000 / 343)  # largest mic distance = the UCA diameter
    assert b.n_samples == n and b.meta["n_dropped"] == 0 and not b.meta["cache_hit"]
    assert b.features["spectrum"].shape == (n, m, 255, 255)
    assert b.features["spectrum"].dtype == np.uint8
    assert b.features["gcc"].shape == (n, p, 2 * lag + 1) and b.features["gcc"].dtype == np.float32
    assert b.features["gccfb"].shape == (n, p, 40, 2 * lag + 1)
    assert b.features["gccfb"].dtype == np.float16
    assert b.features["geometry"].shape == (n, 132)
    for k in b.features:
        f = b.feature(k)
        assert f.dtype == np.float32 and f.min() >= 0 and f.max() <= 1, k
    # labels match the spots' rooms; everything else matches the scene
    np.testing.assert_array_equal(b.room, scene.spot_room[b.spot])
    assert b.room.dtype == np.int32 and set(b.room) == set(range(scene.n_rooms))
    assert b.room_names == scene.room_names
    np.testing.assert_allclose(b.travel, scene.travel, rtol=1e-6)
    np.testing.assert_allclose(b.features["geometry"][0], scene.geometry, rtol=1e-6)
    np.testing.assert_array_equal(b.mic_xyz, scene.mic_xyz())
    assert b.keys.shape == (n, 2) and b.keys.dtype == np.uint32 and len({tuple(k) for k in b.keys}) == n
    assert b.positions.shape == (n, 3)


def test_features_are_the_documented_kernels_of_the_vad_cut(built):
    from jaxssl import arrays, doa
    from jaxssl.acoustics import render_rirs
    from jaxssl.signal import log_spectrum

    scene, b, root = built
    rb = render_rirs(scene, jobs=1, cache_dir=root, progress=False)  # cache hit
    i = 5
    _, cut, info = bank_mod.mix_sample(b.keys[i], rb.rirs[i], scene.mic_xyz(), scene)
    assert cut.shape == (scene.array.n_mics, round(0.5 * scene.fs))
    # the VAD onset sits near the speech arrival (0.3 s lead + propagation)
    assert 0.28 <= info["vad_onset"] / scene.fs <= 0.45
    s = np.asarray(log_spectrum(cut, fs=scene.fs))
    assert np.abs(b.feature("spectrum")[i] - s).max() <= 0.5 / 255 + 1e-6
    g = np.asarray(doa.gcc_features(cut, arrays.mic_pairs(cut.shape[0]),
                                    max_lag=b.meta["feature_params"]["max_lag"]))
    np.testing.assert_allclose(b.features["gcc"][i], g, atol=3e-6)  # float32 lag GEMM vs reference: 1.3e-6 measured


def test_cache_hit_and_bit_identical_rebuild(built, tmp_path, monkeypatch):
    scene, b, root = built
    import jaxssl.acoustics.rirs as rirs_mod

    def no_render(*a, **k):
        raise AssertionError("rendered on a cache hit")

    with monkeypatch.context() as mp:
        mp.setattr(rirs_mod, "render_rirs", no_render)
        hit = build_bank(scene, jobs=1, cache_dir=root, progress=False)
    assert hit.meta["cache_hit"]
    # rebuild from scratch (mixing + features; RIRs copied, their determinism is tested in
    # test_rir_cache.py) in a fresh cache: bit-identical
    shutil.copytree(root / "rirs", tmp_path / "rirs")
    again = build_bank(scene, jobs=1, cache_dir=tmp_path, progress=False)
    assert not again.meta["cache_hit"]
    for x in (hit, again, load_bank(b.meta["path"])):
        for k in b.features:
            assert x.features[k].dtype == b.features[k].dtype
            np.testing.assert_array_equal(x.features[k], b.features[k])
        for f in ("room", "spot", "keys", "positions", "travel", "mic_xyz"):
            np.testing.assert_array_equal(getattr(x, f), getattr(b, f))


def test_changes_are_misses(built):
    import dataclasses

    from jaxssl.acoustics.rirs import rir_plan

    scene, _, _ = built
    rp = rir_plan(scene)
    feats = bank_mod.FEATURES
    params = bank_mod.feature_params(rp["mic_xyz"], scene.fs)
    base = bank_mod._bank_key(scene, feats, rp, params)
    noisier = dataclasses.replace(scene, noise=dataclasses.replace(scene.noise, snr_db=10.0))
    arctic = dataclasses.replace(scene, speech=dataclasses.replace(scene.speech,
                                                                   source="arctic"))
    keys = {base,
            bank_mod._bank_key(scene, ("gcc", "geometry"), rp, params),
            bank_mod._bank_key(noisier, feats, rp, params),
            bank_mod._bank_key(arctic, feats, rp, params)}
    assert len(keys) == 4


def test_sample_without_speech_is_reported_and_dropped(make_scene, built, tmp_path,
                                                       monkeypatch):
    scene, b, root = built
    import jaxssl.scene.sources as sources

    real = sources.draw_speech
    calls = []

    def silent_third(rng, spec, fs, **kw):
        sig, info = real(rng, spec, fs, **kw)
        calls.append(1)
        if len(calls) == 3:
            sig = np.zeros_like(sig)
        return sig, info

    monkeypatch.setattr(sources, "draw_speech", silent_third)
    shutil.copytree(root / "rirs", tmp_path / "rirs")
    with pytest.warns(UserWarning, match=r"dropped 1 sample\(s\).*\[2\]"):
        d = build_bank(scene, ("gcc",), jobs=1, cache_dir=tmp_path, progress=False)
    assert d.n_samples == scene.n_samples - 1 and d.meta["n_dropped"] == 1
    assert d.meta["dropped"][0][0] == 2 and "no speech" in d.meta["dropped"][0][1]
    assert 2 not in d.meta["sample_index"]
    keep = np.array(d.meta["sample_index"])
    np.testing.assert_array_equal(d.keys, b.keys[keep])
    np.testing.assert_array_equal(d.features["gcc"], b.features["gcc"][keep])


def test_stack_banks_pads_and_masks(built):
    _, b, _ = built
    small = b._replace(features={k: v[:5] for k, v in b.features.items()}, room=b.room[:5] % 2,
                       spot=b.spot[:5], keys=b.keys[:5], positions=b.positions[:5],
                       travel=b.travel[:3, :3], room_names=b.room_names[:2])
    s = stack_banks([b, small])
    n = b.n_samples
    assert s.features["spectrum"].shape == (2, n, 4, 255, 255)
    assert s.features["gccfb"].dtype == np.float16
    np.testing.assert_array_equal(s.sample_mask.sum(1), [n, 5])
    np.testing.assert_array_equal(s.room_mask, [[True, True, True], [True, True, False]])
    assert s.travel.shape == (2, 4, 4) and np.all(s.travel[1, 3] == 0)
    np.testing.assert_array_equal(s.features["gcc"][1, :5], small.features["gcc"])
    assert np.all(s.features["gcc"][1, 5:] == 0) and np.all(s.room[1, 5:] == 0)
    np.testing.assert_array_equal(s.feature("spectrum")[0], b.feature("spectrum"))
    with pytest.raises(ValueError, match="features"):
        stack_banks([b, b._replace(features={"gcc": b.features["gcc"]})])


def test_bad_features_and_cli(built, tmp_path, capsys):
    scene, b, root = built
    with pytest.raises(ValueError, match="features"):
        build_bank(scene, ("mfcc",), cache_dir=root)
    from pathlib import Path

    from jaxssl.cli import main

    text = (Path(__file__).resolve().parents[2] / "scenes" / "test_home.toml").read_text()
    for a, c in [("ism_order = 3", "ism_order = 1"), ("n_rays = 2000", "n_rays = 300"),
                 ("rir_max_len_s = 0.3", "rir_max_len_s = 0.15"),
                 ("samples_per_spot = 2", "samples_per_spot = 1")]:
        assert a in text
        text = text.replace(a, c)
    toml = tmp_path / "home.toml"
    toml.write_text(text)
    assert main(["build-bank", str(toml), "--jobs", "1", "--cache-dir", str(root),
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    assert f"{scene.n_samples} samples" in out and b.meta["path"] in out and "(cached)" in out
    assert main(["build-bank", str(toml), "--layouts", "3", "--cache-dir", str(root)]) == 2
    assert "random-home" in capsys.readouterr().err


def test_bank_file_stores_spectra_uncompressed(built, monkeypatch, tmp_path):
    """Spectra are stored (deflating them costs more CPU than the features), the rest is
    deflated; with COMPRESS_SPECTRA every member is deflated; both load the same bank."""
    import zipfile

    _, b, _ = built
    kinds = {i.filename: i.compress_type for i in zipfile.ZipFile(b.meta["path"]).infolist()}
    assert kinds.pop("feature_spectrum.npy") == zipfile.ZIP_STORED
    assert kinds and set(kinds.values()) == {zipfile.ZIP_DEFLATED}
    monkeypatch.setattr(bank_mod, "COMPRESS_SPECTRA", True)
    path = tmp_path / "deflated.npz"
    bank_mod.save_bank(path, b)
    assert {i.compress_type for i in zipfile.ZipFile(path).infolist()} == {zipfile.ZIP_DEFLATED}
    for x in (load_bank(path), load_bank(b.meta["path"])):
        for k in b.features:
            np.testing.assert_array_equal(x.features[k], b.features[k])
        assert x.meta["bank_key"] == b.meta["bank_key"]


def test_counter_noise_draws_are_keyed_and_refused_per_sample(built, tmp_path):
    """noise.draws = 'counter' is another bank (its own key; the default generator keeps the
    keys banks had before the option existed) and the per-sample path refuses it."""
    import dataclasses

    from jaxssl import cache
    from jaxssl.acoustics.rirs import rir_plan

    scene, _, _ = built
    rp = rir_plan(scene)
    params = bank_mod.feature_params(rp["mic_xyz"], scene.fs)
    counter = dataclasses.replace(scene, noise=dataclasses.replace(scene.noise, draws="counter"))
    assert bank_mod._bank_key(counter, ("gcc",), rp, params) != \
        bank_mod._bank_key(scene, ("gcc",), rp, params)

    @dataclasses.dataclass(frozen=True)
    class NoiseSpec:  # the spec before the draws option
        kind: str
        snr_db: float
        sensor_noise_db: float

    n = scene.noise
    before = NoiseSpec(n.kind, n.snr_db, n.sensor_noise_db)
    assert cache.hash_key(bank_mod._noise_key(n)) == cache.hash_key(before)
    with pytest.raises(ValueError, match="noise.draws = 'counter' is drawn by the JAX"):
        build_bank(counter, ("gcc",), cache_dir=tmp_path, progress=False)
