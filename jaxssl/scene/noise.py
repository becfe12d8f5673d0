"""Noise at the microphones: spatially diffuse noise and white sensor noise.

Diffuse noise follows the 3-D (spherically isotropic) diffuse-field
coherence between mics ``i`` and ``j`` at distance ``d_ij``:
``Γ_ij(f) = sin(k d) / (k d) = np.sinc(2 f d / c)``, ``k = 2π f / c``.
It is made as in Habets & Gannot: ``M`` independent white noises are taken
to the STFT domain and, in each bin, mixed by ``A(f) = V Λ^{1/2} V^T`` with
``Γ(f) = V Λ V^T`` (eigendecomposition, negative eigenvalues clipped), so
``A A^T = Γ``; back in the time domain the mics' cross-spectra follow Γ.

Levels (see :func:`mix_noise`): the diffuse noise's power per mic is
``P_ref / 10**(snr_db / 10)`` where ``P_ref`` is the power of the *nominal*
source signal at 1 m in free field, so the SNR at the array falls with the
source's distance and occlusion as it does in a real home; sensor noise is
white, independent per mic, at ``sensor_snr_db`` below the same reference.

References: E. A. P. Habets, S. Gannot, "Generating sensor signals in
isotropic noise fields", JASA 122(6), 2007; Cook et al., "Measurement of
correlation coefficients in reverberant sound fields", JASA 1955.
"""

from __future__ import annotations

import numpy as np

from jaxssl._checks import check_array, check_finite

__all__ = ["diffuse_coherence", "diffuse_mixing", "diffuse_noise", "sensor_noise",
           "noise_mixing", "noise_setting", "NOISE_DEFAULTS"]

NOISE_DEFAULTS = {"snr_db": 20.0, "sensor_snr_db": 50.0, "color": "white", "nfft": 1024,
                  "sound_speed": 343.0}


def noise_setting(spec, name):
    """Field ``name`` of a ``NoiseSpec``-like object or dict, else :data:`NOISE_DEFAULTS`."""
    if spec is None:
        return NOISE_DEFAULTS[name]
    v = spec.get(name) if isinstance(spec, dict) else getattr(spec, name, None)
    return NOISE_DEFAULTS[name] if v is None else v


def diffuse_coherence(mic_xyz, freqs, c: float = 343.0) -> np.ndarray:
    """Diffuse-field coherence ``[n_freqs, M, M]``: ``sinc(2 f d_ij / c)``."""
    mic_xyz = check_array("mic_xyz", mic_xyz, ndim=2, shape=(None, 3), dtype_kind="fiu")
    d = np.linalg.norm(mic_xyz[:, None, :] - mic_xyz[None, :, :], axis=-1)
    f = np.asarray(freqs, dtype=np.float64)
    return np.sinc(2.0 * f[:, None, None] * d[None] / c)


def diffuse_mixing(mic_xyz, fs: int, nfft: int = 1024, c: float = 343.0) -> np.ndarray:
    """Per-bin mixing matrices ``A [nfft//2+1, M, M]`` with ``A A^T = Γ(f)``."""
    freqs = np.fft.rfftfreq(nfft, 1.0 / fs)
    gamma = diffuse_coherence(mic_xyz, freqs, c)
    w, v = np.linalg.eigh(gamma)
    return v * np.sqrt(np.clip(w, 0.0, None))[:, None, :] @ np.swapaxes(v, 1, 2)


def noise_mixing(mic_xyz, fs: int, n_fft: int, diffuse_gain: float, sensor_gain: float,
                 c: float = 343.0) -> np.ndarray:
    """Per-bin mixing ``B [n_fft//2+1, M, M]`` of diffuse + sensor noise in one product.

    ``B(f) B(f)ᵀ = g_d Γ(f) + g_s I`` (``B = V (g_d Λ₊ + g_s)^{1/2} Vᵀ`` with ``Γ = V Λ Vᵀ``,
    negative eigenvalues clipped), so ``B z`` of white unit spectra ``z`` has the diffuse
    field's coherence at power ``g_d`` plus independent sensor noise at power ``g_s`` per
    mic (``jaxssl.data.mixing``'s ``'counter'`` generator).

    Args:
      mic_xyz: ``[M, 3]`` metres.
      fs: sample rate (Hz).
      n_fft: FFT length of the noise (bins ``k fs / n_fft``).
      diffuse_gain, sensor_gain: ``g_d``, ``g_s`` >= 0 (powers relative to the speech).
      c: speed of sound (m/s).

    References: Habets & Gannot, JASA 2007.
    """
    mic_xyz = check_array("mic_xyz", mic_xyz, ndim=2, shape=(None, 3), dtype_kind="fiu")
    check_finite("mic_xyz", mic_xyz)
    if not (diffuse_gain >= 0 and sensor_gain >= 0):
        raise ValueError(f"diffuse_gain, sensor_gain: expected >= 0, got {diffuse_gain}, "
                         f"{sensor_gain}")
    n_fft = int(n_fft)
    if n_fft < 2:
        raise ValueError(f"n_fft: expected >= 2, got {n_fft}")
    gamma = diffuse_coherence(mic_xyz, np.fft.rfftfreq(n_fft, 1.0 / fs), c)
    w, v = np.linalg.eigh(gamma)
    d = np.sqrt(float(diffuse_gain) * np.clip(w, 0.0, None) + float(sensor_gain))
    return v * d[:, None, :] @ np.swapaxes(v, 1, 2)


def _color_gain(freqs, color):
    if color == "white":
        return np.ones_like(freqs)
    if color == "pink":  # power ∝ 1/f above 50 Hz, flat below
        return 1.0 / np.sqrt(np.maximum(freqs, 50.0) / 1000.0)
    raise ValueError(f"noise.color: expected 'white' or 'pink', got {color!r}")


def diffuse_noise(rng: np.random.Generator, mic_xyz, n_samples: int, fs: int, *,
                  nfft: int = 1024, color: str = "white", c: float = 343.0,
                  mixing: np.ndarray | None = None) -> np.ndarray:
    """Spatially diffuse noise at the mics, ``[M, n_samples]`` float64, unit power per mic.

    Args:
      rng: NumPy generator (host-side randomness, e.g. :func:`jaxssl.acoustics.sample_rng`).
      mic_xyz: ``[M, 3]`` metres.
      n_samples: length.
      fs: sample rate (Hz).
      nfft: STFT size of the mixing (Hann, 50 % overlap; bins ``fs / nfft`` Hz apart).
      color: ``'white'`` or ``'pink'`` spectrum.
      mixing: precomputed :func:`diffuse_mixing` (same mics, fs, nfft) to save the
        eigendecompositions when making many samples.

    References: Habets & Gannot, JASA 2007 (the STFT-domain variant).
    """
    from scipy.signal import istft, stft

    mic_xyz = check_array("mic_xyz", mic_xyz, ndim=2, shape=(None, 3), dtype_kind="fiu")
    check_finite("mic_xyz", mic_xyz)
    m = mic_xyz.shape[0]
    n_samples = int(n_samples)
    a = diffuse_mixing(mic_xyz, fs, nfft, c) if mixing is None else mixing
    if a.shape != (nfft // 2 + 1, m, m):
        raise ValueError(f"mixing: expected shape {(nfft // 2 + 1, m, m)}, got {a.shape}")
    white = rng.standard_normal((m, n_samples + nfft))
    _, _, z = stft(white, nperseg=nfft, noverlap=nfft // 2, window="hann", boundary="even")
    freqs = np.fft.rfftfreq(nfft, 1.0 / fs)
    z = np.moveaxis(z, 1, 0)  # [F, M, T]; real BLAS matmuls on the real and imaginary parts
    z = (a @ z.real + 1j * (a @ z.imag)) * _color_gain(freqs, color)[:, None, None]
    z = np.moveaxis(z, 0, 1)  # [M, F, T]
    _, y = istft(z, nperseg=nfft, noverlap=nfft // 2, window="hann", boundary=True)
    y = y[:, nfft // 2 : nfft // 2 + n_samples]
    p = np.mean(y**2)
    return y / np.sqrt(p) if p > 0 else y


def sensor_noise(rng: np.random.Generator, n_mics: int, n_samples: int) -> np.ndarray:
    """Independent white Gaussian noise ``[n_mics, n_samples]``, unit power."""
    return rng.standard_normal((int(n_mics), int(n_samples)))
