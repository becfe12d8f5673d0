"""Signal parts of the JAX backend vs scipy / pyroomacoustics / theory."""

import jax
import jax.numpy as jnp
import numpy as np
import pyroomacoustics as pra
import scipy.signal
from pyroomacoustics import libroom

from jaxssl.acoustics import jax_decay, jax_synth


def test_fractional_delay_kernel_equals_libroom_rir_builder():
    fs = 8000
    tau = np.array([0.01234567, 0.0200001, 0.03, 0.041], np.float32)
    amp = np.array([1.0, -0.5, 0.25, 0.7], np.float32)
    ref = np.zeros(500, np.float32)
    libroom.rir_builder(ref, tau, amp, fs, 81, 20, 1)
    mine = np.asarray(jax_synth.build_trains(jnp.asarray(tau), jnp.asarray(amp)[:, None], 500,
                                             fs))[:, 0]
    np.testing.assert_allclose(mine, ref, atol=1e-6)


def test_octave_bands_equal_pyroomacoustics_antoni_filterbank():
    fs = 16000
    x = np.random.default_rng(0).standard_normal((700, 7))
    fb = pra.acoustics.AntoniOctaveFilterBank(fs=fs, n_fft=512, base_frequency=125.0)
    ref = sum(fb.analysis(x[:, b], band=b) for b in range(7))
    mine = np.asarray(jax_synth.band_filter(jnp.asarray(x), fs))
    np.testing.assert_allclose(mine, ref, atol=1e-5)


def test_band_values_match_pyroomacoustics_resampling():
    fb = pra.acoustics.AntoniOctaveFilterBank(fs=16000, n_fft=512, base_frequency=125.0)
    for name in ("carpet_cotton", "ceiling_fissured_tile", "brickwork"):
        m = pra.Material(name)
        m.resample(fb)
        ab = pra.Material(name).energy_absorption
        mine = jax_synth.band_values(ab["coeffs"], ab["center_freqs"], fb.centers)
        np.testing.assert_allclose(mine, m.absorption_coeffs, atol=1e-12)


def test_sosfiltfilt_equals_scipy():
    sos = jax_synth.highpass_sos(16000.0)
    ref_sos = pra.utilities.design_highpass_filter_sos(16000, 10.0, n=2, rp=5.0, rs=60.0,
                                                       type="butter")
    np.testing.assert_allclose(sos, ref_sos)
    x = np.random.default_rng(1).standard_normal((2, 3, 400)) + 0.3
    ref = scipy.signal.sosfiltfilt(sos, x, axis=-1)
    with jax.enable_x64(True):
        mine = np.asarray(jax_synth.sosfiltfilt(sos, jnp.asarray(x)))
    np.testing.assert_allclose(mine, ref, atol=1e-9)


def test_sosfiltfilt_float32_is_accurate_and_batch_invariant():
    """float32, RIR length: within 1e-4 of scipy's float64 (a per-sample scan is ~1e-3
    off: the 10 Hz high-pass has poles near 1), for complex and real poles and a 4th-order
    band-pass; a row's result does not depend on the other rows of its batch."""
    x = np.random.default_rng(2).standard_normal((8, 6400)) + 0.3
    for sos in (jax_synth.highpass_sos(16000.0),
                scipy.signal.butter(1, 100.0, btype="high", fs=16000, output="sos"),
                scipy.signal.butter(4, [300.0, 3000.0], btype="band", fs=16000, output="sos")):
        ref = scipy.signal.sosfiltfilt(sos, x, axis=-1)
        mine = np.asarray(jax_synth.sosfiltfilt(sos, jnp.asarray(x, jnp.float32)))
        np.testing.assert_allclose(mine, ref, atol=1e-4)
        one = np.asarray(jax_synth.sosfiltfilt(sos, jnp.asarray(x[:1], jnp.float32)))
        np.testing.assert_allclose(one, mine[:1], atol=1e-5)


def test_tail_noise_has_diffuse_sinc_coherence():
    """Coherence of the generated noise between mic pairs ~ sinc(k d) (mean abs error < 0.05)."""
    fs, n_fft = 8000, 4096
    mic = jnp.asarray([[0, 0, 0], [0.05, 0, 0], [0.15, 0, 0], [0, 0.3, 0]], jnp.float32)
    mix = jax_synth.coherence_mixing(mic, fs, n_fft, 343.0)
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    noise = np.asarray(jax.vmap(lambda k: jax_synth.coherent_noise(k, mix, n_fft, n_fft))(keys))
    f, _ = scipy.signal.csd(noise[:, 0], noise[:, 0], fs=fs, nperseg=256, axis=-1)
    pxx = scipy.signal.csd(noise[:, 0], noise[:, 0], fs=fs, nperseg=256, axis=-1)[1].mean(0)
    errs = []
    for j in (1, 2, 3):
        pyy = scipy.signal.csd(noise[:, j], noise[:, j], fs=fs, nperseg=256, axis=-1)[1].mean(0)
        pxy = scipy.signal.csd(noise[:, 0], noise[:, j], fs=fs, nperseg=256, axis=-1)[1].mean(0)
        coh = np.real(pxy) / np.sqrt(np.real(pxx) * np.real(pyy))
        d = float(np.linalg.norm(mic[j] - mic[0]))
        errs.append(np.mean(np.abs(coh - np.sinc(2 * f * d / 343.0))))
    assert max(errs) < 0.05, errs
    # unit variance per channel
    np.testing.assert_allclose(noise.var(axis=(0, 2)), 1.0, rtol=0.05)


def test_decay_rates_fitzroy_and_eyring_known_answer():
    """Shoebox 6 x 4 x 2.7 m: textbook Eyring / Fitzroy reverberation times."""
    lx, ly, lz = 6.0, 4.0, 2.7
    v, s = lx * ly * lz, 2 * (lx * ly + lx * lz + ly * lz)
    areas = jnp.asarray([2 * ly * lz, 2 * lx * lz, 2 * lx * ly])
    alphas = jnp.asarray([[0.05], [0.1], [0.4]])
    air = jnp.zeros(1)
    a_mean = float(jnp.sum(areas[:, None] * alphas) / s)
    t_eyring = 0.161 * v / (-s * np.log(1 - a_mean))
    t_fitz = 0.161 * v / s**2 * sum(-float(areas[i]) / np.log(1 - float(alphas[i, 0]))
                                    for i in range(3))
    for model, t_ref in (("eyring", t_eyring), ("fitzroy", t_fitz)):
        rate = float(jax_decay.decay_rates(v, s, areas, alphas, air, 343.0, model)[0])
        # 60 dB of energy decay: exp(-rate T) = 1e-6; 0.161 = 24 ln(10) / 343
        np.testing.assert_allclose(6 * np.log(10) / rate, t_ref, rtol=2e-3)


def test_directional_density_known_answers():
    """Box: initial slope = Eyring rate with area-weighted -ln(1 - alpha) (equal alphas:
    Eyring); only floor + ceiling absorbing: ``(1 - exp(-k t)) / (k t)``, ``k = c a / L_z``
    (``|u_z|`` is uniform on [0, 1] over the sphere)."""
    lx, ly, lz = 6.0, 4.0, 2.7
    v, s = lx * ly * lz, 2 * (lx * ly + lx * lz + ly * lz)
    areas = jnp.asarray([2 * ly * lz, 2 * lx * lz, 2 * lx * ly])
    air = jnp.zeros(1)
    eq = jnp.full((3, 1), 0.2)
    t = jnp.asarray([1e-5, 2e-5])
    d = np.asarray(jax_decay.directional_density(t, v, s, areas, eq, air, 343.0, n_dir=4096))
    slope = -np.log(d[1, 0] / d[0, 0]) / 1e-5
    rate = float(jax_decay.decay_rates(v, s, areas, eq, air, 343.0, "eyring")[0])
    np.testing.assert_allclose(slope, rate, rtol=2e-3)
    np.testing.assert_allclose(d[0, 0] * v, 1.0, rtol=1e-3)
    zonly = jnp.asarray([[0.0], [0.0], [0.5]])
    t = jnp.linspace(0.01, 0.5, 50)
    d = np.asarray(jax_decay.directional_density(t, v, s, areas, zonly, air, 343.0,
                                                 n_dir=4096))[:, 0] * v
    k = 343.0 * -np.log(0.5) / lz
    np.testing.assert_allclose(d, (1 - np.exp(-k * np.asarray(t))) / (k * np.asarray(t)),
                               rtol=2e-3)
    assert float(jax_decay.directional_density(jnp.asarray([-0.01]), v, s, areas, eq, air,
                                               343.0)[0, 0]) == 0.0


def test_build_trains_equals_numpy_loop_at_the_edges():
    """Window scatter of the fractional-delay pulses == a NumPy loop over arrivals and taps,
    with pulses cut at both ends of the window and arrivals wholly outside dropped."""
    fs, n = 16000.0, 300
    tau = np.array([0.0, 40.3, 41.0, 150.7, 280.2, 330.0, 299.9, 500.0]) / fs
    amp = np.random.default_rng(0).uniform(0.1, 1.0, (len(tau), 3))
    got = np.asarray(jax_synth.build_trains(jnp.asarray(tau, jnp.float32),
                                            jnp.asarray(amp, jnp.float32), n, fs))
    first, taps = (np.asarray(v) for v in jax_synth.frac_delay_kernel(
        jnp.asarray(tau, jnp.float32), fs))
    ref = np.zeros((n, 3))
    for i in range(len(tau)):
        for k in range(jax_synth.FDL):
            if 0 <= first[i] + k < n:
                ref[first[i] + k] += taps[i, k] * amp[i]
    np.testing.assert_allclose(got, ref, atol=1e-6)
    assert np.abs(ref[-20:]).max() > 0.01  # a pulse really is cut at the end


def test_compact_keeps_the_first_true_entries_in_order():
    from jaxssl.acoustics import jax_ism

    ok = np.random.default_rng(2).uniform(size=5000) < 0.03
    for cap in (8, 64, 512, 6000):
        ix, valid, ovf = (np.asarray(v) for v in jax_ism.compact(jnp.asarray(ok), cap))
        true = np.flatnonzero(ok)[:cap]
        assert valid.sum() == len(true) and bool(ovf) == (ok.sum() > cap)
        np.testing.assert_array_equal(ix[valid], true)
        assert np.all(ix[~valid] == 0)
