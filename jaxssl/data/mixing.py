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
``speech.segment_s`` from there at every mic.

References: E. A. P. Habets, S. Gannot, "Generating sensor signals in isotropic noise
fields", JASA 122(6), 2007.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

__all__ = ["Mixed", "mix_batch", "mix_chunk", "diffuse_noise_jax", "host_draws",
           "vad_starts", "MIX_CHUNK", "MIX_CHUNK_MIN"]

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


def _fast_len(n: int) -> int:
    """Smallest ``2^a 3^b 5^c >= n`` (an FFT size without large prime factors)."""
    best = 2 ** math.ceil(math.log2(n))
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            q = p35 * 2 ** max(0, math.ceil(math.log2(n / p35)))
            best = min(best, q)
            p35 *= 3
        p5 *= 5
    return best


@functools.lru_cache(maxsize=16)
def _mix_fn(n_src: int, n_taps: int, seg_n: int, onset: int, diffuse: bool, sensor: bool,
            agc_peak: float):
    import jax
    import jax.numpy as jnp

    n_rev = n_src + n_taps - 1
    n_fft = _fast_len(n_rev)

    def rev_one(src, rir):
        s = jnp.fft.rfft(src, n=n_fft)
        h = jnp.fft.rfft(rir, n=n_fft, axis=-1)
        rev = jnp.fft.irfft(s[None] * h, n=n_fft, axis=-1)[:, :n_rev]
        return rev, jnp.mean(rev[:, onset : onset + seg_n] ** 2)

    def chunk(src, rir, white, sens, snr_gain, sensor_gain, mixing):
        rec, p_speech = jax.vmap(rev_one)(src, rir)  # [C, M, T], [C]
        p = p_speech[:, None, None]
        if diffuse:
            rec = rec + diffuse_noise_jax(white, mixing, n_rev) * jnp.sqrt(p * snr_gain)
        if sensor:
            rec = rec + sens * jnp.sqrt(p * sensor_gain)
        peak = jnp.max(jnp.abs(rec), axis=(-2, -1))
        gain = jnp.where(peak > 0, agc_peak / jnp.where(peak > 0, peak, 1.0), 1.0)
        return rec * gain[:, None, None], p_speech, gain

    return jax.jit(chunk)


@functools.lru_cache(maxsize=16)
def _cut_fn(seg_n: int):
    import jax
    import jax.numpy as jnp

    def one(rec, start):
        padded = jnp.pad(rec, ((0, 0), (0, seg_n)))
        return jax.lax.dynamic_slice_in_dim(padded, start, seg_n, axis=-1)

    return jax.jit(jax.vmap(one))


def mix_chunk(sources, rirs, whites, sensors, mixing, scene):
    """Recordings of one chunk of samples with the same signal lengths (one jitted call).

    Args:
      sources: ``[N, T_s]`` source signals (``draw_speech``; excerpt at ``LEAD_S``).
      rirs: ``[N, M, taps]``.
      whites: ``[N, M, T_s + taps - 1 + nfft]`` diffuse-noise white draws (ignored when
        ``noise.kind = 'none'``); sensors: ``[N, M, T_s + taps - 1]`` sensor-noise draws
        (ignored without ``noise.sensor_noise_db``), see :func:`host_draws`.
      mixing: :func:`jaxssl.scene.noise.diffuse_mixing` of the array.
      scene: the scene (``fs``, ``speech``, ``noise``).

    Returns:
      ``(rec [N, M, T_s + taps - 1] (device array, after the input gain),
      speech_power [N], agc_gain [N])``.
    """
    import jax.numpy as jnp

    from jaxssl.data.bank import AGC_PEAK
    from jaxssl.scene.sources import LEAD_S

    fs = int(scene.fs)
    nspec = scene.noise
    kind = getattr(nspec, "kind", "diffuse")
    if kind not in ("diffuse", "none"):
        raise ValueError(f"noise.kind: expected 'diffuse' or 'none', got {kind!r}")
    sensor_db = getattr(nspec, "sensor_noise_db", None)
    seg_n = int(round(float(scene.speech.segment_s) * fs))
    fn = _mix_fn(int(sources.shape[-1]), int(rirs.shape[-1]), seg_n, int(round(LEAD_S * fs)),
                 kind == "diffuse", sensor_db is not None, float(AGC_PEAK))
    snr_gain = 10 ** (-float(getattr(nspec, "snr_db", 0.0)) / 10) if kind == "diffuse" else 0.0
    sensor_gain = 10 ** (float(sensor_db) / 10) if sensor_db is not None else 0.0
    f32 = jnp.float32
    rec, p, g = fn(jnp.asarray(sources, f32), jnp.asarray(rirs, f32), jnp.asarray(whites, f32),
                   jnp.asarray(sensors, f32), f32(snr_gain), f32(sensor_gain),
                   jnp.asarray(mixing, f32))
    return rec, p, g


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


def _mix_layouts(layouts, mixing, chunk):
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
    # samples with one source length share a fixed shape; chunks of `chunk` samples
    batches = [idx[s : s + chunk] for ln in np.unique(lengths)
               for idx in [np.flatnonzero(lengths == ln)] for s in range(0, len(idx), chunk)]
    cuts, starts, cut_fn = {}, {}, _cut_fn(seg_n)
    bufs = {}

    def size(idx):  # a short last chunk is padded to a multiple of MIX_CHUNK_MIN only
        return min(chunk, -(-len(idx) // MIX_CHUNK_MIN) * MIX_CHUNK_MIN)

    def draws(idx):
        n_rev = int(lengths[idx[0]]) + taps - 1
        if n_rev not in bufs:  # two sets of buffers: one filled while the other is in use
            bufs[n_rev] = [_alloc(chunk, m, n_rev) for _ in range(2)]
        buf = bufs[n_rev].pop(0)
        bufs[n_rev].append(buf)
        w, s_ = host_draws(keys[idx], scene, m, n_rev, out=buf)
        src = np.stack([speech[i][0] for i in idx])
        h = np.stack([rirs[owner[i][0]][owner[i][1]] for i in idx])
        n = size(idx)
        return _pad_rows(src, n), _pad_rows(h, n), _pad_rows(w, n), _pad_rows(s_, n)

    nxt = draws(batches[0]) if batches else None
    for b, idx in enumerate(batches):
        src, h, w, s_ = nxt
        rec, _, _ = mix_chunk(src, h, w, s_, mixing, scene)
        if b + 1 < len(batches):  # host draws of the next chunk while the device mixes
            nxt = draws(batches[b + 1])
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


def mix_batch(scenes, keys, mic_xyz, rirs, *, mixings=None, chunk=MIX_CHUNK):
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
      mixings: optional dict ``{(mic bytes, fs): diffuse_mixing}`` kept between calls
        (filled here), so the eigendecompositions are done once per array.
      chunk: samples per jitted call.

    Returns:
      list of ``L`` :class:`Mixed` (cuts float32 ``[n_kept, M, round(segment_s fs)]``).
    """
    from jaxssl.scene import noise as noise_mod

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
        scene, mic = scenes[js[0]], mic_xyz[js[0]]
        mk = (np.asarray(mic).tobytes(), int(scene.fs))
        if mk not in mixings:
            mixings[mk] = noise_mod.diffuse_mixing(mic, int(scene.fs),
                                                   int(noise_mod.NOISE_DEFAULTS["nfft"]))
        res = _mix_layouts([(scenes[j], keys[j], rirs[j]) for j in js], mixings[mk], chunk)
        for j, r in zip(js, res, strict=True):
            out[j] = r
    return out
