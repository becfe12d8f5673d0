"""SEVD-/GSVD-MUSIC of the cocktail-party experiment against pyroomacoustics' MUSIC and a
NumPy loop (scipy's generalized eigensolver), on shoebox rooms with 2-3 real talkers."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pyroomacoustics as pra
import pytest
import scipy.io.wavfile
import scipy.linalg

from jaxssl.experiments.cocktail_party import music
from jaxssl.signal import stft

SPEECH = Path(__file__).resolve().parents[1] / "data" / "speech"
FS, NFFT = 16000, 512
GRID = np.deg2rad(np.arange(0, 360, 2.0))
BINS = music.band_bins(FS, NFFT, 300.0, 2800.0)
# (clip, first sample): three independent 1.5 s talk signals
CLIPS = [("cmu_arctic_us_aew_a0001.wav", 0), ("cmu_arctic_us_axb_a0005.wav", 0),
         ("cmu_arctic_us_aew_a0001.wav", 30000)]


def _err(a, b):
    return np.rad2deg(np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b))))))


def _room(azimuths_deg, rt60, seed=0):
    """16-mic UCA (r 9 cm) at the centre of a 7 x 6 x 3 m room, talkers at 2 m."""
    rng = np.random.default_rng(seed)
    size = [7.0, 6.0, 3.0]
    if rt60:
        e, order = pra.inverse_sabine(rt60, size)
        room = pra.ShoeBox(size, fs=FS, materials=pra.Material(e), max_order=min(order, 12))
    else:
        room = pra.ShoeBox(size, fs=FS, max_order=0)
    c = np.array([3.5, 3.0, 1.2])
    mics = pra.circular_2D_array(c[:2], 16, 0.0, 0.09)
    room.add_microphone_array(np.vstack([mics, np.full(16, c[2])]))
    for k, az in enumerate(np.deg2rad(azimuths_deg)):
        fs, x = scipy.io.wavfile.read(SPEECH / CLIPS[k][0])
        x = x[CLIPS[k][1]:CLIPS[k][1] + 24000].astype(np.float64)
        room.add_source(c + 2.0 * np.array([np.cos(az), np.sin(az), 0.0]),
                        signal=x / np.std(x))
    room.simulate()
    y = room.mic_array.signals[:, :24000]
    y = y + 1e-3 * np.std(y) * rng.standard_normal(y.shape)
    X = np.asarray(stft(y.astype(np.float32), nperseg=NFFT, noverlap=NFFT // 2))
    return X, (mics - c[:2, None]).T


@pytest.fixture(scope="module", params=[(2, 0.0), (3, 0.0), (3, 0.3)], ids=str)
def scene3(request):
    n, rt60 = request.param
    az = [20.0, 140.0, 250.0][:n]
    X, mic = _room(az, rt60)
    return n, np.deg2rad(az), X, np.c_[mic, np.zeros(16)]


def test_power2_single_window_equals_pyroomacoustics(scene3, x64):
    """x64: the signal-subspace form cancels at sharp peaks in float32 (as pyroomacoustics'
    own form would; it computes in float64)."""
    n, az, X, mic = scene3
    Xb = X[:, BINS, :].astype(np.complex128)
    a = music.steering_table(mic, GRID, BINS, fs=FS, nfft=NFFT)
    ours = np.asarray(music.sevd_music(jnp.asarray(Xb), a, num_src=n, t_r=Xb.shape[-1],
                                       hop=1, power=2))[0]
    d = pra.doa.algorithms["MUSIC"](mic[:, :2].T, FS, NFFT, c=343.0, num_src=n,
                                    azimuth=GRID)
    d.locate_sources(X.astype(np.complex128), freq_bins=BINS)
    np.testing.assert_allclose(ours / 16.0, d.grid.values, rtol=1e-9)


def test_three_talkers_each_within_10_degrees(scene3):
    """Sources 110-120 degrees apart: the paper's SEVD form (p = 1), T_r-averaged windows."""
    n, az, X, mic = scene3
    Xb = jnp.asarray(X[:, BINS, :])
    a = music.steering_table(mic, GRID, BINS, fs=FS, nfft=NFFT)
    spec = music.sevd_music(Xb, a, num_src=n, t_r=16, hop=8).mean(0)
    src = music.active_sources(spec, jnp.asarray(GRID), max_src=n, threshold=1.2,
                               min_separation=np.deg2rad(20))
    assert bool(np.all(src.active))
    err = _err(np.asarray(src.azimuth)[None], az[:, None]).min(axis=1)
    assert np.all(err <= 10.0), err
    d = pra.doa.algorithms["MUSIC"](mic[:, :2].T, FS, NFFT, c=343.0, num_src=n,
                                    azimuth=GRID)
    d.locate_sources(X.astype(np.complex128), freq_bins=BINS)
    err_pra = _err(d.azimuth_recon[None], az[:, None]).min(axis=1)
    assert err_pra.max() <= 10.0  # pyroomacoustics finds them too in these rooms


def _numpy_music(X, K, a, n, t_r, hop, p):
    """Plain loop: windows, bins, scipy.linalg.eigh(R, K) (generalized), eq. 6 and 8."""
    M, nb, T = X.shape
    out = []
    for s in range(0, T - t_r + 1, hop):
        z = np.zeros(a.shape[0])
        for k in range(nb):
            R = sum(np.outer(X[:, k, t], X[:, k, t].conj()) for t in range(s, s + t_r)) / t_r
            w, E = scipy.linalg.eigh(R, K[k])  # ascending, E^H K E = I
            En = E[:, : M - n]
            ak = a[:, k, :]
            num = np.real(np.einsum("am,am->a", ak.conj(), np.linalg.solve(K[k], ak.T).T))
            den = np.sum(np.abs(ak.conj() @ En) ** p, axis=1)
            z += num / den
        out.append(z / nb)
    return np.array(out)


def test_gsvd_matches_generalized_eigenvectors(x64):
    rng = np.random.default_rng(3)
    M, nb, T = 4, 5, 12
    X = rng.standard_normal((M, nb, T)) + 1j * rng.standard_normal((M, nb, T))
    N = rng.standard_normal((M, nb, 30)) + 1j * rng.standard_normal((M, nb, 30))
    N[0] *= 4.0  # a coloured noise field
    mic = np.c_[np.linspace(-0.03, 0.03, M), np.zeros((M, 2))]
    bins = np.arange(20, 25)
    a = np.asarray(music.steering_table(mic, GRID[::10], bins, fs=FS, nfft=NFFT))
    K = np.asarray(music.noise_covariance(jnp.asarray(N)))
    for p in (1, 2):
        ours = np.asarray(music.gsvd_music(jnp.asarray(X), jnp.asarray(K), jnp.asarray(a),
                                           num_src=2, t_r=6, hop=3, power=p))
        ref = _numpy_music(X, K, a, 2, 6, 3, p)
        np.testing.assert_allclose(ours, ref, rtol=1e-8)
    eye = np.broadcast_to(np.eye(M), K.shape)
    g = music.gsvd_music(jnp.asarray(X), jnp.asarray(eye), jnp.asarray(a), num_src=1, t_r=6,
                         hop=3)
    s = music.sevd_music(jnp.asarray(X), jnp.asarray(a), num_src=1, t_r=6, hop=3)
    np.testing.assert_allclose(np.asarray(g), np.asarray(s), rtol=1e-10)


def test_window_covariances_and_vmap(x64):
    rng = np.random.default_rng(0)
    X = rng.standard_normal((2, 3, 4, 9)) + 1j * rng.standard_normal((2, 3, 4, 9))
    R = np.asarray(music.window_covariances(jnp.asarray(X[0]), t_r=4, hop=2))
    assert R.shape == (3, 4, 3, 3)
    ref = np.einsum("mkt,nkt->kmn", X[0][..., 2:6], X[0][..., 2:6].conj()) / 4
    np.testing.assert_allclose(R[1], ref, rtol=1e-12)
    R3 = np.asarray(music.window_covariances(jnp.asarray(X[0]), t_r=3, hop=2))  # hop ∤ t_r
    ref3 = np.einsum("mkt,nkt->kmn", X[0][..., 4:7], X[0][..., 4:7].conj()) / 3
    assert R3.shape == (4, 4, 3, 3)
    np.testing.assert_allclose(R3[2], ref3, rtol=1e-12)
    mic = np.c_[np.linspace(-0.03, 0.03, 3), np.zeros((3, 2))]
    a = jnp.asarray(music.steering_table(mic, GRID[::20], np.arange(10, 14), fs=FS, nfft=NFFT))
    f = jax.jit(jax.vmap(lambda x: music.sevd_music(x, a, num_src=1, t_r=4, hop=2)))
    batch = np.asarray(f(jnp.asarray(X)))
    for i in range(2):
        np.testing.assert_allclose(batch[i], np.asarray(
            music.sevd_music(jnp.asarray(X[i]), a, num_src=1, t_r=4, hop=2)), rtol=1e-10)


def test_active_sources_threshold_and_band():
    az = jnp.asarray(np.deg2rad(np.arange(0, 360, 10.0)))
    spec = jnp.ones(36).at[3].set(5.0).at[20].set(3.0).at[30].set(1.1)
    s = music.active_sources(spec, az, max_src=3, threshold=2.0)
    np.testing.assert_allclose(np.rad2deg(np.asarray(s.azimuth[:2])), [30.0, 200.0],
                               atol=1e-4)
    assert s.active.tolist() == [True, True, False]
    flat = music.active_sources(jnp.ones(36), az, max_src=2, threshold=2.0)
    assert flat.active.tolist() == [True, False]  # the strongest always counts
    assert music.band_bins(16000, 512, 300, 2800).tolist() == list(range(10, 90))
    with pytest.raises(ValueError, match="no STFT bin"):
        music.band_bins(16000, 512, 100, 110)
