"""Recordings of a batch of samples: speech ⊛ RIRs + diffuse and sensor noise, input gain, VAD cut.

The per-batch form of :func:`jaxssl.data.bank.mix_sample` (same recipe, same random
draws from each sample's key, float32): :func:`mix_batch` takes the RIRs of several
layouts and returns, per layout, the VAD cuts of its kept samples. Samples of all the
layouts run through one jitted program in chunks of :data:`MIX_CHUNK` (no padding per
layout); WebRTC VAD runs per sample on the host, on mic 0 only.

Per sample (key ``k``): source ``s = draw_speech(sample_rng(k, TAG_SPEECH))``
(``LEAD_S`` of silence + an excerpt), reverberant speech ``s ⊛ h_m`` at every mic by
FFT, + Habets diffuse noise (:func:`diffuse_noise_jax`) at ``noise.snr_db`` below the
speech power over the excerpt, + white sensor noise at ``noise.sensor_noise_db``, an
input gain to a peak of ``AGC_PEAK``, the WebRTC VAD onset on mic 0 and a cut of
``speech.segment_s`` from there at every mic. The convolution skips the source's
``LEAD_S`` of leading zeros (an FFT of ``excerpt + taps - 1`` points, not of the whole
recording).

Two noise generators (``draws=``):

* ``'numpy'`` (default, the per-sample path's): NumPy normals of ``sample_rng(k,
  TAG_NOISE)`` drawn on the host, STFT-domain Habets mixing, equal to
  :func:`jaxssl.data.bank.mix_sample` to float32 round-off;
* ``'counter'``: one pass on the device. Per sample a counter-based generator (a keyed
  32-bit integer hash of the bin index, Box-Muller) draws the complex Gaussian spectrum
  ``Z [M, N/2 + 1]`` of ``M`` white noises of ``N = fast_len(T)`` points; per bin
  ``Y = B(f) Z`` with ``B Bᵀ = g_d Γ(f) + g_s I`` (:func:`jaxssl.scene.noise.noise_mixing`:
  diffuse field at ``snr_db`` and sensor noise at ``sensor_noise_db`` in one product);
  one inverse FFT per mic. The mics' cross-spectra are exactly ``g_d Γ(f) + g_s I`` at
  every bin (a circular, stationary field; no STFT smearing), in expectation — the
  diffuse part is not rescaled to its realised power. A different random stream from
  ``'numpy'`` (other numbers, same distribution); it depends only on the sample key, so
  any batching, range or worker gives bit-identical recordings.

References: E. A. P. Habets, S. Gannot, "Generating sensor signals in isotropic noise
fields", JASA 122(6), 2007; G. E. P. Box, M. E. Muller, "A note on the generation of
random normal deviates", Ann. Math. Statist. 29(2), 1958; C. Wellons, "Prospecting for
hash functions" (2018, the ``lowbias32`` integer hash).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from jaxssl.signal.bluestein import fast_len

__all__ = ["Mixed", "mix_batch", "mix_chunk", "diffuse_noise_jax", "counter_normal",
           "counter_noise", "noise_keys",
           "host_draws", "vad_starts", "MIX_CHUNK", "MIX_CHUNK_MIN", "DRAWS"]

#: Noise generators of :func:`mix_batch` (see the module docstring).
DRAWS = ("numpy", "counter")

#: Samples per jitted mixing call (one compile per chunk size; a shorter last chunk is
#: padded to a multiple of :data:`MIX_CHUNK_MIN`, so at most 4 sizes).
MIX_CHUNK = 16
MIX_CHUNK_MIN = 4


class Mixed(NamedTuple):
    """The VAD cuts of one layout's samples (:func:`mix_batch`).

    Attributes:
      cuts: float32 ``[n_kept, M, round(segment_s fs)]`` (after the input gain).
      kept: indices (into the layout's samples) of the kept samples, ascending.
      dropped: ``[[index, reason], ...]`` samples where the VAD found no speech.
      clips: speech clip name of each kept sample.
    """

    cuts: np.ndarray
    kept: list
    dropped: list
    clips: list


def _periodic_hann(n):
    return 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)


def diffuse_noise_jax(white, mixing, n_samples: int):
    """:func:`jaxssl.scene.noise.diffuse_noise` of given white noise (jittable, float32).

    Args:
      white: ``[..., M, n_samples + nfft]`` the white draws (``rng.standard_normal``);
        leading axes are samples.
      mixing: ``[nfft//2 + 1, M, M]`` :func:`jaxssl.scene.noise.diffuse_mixing`.
      n_samples: output length (static).

    Returns:
      ``[..., M, n_samples]`` unit power per mic and sample: scipy ``stft`` (Hann, 50 %
      overlap, ``boundary='even'``, padded) → per-bin mixing → ``istft``
      (``boundary=True``) → samples ``nfft//2 .. nfft//2 + n_samples``, as the NumPy
      reference does.
    """
    import jax
    import jax.numpy as jnp

    lead = white.shape[:-2]
    m = white.shape[-2]
    white = white.reshape((-1,) + white.shape[-2:])  # [C, M, L]
    c = white.shape[0]
    nfft = 2 * (mixing.shape[0] - 1)
    hop = nfft // 2
    dt = white.dtype
    win = jnp.asarray(_periodic_hann(nfft), dt)
    x = jnp.pad(white, ((0, 0), (0, 0), (hop, hop)), mode="reflect")  # scipy's even_ext
    n_ext = x.shape[-1]
    nadd = (-(n_ext - nfft) % hop) % nfft
    x = jnp.pad(x, ((0, 0), (0, 0), (0, nadd)))
    n_seg = (x.shape[-1] - nfft) // hop + 1
    halves = x.reshape(c, m, -1, hop)  # [C, M, n_seg + 1, hop]
    frames = jnp.concatenate([halves[:, :, :-1], halves[:, :, 1:]], axis=-1) * win
    z = jnp.fft.rfft(frames, axis=-1)  # [C, M, T, F] (scipy's 1/sum(win) cancels below)
    # per bin y_m = sum_n A[f, m, n] z_n, unrolled over n: one fused loop in the [C, M, T, F]
    # layout (a batched [M, M] product per bin needs transposes that cost more on the CPU)
    a = jnp.transpose(jnp.asarray(mixing, dt), (1, 2, 0))[None, :, :, None, :]  # [1,M,N,1,F]
    zr, zi = z.real, z.imag
    z = jax.lax.complex(sum(a[:, :, n] * zr[:, n : n + 1] for n in range(m)),
                        sum(a[:, :, n] * zi[:, n : n + 1] for n in range(m)))
    y = jnp.fft.irfft(z, n=nfft, axis=-1) * win  # [C, M, T, nfft]
    # overlap-add of 50 %-overlapping frames: first halves + previous frames' second halves
    first, second = y[..., :hop], y[..., hop:]
    zero = jnp.zeros_like(first[:, :, :1])
    ola = jnp.concatenate([first, zero], 2) + jnp.concatenate([zero, second], 2)
    ola = ola.reshape(c, m, -1)  # [C, M, (T + 1) hop]
    w2 = win**2
    norm = jnp.zeros(((n_seg + 1) * hop,), dt)
    norm = norm.reshape(n_seg + 1, hop).at[:-1].add(w2[:hop]).at[1:].add(w2[hop:]).reshape(-1)
    out = ola / jnp.where(norm > 1e-10, norm, 1.0)
    out = out[..., 2 * hop : 2 * hop + n_samples]  # istft's boundary cut, then the reference's
    p = jnp.mean(out**2, axis=(-2, -1), keepdims=True)
    out = jnp.where(p > 0, out / jnp.sqrt(jnp.where(p > 0, p, 1.0)), out)
    return out.reshape(lead + (m, n_samples))


def _hash32(x):
    """``lowbias32`` (Wellons 2018): a bijective, well-mixing hash of uint32 ``x``."""
    import jax.numpy as jnp

    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)


def _sincos_2pi(u):
    """``(cos 2πu, sin 2πu)`` of ``u`` in [0, 1): quadrant + Taylor on [-π/4, π/4]
    (abs. error < 1e-7; XLA's CPU sin/cos cost ~4x more)."""
    import jax.numpy as jnp

    q = jnp.floor(4 * u + 0.5)  # nearest quarter turn, 0..4
    t = (2 * jnp.pi) * (u - q / 4)  # [-π/4, π/4]
    t2 = t * t
    c = 1 + t2 * (-1 / 2 + t2 * (1 / 24 + t2 * (-1 / 720 + t2 / 40320)))
    s = t * (1 + t2 * (-1 / 6 + t2 * (1 / 120 + t2 * (-1 / 5040 + t2 / 362880))))
    k = q.astype(jnp.int32) % 4
    cos = jnp.where(k == 0, c, jnp.where(k == 1, -s, jnp.where(k == 2, -c, s)))
    sin = jnp.where(k == 0, s, jnp.where(k == 1, c, jnp.where(k == 2, -s, -c)))
    return cos, sin


def counter_normal(key, shape, dtype=None):
    """Standard complex normals ``x + jy`` (``x, y ~ N(0, 1)`` independent) from a key.

    Counter-based: element ``i`` is a pure function of ``(key, i)`` — two keyed
    ``lowbias32`` hashes of ``i`` give two 24-bit uniforms, Box-Muller turns them into
    ``r e^{jθ}``. Jittable and vmappable; the same key gives the same numbers in any
    batch.

    Args:
      key: uint32 ``[2]`` (e.g. a sample key folded with a consumer tag).
      shape: static output shape.
      dtype: real float dtype (default float32).

    Returns:
      ``(x, y)`` two real arrays of ``shape``.

    References: Box & Muller (1958); Wellons, "Prospecting for hash functions" (2018).
    """
    import jax
    import jax.numpy as jnp

    dtype = jnp.float32 if dtype is None else dtype
    key = jnp.asarray(key, jnp.uint32)
    i = jnp.arange(int(np.prod(shape)), dtype=jnp.uint32)
    a = _hash32(_hash32(i ^ key[0]) + key[1])
    b = _hash32(_hash32(i + key[1]) ^ (key[0] + jnp.uint32(0x9E3779B9)))
    u1 = ((a >> 8).astype(dtype) + 1) * 2.0**-24  # (0, 1]: log is finite
    u2 = (b >> 8).astype(dtype) * 2.0**-24  # [0, 1)
    # materialised once: fused into both outputs, the hashes would run twice
    u1, u2 = jax.lax.optimization_barrier((u1, u2))
    r = jnp.sqrt(-2 * jnp.log(u1))
    cos, sin = _sincos_2pi(u2)
    return (r * cos).reshape(shape), (r * sin).reshape(shape)


#: Consumer tag of the counter noise (folded into the sample key; the NumPy path's
#: ``TAG_NOISE`` names another stream).
_TAG_COUNTER = 0x6E6F6973


def counter_noise(key, mixing, n_out: int):
    """Diffuse + sensor noise of one sample in one pass: ``irfft(B(f) Z(f))``.

    ``Z`` are the complex normal spectra (:func:`counter_normal`) of ``M`` white unit
    noises of ``N = 2 (F - 1)`` points (DC and Nyquist real), so ``irfft(Z)`` is white
    ``N(0, 1)`` and the output's per-bin cross-spectrum is ``N B(f) B(f)ᵀ``: per mic
    power ``g_d + g_s``, diffuse coherence ``Γ(f)`` (a circular, stationary field).

    Args:
      key: uint32 ``[2]``.
      mixing: ``[F, M, M]`` :func:`jaxssl.scene.noise.noise_mixing` at ``N`` points.
      n_out: samples kept (static, ``<= N``).

    Returns:
      ``[M, n_out]`` in ``mixing``'s dtype.
    """
    import jax
    import jax.numpy as jnp

    n_f, m = mixing.shape[0], mixing.shape[1]
    n = 2 * (n_f - 1)
    zr, zi = counter_normal(key, (m, n_f), mixing.dtype)
    edge = (jnp.arange(n_f) == 0) | (jnp.arange(n_f) == n_f - 1)
    zr = jnp.where(edge, zr * np.sqrt(2.0), zr)
    zi = jnp.where(edge, 0.0, zi)
    # materialise the draws: fused into the mixing sum they are recomputed M times
    zr, zi = jax.lax.optimization_barrier((zr, zi))
    y = _mix_sum(jnp.transpose(mixing, (1, 2, 0)), zr, zi)  # [M, F]
    return jnp.fft.irfft(y, n=n, axis=-1)[:, :n_out] * np.sqrt(n / 2)


def noise_keys(keys):
    """The counter noise's keys ``[..., 2]`` of sample keys ``[..., 2]`` (uint32; a tag
    hashed in, so the noise stream differs from any other use of the sample key)."""
    import jax.numpy as jnp

    keys = jnp.asarray(keys, jnp.uint32)
    return jnp.stack([_hash32(keys[..., 0] ^ jnp.uint32(_TAG_COUNTER)),
                      _hash32(keys[..., 1] + jnp.uint32(_TAG_COUNTER))], axis=-1)


def _reverb(src, rir, n_fft, n_out):
    """``src ⊛ rir`` at every mic, ``[M, n_out]``, by one FFT of ``n_fft`` points."""
    import jax.numpy as jnp

    s = jnp.fft.rfft(src, n=n_fft)
    h = jnp.fft.rfft(rir, n=n_fft, axis=-1)
    return jnp.fft.irfft(s[None] * h, n=n_fft, axis=-1)[:, :n_out]


def _mix_sum(a, zr, zi):
    """``y_m = Σ_n a[m, n, f] z_n`` per bin (unrolled over ``n``: one fused loop on the CPU,
    cheaper than a batched ``[M, M]`` product per bin)."""
    import jax

    m = zr.shape[-2]
    return jax.lax.complex(sum(a[:, n] * zr[..., n : n + 1, :] for n in range(m)),
                           sum(a[:, n] * zi[..., n : n + 1, :] for n in range(m)))


@functools.lru_cache(maxsize=16)
def _mix_fn(n_ex: int, n_taps: int, lead: int, seg_n: int, diffuse: bool, sensor: bool,
            agc_peak: float, draws: str, n_noise: int):
    import jax
    import jax.numpy as jnp

    n_conv = n_ex + n_taps - 1
    n_rev = lead + n_conv
    n_fft = fast_len(n_conv)

    def gain_of(rec):
        peak = jnp.max(jnp.abs(rec), axis=(-2, -1))
        return jnp.where(peak > 0, agc_peak / jnp.where(peak > 0, peak, 1.0), 1.0)

    def numpy_one(ex, rir, white, sens, snr_gain, sensor_gain, mixing):
        rev = _reverb(ex, rir, n_fft, n_conv)
        p = jnp.mean(rev[:, :seg_n] ** 2)  # the excerpt starts at `lead`
        rec = jnp.pad(rev, ((0, 0), (lead, 0)))
        if diffuse:
            rec = rec + diffuse_noise_jax(white, mixing, n_rev) * jnp.sqrt(p * snr_gain)
        if sensor:
            rec = rec + sens * jnp.sqrt(p * sensor_gain)
        gain = gain_of(rec)
        return rec * gain, p, gain

    def counter_one(key, ex, rir, bmix):
        rev = _reverb(ex, rir, n_fft, n_conv)
        p = jnp.mean(rev[:, :seg_n] ** 2)
        rec = jnp.pad(rev, ((0, 0), (lead, 0)))
        if diffuse or sensor:
            rec = rec + counter_noise(key, bmix, n_rev) * jnp.sqrt(p)
        gain = gain_of(rec)
        return rec * gain, p, gain

    if draws == "numpy":
        return jax.jit(jax.vmap(numpy_one, in_axes=(0, 0, 0, 0, None, None, None)))

    def counter_chunk(keys, ex, rir, bmix):
        keys = noise_keys(keys)
        return jax.vmap(counter_one, in_axes=(0, 0, 0, None))(keys, ex, rir, bmix)

    return jax.jit(counter_chunk)


@functools.lru_cache(maxsize=16)
def _cut_fn(seg_n: int):
    import jax
    import jax.numpy as jnp

    def one(rec, start):
        padded = jnp.pad(rec, ((0, 0), (0, seg_n)))
        return jax.lax.dynamic_slice_in_dim(padded, start, seg_n, axis=-1)

    return jax.jit(jax.vmap(one))


def _levels(scene):
    """``(diffuse power gain, sensor power gain)`` relative to the speech power."""
    nspec = scene.noise
    kind = getattr(nspec, "kind", "diffuse")
    if kind not in ("diffuse", "none"):
        raise ValueError(f"noise.kind: expected 'diffuse' or 'none', got {kind!r}")
    sensor_db = getattr(nspec, "sensor_noise_db", None)
    g_d = 10 ** (-float(getattr(nspec, "snr_db", 0.0)) / 10) if kind == "diffuse" else 0.0
    return g_d, (10 ** (float(sensor_db) / 10) if sensor_db is not None else 0.0)


def _noise_len(n_rev):
    """FFT length of the counter noise of a recording of ``n_rev`` samples."""
    return fast_len(n_rev)


def mix_chunk(sources, rirs, scene, mixing, *, lead, draws="numpy", keys=None, whites=None,
              sensors=None):
    """Recordings of one chunk of samples with the same signal lengths (one jitted call).

    Args:
      sources: ``[N, T_s]`` source signals (``draw_speech``: ``lead`` zeros, then the
        excerpt; the zeros are checked, not convolved).
      rirs: ``[N, M, taps]``.
      scene: the scene (``fs``, ``speech``, ``noise``).
      mixing: ``draws='numpy'``: :func:`jaxssl.scene.noise.diffuse_mixing` of the array;
        ``'counter'``: :func:`jaxssl.scene.noise.noise_mixing` at ``fast_len(T_s + taps -
        1)`` points with the scene's levels.
      lead: leading zeros of every source (``round(LEAD_S fs)``).
      draws: ``'numpy'`` or ``'counter'`` (module docstring).
      keys: ``'counter'``: uint32 ``[N, 2]`` sample keys.
      whites, sensors: ``'numpy'``: :func:`host_draws` (``[N, M, T_s + taps - 1 + nfft]``,
        ``[N, M, T_s + taps - 1]``; ignored where the scene has no such noise).

    Returns:
      ``(rec [N, M, T_s + taps - 1] (device array, after the input gain),
      speech_power [N], agc_gain [N])``.
    """
    import jax.numpy as jnp

    from jaxssl.data.bank import AGC_PEAK

    if draws not in DRAWS:
        raise ValueError(f"draws: expected one of {DRAWS}, got {draws!r}")
    sources = np.asarray(sources)
    lead = int(lead)
    if lead < 0 or lead >= sources.shape[-1] or np.any(sources[:, :lead]):
        raise ValueError(f"sources: expected {lead} leading zeros (the LEAD_S silence) in "
                         f"every row of shape {sources.shape}")
    fs = int(scene.fs)
    g_d, g_s = _levels(scene)
    seg_n = int(round(float(scene.speech.segment_s) * fs))
    n_ex, taps = sources.shape[-1] - lead, int(rirs.shape[-1])
    n_rev = sources.shape[-1] + taps - 1
    fn = _mix_fn(n_ex, taps, lead, seg_n, g_d > 0, g_s > 0, float(AGC_PEAK), draws,
                 _noise_len(n_rev) if draws == "counter" else 0)
    f32 = jnp.float32
    ex = jnp.asarray(sources[:, lead:], f32)
    if draws == "counter":
        if keys is None:
            raise ValueError("keys: draws='counter' needs the [N, 2] sample keys")
        return fn(jnp.asarray(keys, jnp.uint32), ex, jnp.asarray(rirs, f32),
                  jnp.asarray(mixing, f32))
    if whites is None or sensors is None:
        raise ValueError("whites, sensors: draws='numpy' needs host_draws(...)")
    return fn(ex, jnp.asarray(rirs, f32), jnp.asarray(whites, f32), jnp.asarray(sensors, f32),
              f32(g_d), f32(g_s), jnp.asarray(mixing, f32))


def vad_starts(ch0, scene):
    """WebRTC VAD onset of each recording's mic 0 (as :func:`jaxssl.data.bank.mix_sample`).

    Args:
      ch0: ``[N, T]`` mic-0 recordings (after the input gain).
      scene: the scene (``fs``, ``speech``).

    Returns:
      ``[(start sample, None) or (None, reason), ...]`` per recording.
    """
    from jaxssl.signal.vad import NoSpeechError, vad_segment

    spec = scene.speech
    fs = int(scene.fs)
    out = []
    for x in np.asarray(ch0, np.float64):
        try:
            _, start = vad_segment(x, fs, float(spec.segment_s), channel=0,
                                   aggressiveness=int(getattr(spec, "vad_aggressiveness", 3)),
                                   frame_ms=int(getattr(spec, "vad_frame_ms", 20)))
            out.append((start, None))
        except NoSpeechError as e:
            out.append((None, str(e)))
    return out


def host_draws(keys, scene, n_mics, n_rev, *, out=None):
    """Per-sample white-noise draws of :func:`jaxssl.data.bank.mix_sample`.

    Args:
      keys: ``[N, 2]`` sample keys; n_rev: recording length ``T_s + taps - 1``.
      out: optional ``(whites, sensors)`` buffers to fill (float32, at least ``N`` rows).

    Returns:
      ``(whites [N, M, n_rev + nfft], sensors [N, M, n_rev])`` float32 (zeros where the
      scene has no diffuse / sensor noise), the NumPy draws of ``sample_rng(key,
      TAG_NOISE)`` in the per-sample path's order.
    """
    from jaxssl.acoustics.rirs import TAG_NOISE, sample_rng
    from jaxssl.scene import noise as noise_mod

    nspec = scene.noise
    diffuse = getattr(nspec, "kind", "diffuse") == "diffuse"
    sensor = getattr(nspec, "sensor_noise_db", None) is not None
    nfft = int(noise_mod.NOISE_DEFAULTS["nfft"])
    n = len(keys)
    if out is None:
        out = _alloc(n, n_mics, n_rev)
    whites, sensors = out
    for j, k in enumerate(keys):
        rng = sample_rng(k, TAG_NOISE)
        if diffuse:
            whites[j] = rng.standard_normal((n_mics, n_rev + nfft))
        if sensor:
            sensors[j] = rng.standard_normal((n_mics, n_rev))
    return whites[:n], sensors[:n]


def _pad_rows(x, n):
    """``x`` with its last row repeated up to ``n`` rows."""
    return x if len(x) == n else np.concatenate([x, np.repeat(x[-1:], n - len(x), 0)])


def _alloc(n, m, n_rev):
    from jaxssl.scene import noise as noise_mod

    nfft = int(noise_mod.NOISE_DEFAULTS["nfft"])
    return (np.zeros((n, m, n_rev + nfft), np.float32), np.zeros((n, m, n_rev), np.float32))


def _mix_layouts(layouts, mixing, chunk, draws):
    """:func:`mix_batch` of layouts with one scene recipe (fs, speech, noise, mic array,
    RIR length), ``layouts = [(scene, keys [n_l, 2], rirs [n_l, M, taps])]``: one
    :class:`Mixed` per layout; chunks of ``chunk`` samples run across the layouts."""
    import jax.numpy as jnp

    from jaxssl.acoustics.rirs import TAG_SPEECH, sample_rng
    from jaxssl.scene.sources import draw_speech

    scene = layouts[0][0]
    fs = int(scene.fs)
    seg_n = int(round(float(scene.speech.segment_s) * fs))
    # flat sample list: (layout, index in layout)
    owner = [(li, i) for li, (_, k, _) in enumerate(layouts) for i in range(len(k))]
    keys = np.concatenate([np.asarray(k) for _, k, _ in layouts])
    rirs = [h for _, _, h in layouts]
    m, taps = rirs[0].shape[1:]
    speech = [draw_speech(sample_rng(k, TAG_SPEECH), sc.speech, fs, scene_path=sc.path)
              for (sc, _, _), k in zip([layouts[li] for li, _ in owner], keys, strict=True)]
    lengths = np.array([len(x) for x, _ in speech])
    leads = np.array([info["onset"] for _, info in speech])
    # samples with one source length and lead share a fixed shape; chunks of `chunk`
    batches = [idx[s : s + chunk] for ln in sorted(set(zip(lengths, leads, strict=True)))
               for idx in [np.flatnonzero((lengths == ln[0]) & (leads == ln[1]))]
               for s in range(0, len(idx), chunk)]
    cuts, starts, cut_fn = {}, {}, _cut_fn(seg_n)
    bufs = {}

    def size(idx):  # a short last chunk is padded to a multiple of MIX_CHUNK_MIN only
        return min(chunk, -(-len(idx) // MIX_CHUNK_MIN) * MIX_CHUNK_MIN)

    def inputs(idx):
        n = size(idx)
        src = _pad_rows(np.stack([speech[i][0] for i in idx]), n)
        h = _pad_rows(np.stack([rirs[owner[i][0]][owner[i][1]] for i in idx]), n)
        kw = {"lead": int(leads[idx[0]]), "draws": draws}
        if draws == "counter":
            return src, h, kw | {"keys": _pad_rows(keys[idx], n)}
        n_rev = int(lengths[idx[0]]) + taps - 1
        if n_rev not in bufs:  # two sets of buffers: one filled while the other is in use
            bufs[n_rev] = [_alloc(chunk, m, n_rev) for _ in range(2)]
        buf = bufs[n_rev].pop(0)
        bufs[n_rev].append(buf)
        w, s_ = host_draws(keys[idx], scene, m, n_rev, out=buf)
        return src, h, kw | {"whites": _pad_rows(w, n), "sensors": _pad_rows(s_, n)}

    nxt = inputs(batches[0]) if batches else None
    for b, idx in enumerate(batches):
        src, h, kw = nxt
        rec, _, _ = mix_chunk(src, h, scene, mixing(src.shape[-1] + taps - 1), **kw)
        if b + 1 < len(batches):  # host draws of the next chunk while the device mixes
            nxt = inputs(batches[b + 1])
        res = vad_starts(np.asarray(rec[: len(idx), 0]), scene)
        st = np.array([0 if r[0] is None else r[0] for r in res] + [0] * (size(idx) - len(idx)))
        cut = np.asarray(cut_fn(rec, jnp.asarray(st, jnp.int32)))
        for j, i in enumerate(idx):
            starts[int(i)] = res[j]
            cuts[int(i)] = cut[j]
    out, base = [], 0
    for _, k, _ in layouts:
        ids = range(base, base + len(k))
        kept = [i - base for i in ids if starts[i][0] is not None]
        dropped = [[i - base, starts[i][1]] for i in ids if starts[i][0] is None]
        c = (np.stack([cuts[base + i] for i in kept]) if kept
             else np.zeros((0, m, seg_n), np.float32))
        out.append(Mixed(c, kept, dropped, [speech[base + i][1]["clip"] for i in kept]))
        base += len(k)
    return out


def _signature(scene, mic_xyz, rirs):
    """Layouts with equal signatures are mixed in shared chunks (same recipe and shapes)."""
    return (int(scene.fs), repr(scene.speech), repr(scene.noise), str(scene.path),
            np.asarray(mic_xyz).tobytes(), rirs.shape[1:])


def mix_batch(scenes, keys, mic_xyz, rirs, *, mixings=None, chunk=MIX_CHUNK,
              draws="numpy"):
    """The VAD cuts of every sample of a batch of layouts (:func:`jaxssl.data.bank.mix_sample`
    per sample, batched).

    Layouts with the same recipe (fs, speech and noise specs, mic array, RIR length) are
    mixed together in jitted chunks of ``chunk`` samples that run across the layouts;
    a sample's recording does not depend on which other samples share its chunk.

    Args:
      scenes: ``L`` scenes (``fs``, ``speech``, ``noise``, ``path``).
      keys: per layout uint32 ``[n_l, 2]`` sample keys (the RIR plan's ``keys``).
      mic_xyz: per layout ``[M, 3]`` mic positions (m).
      rirs: per layout float ``[n_l, M, taps]`` RIRs at ``scene.fs``.
      mixings: optional dict kept between calls (filled here) of the noise mixing
        matrices per (array, fs, levels, length), as float32 device arrays: the
        eigendecompositions and the transfer are done once per array, not per chunk.
      chunk: samples per jitted call.
      draws: noise generator, ``'numpy'`` (the per-sample path's numbers) or
        ``'counter'`` (one pass on the device; another random stream), see the module
        docstring.

    Returns:
      list of ``L`` :class:`Mixed` (cuts float32 ``[n_kept, M, round(segment_s fs)]``).
    """
    import jax.numpy as jnp

    from jaxssl.scene import noise as noise_mod

    if draws not in DRAWS:
        raise ValueError(f"draws: expected one of {DRAWS}, got {draws!r}")
    scenes, keys, mic_xyz, rirs = list(scenes), list(keys), list(mic_xyz), list(rirs)
    if not len(scenes) == len(keys) == len(mic_xyz) == len(rirs):
        raise ValueError(f"mix_batch: scenes, keys, mic_xyz and rirs must have one entry per "
                         f"layout, got {len(scenes)}, {len(keys)}, {len(mic_xyz)}, {len(rirs)}")
    for j, (k, h) in enumerate(zip(keys, rirs, strict=True)):
        if np.ndim(h) != 3 or len(h) != len(k):
            raise ValueError(f"rirs[{j}]: expected [n_samples={len(k)}, M, taps], got shape "
                             f"{np.shape(h)}")
    mixings = {} if mixings is None else mixings
    groups = {}
    for j, (scene, mic, h) in enumerate(zip(scenes, mic_xyz, rirs, strict=True)):
        groups.setdefault(_signature(scene, mic, h), []).append(j)
    out = [None] * len(scenes)
    for js in groups.values():
        scene, mic = scenes[js[0]], np.asarray(mic_xyz[js[0]], np.float64)
        fs, levels = int(scene.fs), _levels(scene)

        def mixing(n_rev, mic=mic, fs=fs, levels=levels):
            """The chunk's mixing matrices, float32 on the device, made once per recipe."""
            if draws == "numpy":
                mk = ("numpy", mic.tobytes(), fs)
                if mk not in mixings:
                    mixings[mk] = jnp.asarray(noise_mod.diffuse_mixing(
                        mic, fs, int(noise_mod.NOISE_DEFAULTS["nfft"])), jnp.float32)
                return mixings[mk]
            n = _noise_len(n_rev)
            mk = ("counter", mic.tobytes(), fs, levels, n)
            if mk not in mixings:
                mixings[mk] = jnp.asarray(noise_mod.noise_mixing(mic, fs, n, *levels),
                                          jnp.float32)
            return mixings[mk]

        res = _mix_layouts([(scenes[j], keys[j], rirs[j]) for j in js], mixing, chunk, draws)
        for j, r in zip(js, res, strict=True):
            out[j] = r
    return out
