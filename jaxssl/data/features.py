"""Faster kernels for the bank's features, numerically equal to the reference functions.

:func:`log_spectrum_frames` computes :func:`jaxssl.signal.log_spectrum` (thesis preset)
but only the kept frames and bins (255 of the 259 frames, 255 of the 513 bins) and in
``[frames, freq]`` order, so no complex transpose is needed; the bank transposes the
uint8 result. :func:`gccfb_pairs` computes :func:`jaxssl.doa.gccfb` with the mel
weighting of all pairs and lags as one matrix product (instead of one small product per
pair). :func:`feature_fns` builds the jitted per-chunk functions of the batched bank
path (:mod:`jaxssl.data.batched`); GCC is the reference kernel
(:func:`jaxssl.doa.gcc_features`). The test
``tests/data_bank/test_batched.py`` checks them against the reference functions.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["log_spectrum_frames", "gccfb_pairs", "feature_fns"]


def log_spectrum_frames(x, *, fs: float):
    """:func:`jaxssl.signal.log_spectrum` (thesis preset) of ``x [..., T]``, transposed.

    Returns:
      ``[..., n_frames, n_freq]`` = ``[..., 255, 255]`` in [0, 1] (``log_spectrum``'s
      ``[..., n_freq, n_frames]`` with the last two axes swapped).
    """
    import jax.numpy as jnp

    from jaxssl.signal.spectral import SPECTRUM_PRESETS, _frames, get_window

    p = SPECTRUM_PRESETS["thesis"]
    x = x[..., : min(p.n_samples(fs), p.samples_used)]
    const = jnp.max(x, axis=-1) == jnp.min(x, axis=-1)
    if x.shape[-1] < p.samples_used:
        x = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, p.samples_used - x.shape[-1])])
    dt = x.dtype
    win = np.asarray(get_window(p.window, p.nperseg)[0], np.float64)
    frames = _frames(x, p.nperseg, p.hop, "zeros", True)[..., : p.n_frames, :]
    z = jnp.fft.rfft(frames * jnp.asarray(win, dt), n=p.nfft, axis=-1)[..., : p.n_freq]
    mag = jnp.abs(z) / jnp.asarray(win.sum(), dt)
    peak = jnp.max(mag, axis=(-2, -1), keepdims=True)
    floor = jnp.maximum(peak * p.rel_floor, jnp.finfo(dt).tiny)
    logm = jnp.log10(jnp.maximum(mag, floor))
    lo = jnp.min(logm, axis=(-2, -1), keepdims=True)
    hi = jnp.max(logm, axis=(-2, -1), keepdims=True)
    rng = hi - lo
    ok = (rng > 0) & ~const[..., None, None]
    scaled = jnp.clip((logm - lo) / jnp.where(ok, rng, 1.0), 0.0, 1.0)
    return jnp.where(ok, scaled, 0.0).astype(dt)


def gccfb_pairs(x, pairs, *, fs, n_mels, fmin, fmax, max_lag, nperseg, hop):
    """:func:`jaxssl.doa.gccfb` of ``x [M, T]`` (same arguments and result, jittable).

    ``g[p, b, d] = Σ_f w̄_b(f) (Re p̄[p, f] cos(2π f d) + Im p̄[p, f] sin(2π f d))`` with
    ``p̄`` the frame-averaged PHAT cross-spectrum: the weighting is one
    ``[B, F] @ [F, P·D]`` product.
    """
    import jax.numpy as jnp

    from jaxssl.doa.gcc import _gccfb_weights
    from jaxssl.signal import stft

    dt = x.dtype
    z = stft(x, nperseg=nperseg, noverlap=nperseg - hop, nfft=nperseg, window="hann")  # [M,F,T]
    cpsd = z[pairs[:, 0]] * jnp.conj(z[pairs[:, 1]])  # [P, F, T]
    mag = jnp.abs(cpsd)
    zero = mag == 0
    pbar = jnp.mean(jnp.where(zero, 0, cpsd / jnp.where(zero, 1, mag)), axis=-1)  # [P, F]
    w = _gccfb_weights(fs, nperseg, n_mels, fmin, fmax, dt)  # [B, F]
    f = np.arange(nperseg // 2 + 1) / nperseg
    ph = 2 * np.pi * f[:, None] * np.arange(-max_lag, max_lag + 1)[None, :]  # [F, D]
    cos, sin = jnp.asarray(np.cos(ph), dt), jnp.asarray(np.sin(ph), dt)
    q = pbar.real[:, :, None] * cos[None] + pbar.imag[:, :, None] * sin[None]  # [P, F, D]
    n_p, n_f, n_d = q.shape
    g = (w @ jnp.transpose(q, (1, 0, 2)).reshape(n_f, n_p * n_d)).reshape(-1, n_p, n_d)
    return jnp.clip(0.5 * (jnp.transpose(g, (1, 0, 2)) + 1.0), 0.0, 1.0)


@functools.lru_cache(maxsize=16)
def feature_fns(features, fs, n_mics, max_lag, gccfb_items):
    """Jitted chunk functions ``{name: f(cuts [C, M, T]) -> stored values}`` (as the bank's
    ``_feature_fns``; the spectrum as uint8 ``[C, M, 255, 255]`` ``round(255 s)``)."""
    import jax
    import jax.numpy as jnp

    from jaxssl import arrays, doa

    pairs = arrays.mic_pairs(n_mics)
    g = dict(gccfb_items)
    fns = {}
    if "spectrum" in features:
        fns["spectrum"] = jax.jit(lambda x: jnp.swapaxes(
            jnp.round(log_spectrum_frames(x, fs=fs) * 255.0).astype(jnp.uint8), -1, -2))
    if "gcc" in features and n_mics > 1:
        fns["gcc"] = jax.jit(jax.vmap(lambda x: doa.gcc_features(x, pairs, max_lag=max_lag)))
    if "gccfb" in features and n_mics > 1:
        pj = jnp.asarray(pairs, jnp.int32)
        fns["gccfb"] = jax.jit(jax.vmap(lambda x: gccfb_pairs(x, pj, fs=fs, **g)))
    return fns
