"""Features of a batch of samples, by faster kernels equal to the reference functions to round-off.

:func:`features_batch` turns the VAD cuts of several layouts (:func:`jaxssl.data.mixing.
mix_batch`) into the bank's stored features (table in :mod:`jaxssl.data.bank`), in fixed
chunks of samples that run across the layouts (:func:`compute_features`); the
auto-encoder embeddings are encoded chunk by chunk, so spectra are never all in memory.
The test ``tests/data_bank/test_batched.py`` checks each kernel against its reference. What makes
them faster on the CPU (measured in ``evals/bench_bank.py``; XLA's gathers and its
reductions over a non-minor axis are slow there, GEMMs and fused elementwise loops fast):

* :func:`log_spectrum_frames` — :func:`jaxssl.signal.log_spectrum` (thesis preset) of the
  kept 255 frames x 255 bins only: the pruned DFT of the 256-sample frames
  (only the kept bins, instead of 1024-point FFTs of which 258 bins are dropped) as a
  strided convolution ``[T] * [256, 2 x 255]`` (a GEMM, no frame copies), squared
  magnitudes (no square root; the min-max scaling cancels the factor 2 of the log),
  ``[frames, freq]`` order;
* :func:`gcc_all_pairs` — :func:`jaxssl.doa.gcc_features` of all pairs: per-mic PHAT
  spectra, the pair products in real arithmetic from static slices (no gather), the
  ``2L + 1`` lags as one ``[pairs, 2F] @ [2F, 2L + 1]`` product;
* :func:`gccfb_pairs` — :func:`jaxssl.doa.gccfb`: per-mic unit spectra
  (``X_i X_j^* / |X_i X_j^*| = u_i u_j^*``), the frame average unrolled over the
  frames, and the mel weighting x lag phase as block-sparse products (each block of
  128 bins touches only the few bands it lies in).
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["log_spectrum_frames", "gcc_all_pairs", "gccfb_pairs", "feature_fns",
           "compute_features", "features_batch", "STORED_DTYPES"]

#: Stored dtype of each computed feature (``geometry`` is float32 too).
STORED_DTYPES = {"spectrum": np.uint8, "ae": np.float32, "gcc": np.float32,
                 "gccfb": np.float16}


@functools.lru_cache(maxsize=8)
def _spectrum_dft(nperseg: int, nfft: int, n_freq: int, window):
    """``[nperseg, 2 n_freq]`` float64: windowed cos | -sin of the first ``n_freq`` bins."""
    from jaxssl.signal.spectral import get_window

    win = np.asarray(get_window(window, nperseg)[0], np.float64)
    ang = 2 * np.pi * (np.outer(np.arange(nperseg), np.arange(n_freq)) % nfft) / nfft
    return np.concatenate([np.cos(ang), -np.sin(ang)], axis=1) * win[:, None]


def log_spectrum_frames(x, *, fs: float):
    """:func:`jaxssl.signal.log_spectrum` (thesis preset) of ``x [..., T]``, transposed.

    Returns:
      ``[..., n_frames, n_freq]`` = ``[..., 255, 255]`` in [0, 1] (``log_spectrum``'s
      ``[..., n_freq, n_frames]`` with the last two axes swapped; equal to round-off).
    """
    import jax
    import jax.numpy as jnp

    from jaxssl.signal.spectral import SPECTRUM_PRESETS, scaled_log

    p = SPECTRUM_PRESETS["thesis"]
    x = x[..., : min(p.n_samples(fs), p.samples_used)]
    const = jnp.max(x, axis=-1) == jnp.min(x, axis=-1)
    # the scaled log is gain invariant: unit peak keeps the squared magnitudes in range
    peak = jnp.max(jnp.abs(x), axis=-1, keepdims=True)
    x = x / jnp.where(peak > 0, peak, 1.0)
    half = p.nperseg // 2
    n_used = (p.n_frames - 1) * p.hop + p.nperseg  # stft()'s boundary='zeros' padding
    x = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(half, n_used - half - x.shape[-1])])
    dt = x.dtype
    lead = x.shape[:-1]
    w = jnp.asarray(_spectrum_dft(p.nperseg, p.nfft, p.n_freq, p.window), dt)
    # frames x DFT as a strided 1-D convolution (no [frames, nperseg] copy)
    y = jax.lax.conv_general_dilated(x.reshape((-1, n_used, 1)), w[:, None, :], (p.hop,),
                                     "VALID", dimension_numbers=("NWC", "WIO", "NWC"))
    y = y.reshape(lead + (p.n_frames, 2 * p.n_freq))
    power = y[..., : p.n_freq] ** 2 + y[..., p.n_freq :] ** 2  # |z|^2 (x window sum^2)
    return scaled_log(power, const, rel_floor=p.rel_floor, power=True)


@functools.lru_cache(maxsize=8)
def _lag_dft(n: int, max_lag: int):
    """``[2 (n//2 + 1), 2L + 1]`` float64: Hermitian-weighted cos | -sin of the lags."""
    k = np.arange(n // 2 + 1)
    lags = np.arange(-max_lag, max_lag + 1)
    ang = 2 * np.pi * (np.outer(k, lags) % n) / n  # exact phase: integer k·l mod n
    w = np.where((k == 0) | (2 * k == n), 1.0, 2.0)[:, None] / n
    return np.concatenate([w * np.cos(ang), -w * np.sin(ang)], axis=0)


def _pair_rows(a, b, fn):
    """``concat_i fn(a_i, b_i, a_{j>i}, b_{j>i})`` over ``i`` (axis -2: mics), i.e. all
    pairs ``i < j`` in :func:`jaxssl.arrays.mic_pairs` order, by static slices."""
    import jax.numpy as jnp

    m = a.shape[-2]
    return jnp.concatenate([fn(a[..., i : i + 1, :], b[..., i : i + 1, :], a[..., i + 1 :, :],
                               b[..., i + 1 :, :]) for i in range(m - 1)], axis=-2)


def gcc_all_pairs(x, *, max_lag: int):
    """:func:`jaxssl.doa.gcc_features` of ``x [..., M, T]`` for all pairs
    (``jaxssl.arrays.mic_pairs(M)``): ``[..., M (M-1) / 2, 2 max_lag + 1]`` in [0, 1].

    The ``2 T - 1``-point spectra by :func:`jaxssl.signal.rfft_any` (that length has a
    large prime factor); per pair the cross-spectrum's real and imaginary parts, each
    times its half of the lag DFT (two GEMMs, no concatenated ``[pairs, 2F]`` copy). The
    pair products are memory-bound (``M (M-1) / 2 x F`` values against ``M x F`` in), so
    the samples of a batch go one at a time (``lax.map``): a pair row stays in cache
    between its products and its GEMM (~1.5x faster on CPU than the batch at once).
    """
    import jax
    import jax.numpy as jnp

    from jaxssl.doa.gcc import minmax_unit, phat
    from jaxssl.signal.bluestein import rfft_any

    n = 2 * x.shape[-1] - 1
    e = _lag_dft(n, max_lag)
    n_f = n // 2 + 1
    ec, es = jnp.asarray(e[:n_f], x.dtype), jnp.asarray(e[n_f:], x.dtype)  # [F, D] each

    def lags(ai, bi, aj, bj):  # Y = P_i conj(P_j): Re = ai aj + bi bj, Im = bi aj - ai bj
        return (ai * aj + bi * bj) @ ec + (bi * aj - ai * bj) @ es

    def one(ab):  # ([M, F], [M, F]) -> [pairs, D]
        return minmax_unit(_pair_rows(ab[0], ab[1], lags))

    p = phat(rfft_any(x, n))  # [..., M, F]
    if x.ndim == 2:
        return one((p.real, p.imag))
    lead = x.shape[:-2]
    p = p.reshape((-1,) + p.shape[-2:])
    out = jax.lax.map(one, (p.real, p.imag))
    return out.reshape(lead + out.shape[1:])


@functools.lru_cache(maxsize=8)
def _gccfb_blocks(fs, nperseg, n_mels, fmin, fmax, max_lag, block=128):
    """Block-sparse mel x phase kernels: ``[(s, e, b0, b1, K [2 (e - s), (b1 - b0) D])]``
    with ``K = [w_b(f) cos(2π f d); w_b(f) sin(2π f d)]`` for bins ``s..e``, bands
    ``b0..b1`` (the only ones with weight there)."""
    from jaxssl.signal import mel_filterbank

    w = mel_filterbank(n_mels, nperseg, fs, fmin, fmax, normalize="sum")  # [B, F] float64
    n_f = nperseg // 2 + 1
    ph = 2 * np.pi * (np.arange(n_f) / nperseg)[:, None] * np.arange(-max_lag, max_lag + 1)
    out = []
    for s in range(0, n_f, block):
        e = min(n_f, s + block)
        bands = np.flatnonzero(np.any(w[:, s:e] != 0, axis=1))
        if len(bands):
            b0, b1 = int(bands[0]), int(bands[-1]) + 1
            wt = w[b0:b1, s:e].T[:, :, None]  # [f, b, 1]
            k = np.concatenate([(wt * np.cos(ph[s:e, None, :])).reshape(e - s, -1),
                                (wt * np.sin(ph[s:e, None, :])).reshape(e - s, -1)])
            out.append((s, e, b0, b1, k))
    return tuple(out)


def gccfb_pairs(x, *, fs, n_mels, fmin, fmax, max_lag, nperseg, hop):
    """:func:`jaxssl.doa.gccfb` of ``x [..., M, T]`` for all pairs (``mic_pairs(M)``).

    ``g[p, b, d] = Σ_f w̄_b(f) (Re p̄[p, f] cos(2π f d) + Im p̄[p, f] sin(2π f d))`` with
    ``p̄ = mean_t u_i u_j^*``, ``u = X / |X|`` (0 where ``X = 0``) the Hann STFT's unit
    spectra. Returns ``[..., P, n_mels, 2 max_lag + 1]`` in [0, 1].
    """
    import jax.numpy as jnp
    import scipy.signal

    from jaxssl.signal.spectral import _frames

    dt = x.dtype
    lead = x.shape[:-2]
    win = jnp.asarray(scipy.signal.get_window("hann", nperseg), dt)  # stft()'s window
    z = jnp.fft.rfft(_frames(x, nperseg, hop, "zeros", True) * win, axis=-1)  # [..., M, T, F]
    mag = jnp.abs(z)
    zero = mag == 0
    u = jnp.where(zero, 0, z / jnp.where(zero, 1, mag))  # scipy's 1/sum(win) cancels here
    a, b = u.real, u.imag
    n_t = a.shape[-2]

    def frame_mean(ai, bi, aj, bj):  # mean_t of u_i conj(u_j), unrolled over the frames
        re = sum(ai[..., t, :] * aj[..., t, :] + bi[..., t, :] * bj[..., t, :]
                 for t in range(n_t))
        im = sum(bi[..., t, :] * aj[..., t, :] - ai[..., t, :] * bj[..., t, :]
                 for t in range(n_t))
        return jnp.stack([re, im], axis=-2) / n_t  # [..., n_j, 2, F]

    m = a.shape[-3]
    pb = jnp.concatenate([frame_mean(a[..., i : i + 1, :, :], b[..., i : i + 1, :, :],
                                     a[..., i + 1 :, :, :], b[..., i + 1 :, :, :])
                          for i in range(m - 1)], axis=-3)  # [..., P, 2, F]
    n_p = pb.shape[-3]
    pb = pb.reshape((-1, 2, pb.shape[-1]))
    n_d = 2 * max_lag + 1
    g = 0
    for s, e, b0, b1, k in _gccfb_blocks(fs, nperseg, n_mels, fmin, fmax, max_lag):
        y = pb[:, :, s:e].reshape(len(pb), -1) @ jnp.asarray(k, dt)  # [N, (b1 - b0) D]
        g = g + jnp.pad(y, ((0, 0), (b0 * n_d, (n_mels - b1) * n_d)))
    g = g.reshape(lead + (n_p, n_mels, n_d))
    return jnp.clip(0.5 * (g + 1.0), 0.0, 1.0)


@functools.lru_cache(maxsize=16)
def feature_fns(features, fs, n_mics, max_lag, gccfb_items):
    """Jitted chunk functions ``{name: f(cuts [C, M, T]) -> stored values}`` (as the bank's
    ``_feature_fns``; the spectrum as uint8 ``[C, M, 255, 255]`` ``round(255 s)``)."""
    import jax
    import jax.numpy as jnp

    g = dict(gccfb_items)
    fns = {}
    if "spectrum" in features:
        fns["spectrum"] = jax.jit(lambda x: jnp.swapaxes(
            jnp.round(log_spectrum_frames(x, fs=fs) * 255.0).astype(jnp.uint8), -1, -2))
    if "gcc" in features and n_mics > 1:
        fns["gcc"] = jax.jit(lambda x: gcc_all_pairs(x, max_lag=max_lag))
    if "gccfb" in features and n_mics > 1:
        fns["gccfb"] = jax.jit(lambda x: gccfb_pairs(x, fs=fs, **g))
    return fns


def compute_features(cuts, features, fs, params, *, encoder=None, geometry=None,
                     make_fns=None, chunk=None, progress=False):
    """Stored features of the cuts ``[n, M, T]`` of one recipe (fs, mics, parameters).

    Args:
      cuts: float32 ``[n, M, T]`` VAD cuts.
      features: names among ``('spectrum', 'ae', 'gcc', 'gccfb', 'geometry')``.
      fs: sample rate (Hz).
      params: :func:`jaxssl.data.bank.feature_params` (``max_lag``, ``gccfb``).
      encoder: trained :class:`jaxssl.nn.autoencoder.AEParams` (feature ``'ae'``: each
        chunk's uint8 spectra are encoded; the spectra are kept only if asked for).
      geometry: ``[G]`` the layout's geometry feature (feature ``'geometry'``).
      make_fns: the chunk-function factory (default :func:`feature_fns`).
      chunk: samples per jitted call (default ``jaxssl.data.bank.CHUNK``; the last
        chunk is zero-padded, so a sample's features never depend on ``n``).
      progress: a tqdm bar over the samples.

    Returns:
      ``{name: array [n, ...]}`` in :data:`STORED_DTYPES` (shapes in
      :mod:`jaxssl.data.bank`).

    Raises:
      ValueError: ``'gcc'`` / ``'gccfb'`` with one microphone, ``'ae'`` without an encoder,
        ``'geometry'`` without ``geometry``.
    """
    import jax.numpy as jnp
    from tqdm.auto import tqdm

    from jaxssl.data.bank import CHUNK, FEATURES

    chunk = CHUNK if chunk is None else int(chunk)
    cuts = np.asarray(cuts, np.float32)
    if cuts.ndim != 3:
        raise ValueError(f"cuts: expected [n, M, T], got shape {cuts.shape}")
    n, m = cuts.shape[:2]
    if "ae" in features and encoder is None:
        raise ValueError("features: 'ae' needs encoder= a trained jaxssl.nn.autoencoder.AEParams")
    if "geometry" in features and geometry is None:
        raise ValueError("features: 'geometry' needs geometry= the layout's geometry feature")
    for k in ("gcc", "gccfb"):
        if k in features and m < 2:
            raise ValueError(f"features: {k!r} needs at least 2 microphones, got {m}")
    need = tuple(f for f in FEATURES if f in features or (f == "spectrum" and "ae" in features))
    fns = (make_fns or feature_fns)(tuple(f for f in need if f in ("spectrum", "gcc", "gccfb")),
                                    int(fs), m, params["max_lag"],
                                    tuple(sorted(params["gccfb"].items())))
    if "ae" in features:
        from jaxssl.nn import autoencoder as ae
    parts = {k: [] for k in fns}
    parts.update({"ae": []} if "ae" in features else {})
    bar = tqdm(total=n, desc="features", unit="sample", disable=not progress, leave=False)
    for s in range(0, n, chunk):
        x = cuts[s : s + chunk]
        pad = chunk - len(x)
        if pad:  # fixed chunk shape: one compile, results independent of n
            x = np.concatenate([x, np.zeros((pad,) + x.shape[1:], x.dtype)])
        x = jnp.asarray(x)  # one transfer for every feature
        for k, f in fns.items():
            parts[k].append(np.asarray(f(x))[: chunk - pad].astype(STORED_DTYPES[k]))
        if "ae" in features:  # encode this chunk's spectra; keep them only if asked for
            parts["ae"].append(np.asarray(ae.encode(encoder, parts["spectrum"][-1]),
                                          np.float32))
            if "spectrum" not in features:
                parts["spectrum"].pop()
        bar.update(chunk - pad)
    bar.close()
    out = {k: np.concatenate(v) if v else np.zeros((0,), STORED_DTYPES[k])
           for k, v in parts.items() if k in features}
    if "geometry" in features:
        g = np.asarray(geometry, np.float32)
        out["geometry"] = np.broadcast_to(g, (n, len(g))).copy()
    return {f: out[f] for f in FEATURES if f in out}


def features_batch(scenes, mic_xyz, params, cuts, features, *, encoder=None, make_fns=None):
    """Stored features of the cuts of a batch of layouts (:func:`compute_features` each).

    Layouts with one feature recipe (fs, mic count, ``params``) share chunks, so a short
    layout does not cost a padded chunk of its own; a sample's features do not depend on
    the other samples of its chunk.

    Args:
      scenes: ``L`` scenes (``fs``; ``geometry`` when asked for).
      mic_xyz: per layout ``[M, 3]`` mic positions (m).
      params: per layout :func:`jaxssl.data.bank.feature_params` (+ the ``'ae'`` identity).
      cuts: per layout float32 ``[n_l, M, T]`` (:attr:`jaxssl.data.mixing.Mixed.cuts`).
      features: feature names (see :func:`compute_features`).
      encoder, make_fns: as in :func:`compute_features`.

    Returns:
      list of ``L`` dicts ``{name: [n_l, ...]}`` in :data:`STORED_DTYPES`.
    """
    import json

    scenes, mic_xyz, params, cuts = list(scenes), list(mic_xyz), list(params), list(cuts)
    if not len(scenes) == len(mic_xyz) == len(params) == len(cuts):
        raise ValueError(f"features_batch: scenes, mic_xyz, params and cuts must have one "
                         f"entry per layout, got {len(scenes)}, {len(mic_xyz)}, "
                         f"{len(params)}, {len(cuts)}")
    groups = {}
    for j, (scene, mic, p) in enumerate(zip(scenes, mic_xyz, params, strict=True)):
        k = (int(scene.fs), len(mic), json.dumps(p, sort_keys=True))
        groups.setdefault(k, []).append(j)
    no_geom = tuple(f for f in features if f != "geometry")
    out = [None] * len(scenes)
    for js in groups.values():
        j0 = js[0]
        feats = compute_features(np.concatenate([cuts[j] for j in js]), no_geom,
                                 int(scenes[j0].fs), params[j0], encoder=encoder,
                                 make_fns=make_fns) if no_geom else {}
        base = 0
        for j in js:
            n = len(cuts[j])
            out[j] = {k: v[base : base + n] for k, v in feats.items()}
            if "geometry" in features:
                g = np.asarray(scenes[j].geometry, np.float32)
                out[j]["geometry"] = np.broadcast_to(g, (n, len(g))).copy()
            out[j] = {f: out[j][f] for f in features if f in out[j]}
            base += n
    return out
