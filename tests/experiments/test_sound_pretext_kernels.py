"""sound_pretext kernels: audio features, shoebox images with cardioids, camera, CNN, metrics.

References: NumPy loops written here (features, projection), pyroomacoustics
(ShoeBox image sources with cardioid microphones), lax.conv (depthwise),
scikit-learn r2_score and scipy's t interval (metrics).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl.experiments.sound_pretext import audio as au
from jaxssl.experiments.sound_pretext import camera as cm
from jaxssl.experiments.sound_pretext import features as ft
from jaxssl.experiments.sound_pretext import metrics as mt
from jaxssl.experiments.sound_pretext import models as md
from jaxssl.signal import mel_filterbank

FS = 44100.0


def _np_band(win, fs=FS):
    """The paper's 9 features by a plain loop over channels and bands."""
    n = win.shape[1]
    out = np.zeros((2, 3))
    for c in range(2):
        mag = np.abs(np.fft.rfft(win[c]))
        f = np.arange(mag.size) * fs / n
        for b, (lo, hi) in enumerate(ft.BANDS_HZ):
            out[c, b] = np.log(mag[(f >= lo) & (f < hi)].mean() + ft.EPS)
    return np.concatenate([out[0], out[1], out[0] - out[1]])


@pytest.fixture(scope="module")
def windows():
    rng = np.random.default_rng(0)
    w = rng.standard_normal((3, 2, 6615)) * np.array([1.0, 0.5])[None, :, None]
    return w


def test_band_features_match_numpy_loop(windows, x64):
    for w in windows:
        np.testing.assert_allclose(np.asarray(ft.band_features(jnp.asarray(w))), _np_band(w),
                                   rtol=1e-10, atol=1e-10)
    # a 0.5 gain on the right channel shifts the differences by log 2
    f = np.asarray(ft.band_features(jnp.asarray(windows[0])))
    assert f[6:].mean() == pytest.approx(np.log(2.0), abs=0.05)


def test_mono_and_mel_features_match_numpy(windows, x64):
    w = windows[1]
    f9 = _np_band(w)
    np.testing.assert_allclose(np.asarray(ft.mono_features(jnp.asarray(w))),
                               0.5 * (f9[:3] + f9[3:6]), rtol=1e-10)
    n = w.shape[1]
    fb = mel_filterbank(64, n, FS, 1000.0, 15000.0, normalize=None)
    ref = []
    for c in range(2):
        p = np.abs(np.fft.rfft(w[c] * np.hanning(n))) ** 2
        ref.append(np.log(fb @ p + ft.EPS))
    ref = np.concatenate([ref[0], ref[1], ref[0] - ref[1]])
    got = np.asarray(ft.mel_features(jnp.asarray(w)))
    assert got.shape == (192,)
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9)


def test_features_jit_vmap_silence_and_bad_shape(windows):
    w = jnp.asarray(windows, jnp.float32)
    batched = jax.vmap(ft.band_features)(w)
    np.testing.assert_allclose(np.asarray(batched[1]), np.asarray(jax.jit(ft.band_features)(w[1])),
                               rtol=1e-5, atol=1e-5)
    silent = ft.band_features(jnp.zeros((2, 6615)))
    assert np.all(np.isfinite(np.asarray(silent)))
    assert np.allclose(np.asarray(silent[6:]), 0.0)
    with pytest.raises(ValueError, match="stereo window"):
        ft.band_features(jnp.zeros((3, 100)))
    with pytest.raises(ValueError, match="bands"):
        ft.band_masks(100, 8000.0, ((1000.0, 2000.0), (2000.0, 5000.0)))
    assert [ft.feature_dim(k) for k in ("band", "mono", "mel")] == [9, 3, 192]


def test_image_table_counts():
    # number of shoebox images with at most N reflections: 1, 7, 25, 63 (centred octahedral)
    assert [len(au.image_table(0, n)) for n in range(4)] == [1, 7, 25, 63]
    assert len(au.image_table(2, 3)) == 63 - 7


def _pra_rirs(size, alpha, src, mic, axes, order, fs=16000):
    import pyroomacoustics as pra
    from pyroomacoustics.directivities import Cardioid, DirectionVector

    room = pra.ShoeBox(size, fs=fs, materials=pra.Material(alpha), max_order=order,
                       air_absorption=False)
    room.add_source(src)
    for ax in axes:
        az = np.degrees(np.arctan2(ax[1], ax[0]))
        col = np.degrees(np.arccos(ax[2]))
        room.add_microphone(mic, directivity=Cardioid(DirectionVector(az, col, degrees=True)))
    room.compute_rir()
    return [np.asarray(room.rir[m][0]) for m in range(2)]


def test_transfer_matches_pyroomacoustics_cardioid_shoebox(x64):
    size, alpha = [6.0, 5.0, 3.0], 0.3
    src, mic = np.array([4.1, 3.2, 1.4]), np.array([2.0, 2.2, 0.5])
    cam = cm.Camera(jnp.asarray(mic), jnp.asarray(0.4), jnp.asarray(0.1))
    axes = np.asarray(au.capsule_axes(cam))
    room = au.RoomAcoustics(jnp.asarray(size), jnp.full(6, np.sqrt(1 - alpha)))
    fs, n = 16000, 8192
    rirs = _pra_rirs(size, alpha, src, mic, axes, order=3, fs=fs)
    freqs = np.arange(n // 2 + 1) * fs / n
    h = np.asarray(au.transfer(jnp.asarray(src), jnp.asarray(mic), jnp.asarray(axes), room,
                               jnp.asarray(freqs), order=3))
    band = (freqs > 200) & (freqs < 6000)
    for c in range(2):
        # pyroomacoustics' directional ISM (simulation/ism.py) uses amplitude / r, not
        # / (4 pi r), and delays the RIR by half its 81-tap fractional-delay filter
        ref = np.fft.rfft(rirs[c], n) * np.exp(2j * np.pi * freqs * 40 / fs) / (4 * np.pi)
        err = np.abs(ref[band] - h[c, band]).mean() / np.abs(ref[band]).mean()
        assert err < 0.02, (c, err)


def test_late_energy_matches_pyroomacoustics_images(x64):
    import pyroomacoustics as pra
    from pyroomacoustics.directivities import Cardioid, DirectionVector

    size, alpha = [6.0, 5.0, 3.0], 0.3
    src, mic = np.array([4.1, 3.2, 1.4]), np.array([2.0, 2.2, 0.5])
    cam = cm.Camera(jnp.asarray(mic), jnp.asarray(-0.8), jnp.asarray(0.2))
    axes = np.asarray(au.capsule_axes(cam))
    room = au.RoomAcoustics(jnp.asarray(size), jnp.full(6, np.sqrt(1 - alpha)))
    late = np.asarray(au.late_energy(jnp.asarray(src), jnp.asarray(mic), jnp.asarray(axes), room,
                                     order_lo=4, order_hi=9))
    pr = pra.ShoeBox(size, fs=16000, materials=pra.Material(alpha), max_order=9,
                     air_absorption=False)
    pr.add_source(src)
    pr.add_microphone(mic)
    pr.image_source_model()
    s = pr.sources[0]
    keep = s.orders >= 4
    rel = s.images[:, keep].T - mic
    r = np.linalg.norm(rel, axis=1)
    for c in range(2):
        ax = axes[c]
        card = Cardioid(DirectionVector(np.degrees(np.arctan2(ax[1], ax[0])),
                                        np.degrees(np.arccos(ax[2])), degrees=True))
        d = card.get_response(np.degrees(np.arctan2(rel[:, 1], rel[:, 0])),
                              np.degrees(np.arccos(rel[:, 2] / r)), magnitude=True, degrees=True)
        ref = np.sum((s.damping[0, keep] * d / (4 * np.pi * r)) ** 2)
        assert late[c] == pytest.approx(ref, rel=1e-6), c


def test_xy_coherence_known_values():
    assert au.xy_coherence(0.5, 90.0) == pytest.approx(0.75)
    assert au.xy_coherence(1.0, 90.0) == pytest.approx(1.0)
    assert au.xy_coherence(0.0, 90.0) == pytest.approx(0.0)


def test_render_window_level_and_stereo_cue():
    room = au.RoomAcoustics(jnp.array([9.0, 7.0, 3.0]), jnp.sqrt(1 - jnp.full(6, 0.2)))
    cam = cm.Camera(jnp.array([4.0, 3.5, 0.35]), jnp.asarray(0.0), jnp.asarray(0.0))
    ap = au.AudioParams(room_db=0.0, ego_db=0.0)
    f = jax.jit(lambda k, s: ft.band_features(au.render_window(k, s, cam, room, jnp.full(4, 16e3),
                                                                0.0, ap)))
    left = f(jax.random.PRNGKey(0), cam.pos + jnp.array([1.0, 0.8, 0.0]))
    right = f(jax.random.PRNGKey(0), cam.pos + jnp.array([1.0, -0.8, 0.0]))
    far = f(jax.random.PRNGKey(0), cam.pos + jnp.array([2.8, 0.0, 0.0]))
    near = f(jax.random.PRNGKey(0), cam.pos + jnp.array([0.6, 0.0, 0.0]))
    assert np.all(np.asarray(left[6:]) > 0.1) and np.all(np.asarray(right[6:]) < -0.1)
    assert np.all(np.asarray(near[:3]) > np.asarray(far[:3]))


def test_projection_matches_pinhole_loop():
    cam = cm.Camera(jnp.array([1.0, 2.0, 0.3]), jnp.asarray(0.7), jnp.asarray(-0.2))
    fwd, right, up = (np.asarray(a) for a in cm.camera_axes(cam.yaw, cam.pitch))
    np.testing.assert_allclose([fwd @ right, fwd @ up, right @ up], 0.0, atol=1e-6)
    p = np.array([3.0, 3.5, 1.0])
    rel = p - np.asarray(cam.pos)
    f = 64.0 / np.tan(np.deg2rad(45.0))
    u_ref = 64 + f * (rel @ right) / (rel @ fwd)
    v_ref = 40 - f * (rel @ up) / (rel @ fwd)
    u, v, z, d = cm.project(cam, jnp.asarray(p), 128, 80, 90.0)
    np.testing.assert_allclose([u, v, z, d], [u_ref, v_ref, rel @ fwd, np.linalg.norm(rel)],
                               rtol=1e-5)
    # a point on the optical axis lands on the image centre
    u, v, _, _ = cm.project(cam, cam.pos + 2.0 * jnp.asarray(fwd), 128, 80, 90.0)
    np.testing.assert_allclose([u, v], [64.0, 40.0], atol=1e-4)


def test_render_frame_shows_the_drone_where_projected():
    look = cm.random_look(jax.random.PRNGKey(3), [8.0, 6.0, 3.0])
    cam = cm.Camera(jnp.array([4.0, 3.0, 0.4]), jnp.asarray(0.3), jnp.asarray(0.1))
    fwd, _, _ = cm.camera_axes(cam.yaw, cam.pitch)
    drone = cm.Drone(cam.pos + 0.8 * fwd, jnp.asarray(0.0), jnp.zeros(2))
    away = cm.Drone(cam.pos - 0.8 * fwd, jnp.asarray(0.0), jnp.zeros(2))
    kw = dict(width=64, height=48, hfov_deg=90.0, noise_std=0.0)
    with_d = np.asarray(cm.render_frame(jax.random.PRNGKey(0), cam, drone, look, **kw))
    without = np.asarray(cm.render_frame(jax.random.PRNGKey(0), cam, away, look, **kw))
    assert with_d.shape == (48, 64, 3) and with_d.min() >= 0 and with_d.max() <= 1
    diff = np.abs(with_d - without).sum(-1)
    ys, xs = np.nonzero(diff > 0.05)
    assert xs.size > 10
    # the changed pixels surround the projected centre (32, 24)
    assert abs(xs.mean() + 0.5 - 32) < 3 and abs(ys.mean() + 0.5 - 24) < 4


def test_background_photos_show_on_the_wall_patches():
    size = [8.0, 6.0, 3.0]
    green = np.zeros((1, 4, 4, 3), np.float32)
    green[..., 1] = 1.0
    cam = cm.Camera(jnp.array([4.0, 3.0, 1.2]), jnp.asarray(0.0), jnp.asarray(0.0))
    away = cm.Drone(jnp.array([1.0, 1.0, 1.0]), jnp.asarray(0.0), jnp.zeros(2))
    kw = dict(width=48, height=32, hfov_deg=120.0, noise_std=0.0)
    n_green = []
    for atlas in (None, green):
        look = cm.random_look(jax.random.PRNGKey(5), size, atlas=atlas)
        look = look._replace(base=jnp.full((6, 3), 0.5), grating=look.grating * 0)
        img = np.asarray(cm.render_frame(jax.random.PRNGKey(0), cam, away, look, **kw))
        n_green.append(int(((img[..., 1] > 0.2) & (img[..., 0] < 0.05)
                            & (img[..., 2] < 0.05)).sum()))
    assert n_green[0] == 0 and n_green[1] > 20


def test_depthwise_matches_lax_conv_and_param_count():
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.standard_normal((2, 16, 12, 5)), jnp.float32)
    k = jnp.asarray(rng.standard_normal((3, 3, 5)), jnp.float32)
    for s in (1, 2):
        ref = jax.lax.conv_general_dilated(x, k[:, :, None, :], (s, s), "SAME",
                                           dimension_numbers=("NHWC", "HWIO", "NHWC"),
                                           feature_group_count=5)
        np.testing.assert_allclose(np.asarray(md.depthwise3x3(x, k, s)), np.asarray(ref),
                                   rtol=1e-5, atol=1e-5)
    shapes = jax.eval_shape(lambda: md.MobileNetLike(n_out=12).init(
        jax.random.PRNGKey(0), jnp.zeros((1, 80, 128, 3))))
    n = sum(int(np.prod(p.shape)) for p in jax.tree.leaves(shapes["params"]))
    assert 0.8e6 < n < 1.1e6  # "about 1 M parameters"


def test_metrics_match_sklearn_and_scipy():
    from scipy import stats
    from sklearn.metrics import r2_score

    rng = np.random.default_rng(2)
    truth = rng.uniform(0, 100, (50, 3))
    pred = truth + rng.normal(0, 5, (4, 50, 3))
    m = mt.position_metrics(pred, truth)
    for s in range(4):
        for i, k in enumerate(("R2_x", "R2_y", "R2_d")):
            assert m[k][s] == pytest.approx(100 * r2_score(truth[:, i], pred[s, :, i]))
        assert m["MAE_xy"][s] == pytest.approx(np.abs(pred[s, :, :2] - truth[:, :2]).mean())
        assert m["MAE_d"][s] == pytest.approx(100 * np.abs(pred[s, :, 2] - truth[:, 2]).mean())
    v = m["MAE_xy"]
    ci = mt.seed_interval(v)
    lo, hi = stats.t.interval(0.95, v.size - 1, loc=v.mean(), scale=stats.sem(v))
    assert (ci["low"], ci["high"]) == pytest.approx((lo, hi))
    assert mt.seed_interval([3.0]) == {"mean": 3.0, "low": 3.0, "high": 3.0}
    # predicting the test mean scores R2 = 0
    assert mt.position_metrics(np.broadcast_to(truth.mean(0), truth.shape), truth)["R2_x"] == \
        pytest.approx(0.0, abs=1e-9)
