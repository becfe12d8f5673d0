"""Multi-source MUSIC of the cocktail-party robot: SEVD-MUSIC and GSVD-MUSIC per frame.

SEVD-MUSIC (standard eigenvalue decomposition) follows the AV-SSLT paper's eqs. 4-8:
per bin ``ω`` the covariance is averaged over the last ``T_r`` frames,
``R(ω, f) = (1/T_r) Σ_{i<T_r} X(ω, f+i) X(ω, f+i)^H``, decomposed, and the spectrum is
``ζ(θ, ω, f) = |a^H a| / Σ_{i>N_s} |a^H e_i|^p`` (``p = 1`` in the paper; ``p = 2`` is
Schmidt's / pyroomacoustics' ``1/||E_n^H a||²`` up to the constant ``|a^H a| = M``), and
``ζ̄(θ, f)`` is its mean over the bins. GSVD-MUSIC whitens by a noise covariance ``K(ω)``
first (generalized eigenvectors of ``R e = λ K e``), so a stationary noise source such as a
TV or a fan stops producing a peak.

Kernels work on one recording (``[n_mics, n_freq, n_frames]``) and are jittable; batch
recordings (episodes, poses) with ``jax.vmap``. Frames are windows ``f = 0, hop, 2 hop, ...``
of ``T_r`` frames each.

References: R. Schmidt, "Multiple emitter location and signal parameter estimation",
IEEE TAP 1986; K. Nakamura, K. Nakadai, H. G. Okuno, "A real-time super-resolution robot
audition system that improves the robustness of simultaneous speech recognition",
Advanced Robotics 2013 (GSVD-MUSIC, HARK); Z. Shi, L. Zhang, D. Wang, "Audio-visual sound
source localization and tracking based on mobile robot for the cocktail party problem",
Applied Sciences 13(10), 2023 (eqs. 4-8).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl import doa

__all__ = ["Sources", "window_covariances", "sevd_music", "gsvd_music", "noise_covariance",
           "active_sources", "steering_table", "band_bins"]


def band_bins(fs: float, nfft: int, f_lo: float, f_hi: float) -> np.ndarray:
    """STFT bin indices with ``f_lo <= k fs / nfft <= f_hi`` (Hz), int ``[n_bins]``."""
    k = np.arange(nfft // 2 + 1)
    f = k * fs / nfft
    sel = k[(f >= f_lo) & (f <= f_hi)]
    if sel.size == 0:
        raise ValueError(f"band: no STFT bin between {f_lo} and {f_hi} Hz at fs={fs}, "
                         f"nfft={nfft}")
    return sel


def steering_table(mic_xyz, azimuths, bins, *, fs: float, nfft: int, c: float = 343.0):
    """Far-field steering vectors ``[n_az, n_bins, n_mics]`` for the given STFT bins.

    ``a_m = exp(+j ω τ_m)``, ``τ_m = u(θ)·r_m / c`` (pyroomacoustics' convention, the
    positions relative to the array centre are what matters for MUSIC).
    """
    freqs = np.asarray(bins, np.float64) * fs / nfft
    return doa.steering(mic_xyz, azimuths, freqs, c=c)


@partial(jax.jit, static_argnames=("t_r", "hop"))
def window_covariances(X, *, t_r: int, hop: int):
    """Frame-averaged covariances ``R(ω, f)`` of eq. 5, ``[n_win, n_bins, M, M]``.

    Args:
      X: complex STFT ``[n_mics, n_bins, n_frames]`` (the band already selected).
      t_r: frames averaged per window (``T_r``), ``1 <= t_r <= n_frames``.
      hop: frames between window starts (``n_win = (n_frames - t_r) // hop + 1``).

    When ``hop`` divides ``t_r`` the frames are summed in blocks of ``hop`` first (one
    ``[M, M]`` product per block, no per-frame outer products are stored).
    """
    n_t = X.shape[-1]
    n_win = (n_t - t_r) // hop + 1
    if n_win == 1:  # one covariance (pyroomacoustics' MUSIC)
        return (jnp.einsum("mkt,nkt->kmn", X[..., :t_r], jnp.conj(X[..., :t_r])) / t_r)[None]
    if t_r % hop == 0:
        n_blk = (n_win - 1) + t_r // hop
        Xb = X[..., : n_blk * hop].reshape(X.shape[0], X.shape[1], n_blk, hop)
        blk = jnp.einsum("mkjh,nkjh->jkmn", Xb, jnp.conj(Xb))  # [n_blk, K, M, M]
        csum = jnp.concatenate([jnp.zeros_like(blk[:1]), jnp.cumsum(blk, axis=0)])
        w = jnp.arange(n_win)
        return (csum[w + t_r // hop] - csum[w]) / t_r
    outer = jnp.einsum("mkt,nkt->tkmn", X, jnp.conj(X))  # [T, K, M, M]
    csum = jnp.concatenate([jnp.zeros_like(outer[:1]), jnp.cumsum(outer, axis=0)])
    starts = jnp.arange(0, n_t - t_r + 1, hop)
    return (csum[starts + t_r] - csum[starts]) / t_r


def _spectrum(vecs, a, *, num_src: int, power: int):
    """Broadband ``ζ̄(θ)`` from eigenvectors ``[K, M, M]`` (ascending) and ``a [A, K, M]``."""
    n_mics = vecs.shape[-1]
    num = jnp.sum(a.real**2 + a.imag**2, axis=-1)  # |a^H a|
    if power == 2 and num_src < n_mics - num_src:
        # Σ_noise |a^H e_i|² = |a|² - Σ_signal |a^H e_i|²: project on the smaller subspace
        c = jnp.einsum("akm,kmn->akn", jnp.conj(a), vecs[..., n_mics - num_src:])
        den = num - jnp.sum(c.real**2 + c.imag**2, axis=-1)
    else:
        En = vecs[..., : n_mics - num_src]  # noise subspace, [K, M, M - Ns]
        r = jnp.einsum("akm,kmn->akn", jnp.conj(a), En)
        mag2 = r.real**2 + r.imag**2
        den = jnp.sum(mag2 if power == 2 else jnp.sqrt(mag2) ** power, axis=-1)
    zeta = num / jnp.maximum(den, n_mics * jnp.finfo(den.dtype).eps)
    return jnp.mean(zeta, axis=1)  # eq. 8: mean over the band


@partial(jax.jit, static_argnames=("num_src", "t_r", "hop", "power"))
def sevd_music(X, a, *, num_src: int, t_r: int, hop: int, power: int = 1):
    """SEVD-MUSIC pseudo-spectra per window, ``[n_win, n_az]``.

    Args:
      X: complex STFT ``[n_mics, n_bins, n_frames]`` of the band ``[i_low, i_high]``.
      a: steering table ``[n_az, n_bins, n_mics]`` (:func:`steering_table`).
      num_src: signal-subspace dimension ``N_s`` (``1 <= N_s < n_mics``).
      t_r, hop: frames per averaged covariance and frames between windows.
      power: exponent of ``|a^H e_i|`` in the denominator (1: the paper's eq. 6; 2:
        Schmidt / pyroomacoustics, then ``ζ̄ = M ×`` pyroomacoustics' ``grid.values``).

    Returns:
      ``ζ̄(θ, f)`` (eq. 8), one row per window.
    """
    R = window_covariances(X, t_r=t_r, hop=hop)
    _, vecs = jnp.linalg.eigh(R)  # ascending eigenvalues
    return jax.vmap(partial(_spectrum, a=a, num_src=num_src, power=power))(vecs)


@jax.jit
def noise_covariance(N, reg: float = 1e-3):
    """Noise covariance ``K(ω)`` ``[n_bins, M, M]`` from noise-only STFT frames ``[M, K, T]``.

    Diagonal loading ``reg · tr(K)/M`` keeps it invertible (a single noise source makes it
    nearly rank one).
    """
    K = jnp.einsum("mkt,nkt->kmn", N, jnp.conj(N)) / N.shape[-1]
    n_mics = N.shape[0]
    load = reg * jnp.real(jnp.trace(K, axis1=-2, axis2=-1)) / n_mics
    return K + load[:, None, None] * jnp.eye(n_mics, dtype=K.dtype)


def _inv_sqrt(K):
    w, V = jnp.linalg.eigh(K)
    return (V * (1.0 / jnp.sqrt(jnp.maximum(w, jnp.finfo(w.dtype).tiny)))[..., None, :]) \
        @ jnp.conj(jnp.swapaxes(V, -1, -2))


@partial(jax.jit, static_argnames=("num_src", "t_r", "hop", "power"))
def gsvd_music(X, K, a, *, num_src: int, t_r: int, hop: int, power: int = 1):
    """GSVD-MUSIC pseudo-spectra per window, ``[n_win, n_az]``: MUSIC after noise whitening.

    ``R_w = K^{-1/2} R K^{-1/2}``, ``a_w = K^{-1/2} a``, eigenvectors ``e'_i`` of ``R_w``;
    ``ζ = |a_w^H a_w| / Σ_{i>N_s} |a_w^H e'_i|^p``. Since ``a_w^H e'_i = a^H e_i`` with
    ``e_i = K^{-1/2} e'_i`` the generalized eigenvectors of ``R e = λ K e``, this is the
    generalized-eigenvector MUSIC of HARK. With ``K = I`` it equals :func:`sevd_music`.

    Args:
      X: complex STFT ``[n_mics, n_bins, n_frames]``.
      K: noise covariance ``[n_bins, n_mics, n_mics]`` (Hermitian positive definite,
        :func:`noise_covariance`).
      a, num_src, t_r, hop, power: as :func:`sevd_music`.
    """
    W = _inv_sqrt(K)  # [K, M, M], Hermitian
    Xw = jnp.einsum("kmn,nkt->mkt", W, X)
    aw = jnp.einsum("kmn,akn->akm", W, a)  # K^{-1/2} a (W Hermitian)
    R = window_covariances(Xw, t_r=t_r, hop=hop)
    _, vecs = jnp.linalg.eigh(R)
    return jax.vmap(partial(_spectrum, a=aw, num_src=num_src, power=power))(vecs)


class Sources(NamedTuple):
    """Active sources found in one pseudo-spectrum, strongest first.

    Attributes:
      azimuth: ``[max_src]`` radians (array frame).
      value: ``[max_src]`` ``ζ̄`` at the peak.
      active: bool ``[max_src]``: a separated local maximum above the threshold.
    """

    azimuth: jax.Array
    value: jax.Array
    active: jax.Array


@partial(jax.jit, static_argnames=("max_src",))
def active_sources(spectrum, azimuths, *, max_src: int, threshold: float,
                   min_separation: float = 0.0):
    """The at most ``max_src`` peaks of ``ζ̄`` above ``threshold × median(ζ̄)``.

    The paper keeps "the peaks larger than a threshold"; the threshold here is relative to
    the spectrum's median over the grid, so it does not depend on the signal level. The
    strongest peak is always active.

    Args:
      spectrum: ``[n_az]``; azimuths: ``[n_az]`` radians, circular order.
      max_src: most sources reported (static).
      threshold: peak-to-median ratio (> 0).
      min_separation: radians between reported peaks.
    """
    pk = doa.find_peaks(spectrum, azimuths, num_src=max_src, min_separation=min_separation)
    med = jnp.median(spectrum)
    active = pk.valid & (pk.value >= threshold * med)
    # the strongest peak always counts: the robot needs at least one direction to look at
    active = active.at[0].set(True)
    return Sources(pk.azimuth, pk.value, active)
