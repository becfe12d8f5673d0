"""Diffuse noise: sinc(kd) coherence between mics (Habets & Gannot 2007)."""

import numpy as np
import pytest
from scipy.signal import csd, welch

from jaxssl.scene.noise import diffuse_coherence, diffuse_mixing, diffuse_noise, sensor_noise

FS = 16000
MICS = np.array([[0.0, 0.0, 1.0], [0.05, 0.0, 1.0], [0.0, 0.12, 1.0], [0.2, 0.15, 1.0]])


def test_mixing_reproduces_the_coherence_matrix():
    a = diffuse_mixing(MICS, FS, 256)
    f = np.fft.rfftfreq(256, 1 / FS)
    d = np.linalg.norm(MICS[:, None] - MICS[None], axis=-1)
    kd = 2 * np.pi * f[:, None, None] * d / 343.0
    with np.errstate(invalid="ignore", divide="ignore"):
        ref = np.where(kd == 0, 1.0, np.sin(kd) / kd)  # sin(kd)/kd, 1 at kd = 0
    assert np.allclose(diffuse_coherence(MICS, f), ref, atol=1e-12)
    assert np.allclose(a @ np.swapaxes(a, 1, 2), ref, atol=1e-9)


def test_diffuse_noise_coherence_matches_sinc_kd():
    y = diffuse_noise(np.random.default_rng(0), MICS, 6 * FS, FS)
    assert y.shape == (4, 6 * FS)
    assert np.allclose(np.mean(y**2, axis=1), 1.0, atol=0.02)
    for i, j in [(0, 1), (0, 2), (0, 3), (2, 3)]:
        f, pij = csd(y[i], y[j], fs=FS, nperseg=512)
        _, pii = welch(y[i], fs=FS, nperseg=512)
        _, pjj = welch(y[j], fs=FS, nperseg=512)
        coh = np.real(pij) / np.sqrt(pii * pjj)
        ref = np.sinc(2 * f * np.linalg.norm(MICS[i] - MICS[j]) / 343.0)
        # averaged over 16 bands of 500 Hz
        bands = np.array_split(np.arange(1, len(f) - 1), 16)
        err = np.mean([abs(coh[b].mean() - ref[b].mean()) for b in bands])
        assert err < 0.05, (i, j, err)
        # and the far-apart pair really is decorrelated at high frequencies
    assert abs(np.mean(y[0, :] * y[3, :])) < 0.2


def test_reproducible_and_pink_option():
    a = diffuse_noise(np.random.default_rng(5), MICS[:2], 4000, FS)
    b = diffuse_noise(np.random.default_rng(5), MICS[:2], 4000, FS)
    assert np.array_equal(a, b)
    p = diffuse_noise(np.random.default_rng(5), MICS[:2], 8 * FS, FS, color="pink")
    f, s = welch(p[0], fs=FS, nperseg=1024)
    lo, hi = s[(f > 200) & (f < 400)].mean(), s[(f > 3200) & (f < 6400)].mean()
    assert 8 < lo / hi < 32  # 1/f: 16x the power 4 octaves lower
    with pytest.raises(ValueError, match="color"):
        diffuse_noise(np.random.default_rng(0), MICS, 100, FS, color="blue")


def test_sensor_noise_independent_unit_power():
    n = sensor_noise(np.random.default_rng(1), 3, 50000)
    c = np.corrcoef(n)
    assert np.allclose(np.diag(c), 1) and np.abs(c - np.eye(3)).max() < 0.02
    assert np.allclose(n.var(axis=1), 1, atol=0.03)
