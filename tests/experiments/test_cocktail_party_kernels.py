"""Voice (GMM/EM vs scikit-learn), motion (eq. 10, driving) and beam/SI-SDR kernels of the
cocktail-party experiment."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.mixture import GaussianMixture

from jaxssl.experiments.cocktail_party import motion, render, scene, voice

DATA = Path(__file__).parent / "test_cocktail_party_data" / "speakers"


def test_em_matches_scikit_learn(x64):
    rng = np.random.default_rng(0)
    X = np.vstack([rng.normal(0, 1, (150, 3)), rng.normal(4, 0.5, (100, 3))])
    init = voice.GMM(jnp.array([0.5, 0.5]), jnp.asarray(X[[0, 200]]), jnp.ones((2, 3)))
    ours = voice.fit_gmm(None, X, np.ones(len(X), bool), n_components=2, n_iter=7,
                         reg_covar=1e-3, init=init)
    sk = GaussianMixture(2, covariance_type="diag", max_iter=7, tol=0.0, reg_covar=1e-3,
                         weights_init=[0.5, 0.5], means_init=X[[0, 200]],
                         precisions_init=np.ones((2, 3))).fit(X)
    np.testing.assert_allclose(np.asarray(ours.means), sk.means_, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(ours.variances), sk.covariances_, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(ours.weights), sk.weights_, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(voice.gmm_loglik(ours, jnp.asarray(X))),
                               sk.score_samples(X), rtol=1e-9)
    # masked rows are ignored: padding with garbage changes nothing
    Xp = np.vstack([X, 1e3 * np.ones((5, 3))])
    m = np.r_[np.ones(len(X), bool), np.zeros(5, bool)]
    pad = voice.fit_gmm(None, Xp, m, n_components=2, n_iter=7, reg_covar=1e-3, init=init)
    np.testing.assert_allclose(np.asarray(pad.means), sk.means_, rtol=1e-9)


def test_speaker_gmms_identify_clean_words():
    names = ["george", "jackson", "lucas"]
    train = [list(voice.load_utterances(DATA, n, [10]).values()) for n in names]
    gmms = voice.train_speakers(jax.random.PRNGKey(0), train, n_components=4, n_iter=10)
    assert gmms.means.shape == (3, 4, 38)
    hits = 0
    for s, n in enumerate(names):
        test = voice.load_utterances(DATA, n, [0])
        joined = np.concatenate(list(test.values()))
        hits += int(np.argmax(voice.speaker_scores(gmms, *voice.features(jnp.asarray(joined))))
                    == s)
    assert hits == 3  # ten unseen words of each voice name their speaker
    with pytest.raises(ValueError, match="no folder"):
        voice.load_utterances(DATA, "nobody", [0])


def test_motion_direction_is_eq_10():
    d = motion.motion_direction(jnp.asarray(0.0), jnp.asarray([np.pi / 2, np.pi]),
                                jnp.asarray([True, False]), 2.0, jnp.asarray([1.0, 9.0]),
                                1.0, 0.5)
    ref = 2.0 * np.array([1, 0]) - 0.5 * np.array([0, 1])  # toward target, away from on one
    np.testing.assert_allclose(np.asarray(d), ref / np.linalg.norm(ref), atol=1e-6)


def test_drive_straight_stops_at_distance_and_faces_goal():
    st = motion.DriveState(jnp.asarray([1.0, 1.0, np.pi]), jnp.asarray(False), jnp.asarray(0.))
    people = jnp.asarray([[1e6, 1e6]])
    out, trail = motion.drive(st, jnp.asarray([6.0, 5.0]), 1.0, people, jnp.zeros(1),
                              jnp.zeros(1, bool), 1.0, jnp.zeros(1), 1.0, 0.0,
                              jnp.asarray([10.5, 10.5]), n_steps=80, params=motion.Drive())
    pos = np.asarray(out.pose[:2])
    assert bool(out.done)
    assert np.linalg.norm(pos - [6, 5]) == pytest.approx(1.0, abs=0.01)
    assert float(out.pose[2]) == pytest.approx(np.arctan2(5 - pos[1], 6 - pos[0]), abs=1e-5)
    assert float(out.path) >= np.hypot(5, 4) - 1.0 - 1e-3
    # the walls hold: a goal beyond the wall is approached only to the clearance
    out, trail = motion.drive(st, jnp.asarray([20.0, 1.0]), 0.5, people, jnp.zeros(1),
                              jnp.zeros(1, bool), 1.0, jnp.zeros(1), 1.0, 0.0,
                              jnp.asarray([10.5, 10.5]), n_steps=80, params=motion.Drive())
    assert np.asarray(trail)[:, 0].max() <= 10.5 - 0.4 + 1e-6


def test_face_hit_probability():
    p = motion.face_hit_probability([0.0, np.pi / 3, 2.0, 0.0], [1.0, 1.0, 1.0, 5.5],
                                    p_max=0.9, max_yaw=np.pi / 2, full_range=3.0,
                                    max_range=8.0)
    np.testing.assert_allclose(p, [0.9, 0.45, 0.0, 0.45])


def test_delay_and_sum_and_si_sdr():
    rng = np.random.default_rng(1)
    fs, n = 16000, 4000
    s = rng.standard_normal(n)
    mic = scene.array_offsets("uca16")
    az = 0.7
    tau = mic @ np.array([np.cos(az), np.sin(az), 0]) / 343.0
    f = np.fft.rfftfreq(2 * n, 1 / fs)
    S = np.fft.rfft(s, 2 * n)
    x = np.stack([np.fft.irfft(S * np.exp(2j * np.pi * f * t), 2 * n)[:n] for t in tau])
    y = np.asarray(render.delay_and_sum(jnp.asarray(x), jnp.asarray(mic), jnp.asarray(az),
                                        fs=fs))
    assert float(render.si_sdr(jnp.asarray(y), jnp.asarray(s), 0.0, fs=fs)) > 30
    off = np.asarray(render.delay_and_sum(jnp.asarray(x), jnp.asarray(mic),
                                          jnp.asarray(az + 1.5), fs=fs))
    assert float(render.si_sdr(jnp.asarray(off), jnp.asarray(s), 0.0, fs=fs)) < 10
    # SI-SDR against a NumPy formula, with a noisy estimate
    e = s + 0.3 * rng.standard_normal(n)
    a = e @ s / (s @ s)
    ref = 10 * np.log10(np.sum((a * s) ** 2) / np.sum((a * s - e) ** 2))
    assert float(render.si_sdr(jnp.asarray(e), jnp.asarray(s), 0.0, fs=fs)) == \
        pytest.approx(ref, abs=1e-3)


def test_episode_draws_respect_constraints():
    rng = scene.rng_of(0, 5, 0)
    ep = scene.draw_episode(rng, size=(10.5, 10.5), n_talkers=3, n_speakers=6,
                            min_separation=1.2, wall_margin=0.75, fov=np.deg2rad(60))
    pts = np.vstack([ep.talkers, ep.tv[None], ep.start[None, :2]])
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + 1e9 * np.eye(5)
    assert d.min() >= 1.2
    off = scene.wrap(scene.bearing(ep.talkers[ep.target], ep.start[:2]) - ep.start[2])
    assert abs(off) > np.deg2rad(30)
    assert len(set(ep.speakers.tolist())) == 3
    ep2 = scene.draw_episode(scene.rng_of(0, 5, 0), size=(10.5, 10.5), n_talkers=3,
                             n_speakers=6, min_separation=1.2, wall_margin=0.75,
                             fov=np.deg2rad(60))
    np.testing.assert_array_equal(ep.talkers, ep2.talkers)  # same seed, same episode
