"""Batched SampleBanks for many layouts: RIRs, mixing and features in JAX, one compile.

:func:`jaxssl.data.build_banks` uses this path when the acoustic backend is ``'jax'``.
It computes the same bank as :func:`jaxssl.data.build_bank` (same cache key, same
per-sample recipe, see :mod:`jaxssl.data.bank`), but

* RIRs of several layouts in one ``vmap`` of
  :func:`jaxssl.acoustics.jax_backend.render_layout` (layouts grouped by wall and
  source count, so shapes are fixed and each group compiles once; the sources of a
  layout are padded by repeating its last one); the per-position RIR cache of
  :func:`render_rirs` is not written (16 mics x 0.4 s RIRs are ~0.4 MB per position:
  ~20 GB for 1,000 homes); only the bank is cached;
* mixing (speech ⊛ RIR by FFT, Habets diffuse noise in the STFT domain, sensor noise,
  input gain) jitted and vmapped over samples and mics in float32; the random draws
  (speech excerpt, level, white noises) are the per-sample path's NumPy draws from the
  sample key, so both paths mix the same signals;
* WebRTC VAD stays per sample on the host, on mic 0 only (as in the per-sample path;
  ~0.5 ms per sample, see ``evals/bench_bank.py``);
* mixing and feature chunks run across the layouts of a batch (no padding per layout);
* features by the faster kernels of :mod:`jaxssl.data.features` (equal to the
  reference kernels of :func:`build_bank` to float32 round-off).

The two paths agree to float32 round-off (RIRs from a differently batched kernel,
float32 instead of float64 mixing); in rare cases that moves a WebRTC VAD frame
decision and so the cut of one sample. Whichever path builds a layout first writes its
cache entry (atomically); the other path then loads it.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

__all__ = ["render_layouts", "mix_batch", "diffuse_noise_jax", "vad_starts", "host_draws",
           "build_batched", "MIX_CHUNK"]

#: Candidate slots per (wall count, acoustic settings), kept for the life of the process.
_CAPS: dict = {}

#: Samples per jitted mixing call (one compile per chunk size; a shorter last chunk is
#: padded to a multiple of :data:`MIX_CHUNK_MIN`, so at most 4 sizes).
MIX_CHUNK = 16
MIX_CHUNK_MIN = 4


# ----------------------------------------------------------------------------- RIRs

def _bucket(plan):
    return len(plan["geom"][0]), len(plan["positions"])


@functools.lru_cache(maxsize=32)
def _render_fn(cfg):
    import jax

    from jaxssl.acoustics import jax_backend as jb

    return jax.jit(jax.vmap(lambda lay, m, s, k: jb.render_layout(lay, m, s, k, cfg)))


def render_layouts(plans, *, n_sources=None, caps_state=None, rooms=None):
    """RIRs of several layouts with the same wall count, one jitted ``vmap`` call.

    Args:
      plans: :func:`jaxssl.acoustics.rirs.rir_plan` dicts (backend ``'jax'``), all
        with the same number of walls, mic array, fs and acoustic settings.
      n_sources: pad every layout's sources to this count (default: the largest).
      rooms: per layout a ``jax_rooms.Rooms`` (coupled-room tail; all padded to one shape,
        see :func:`jaxssl.acoustics.rirs.jax_rooms`) or None (one volume).
      caps_state: optional dict kept between calls of one wall count: candidate slots
        and arrival counts of earlier calls are reused (grown only on overflow), so the
        calls share one compile.

    Returns:
      list of float32 ``[S_l, M, taps]`` RIRs, equal (to float32 round-off) to
      ``jax_backend.render`` of each layout (default tail key, same length policy).

    Raises:
      ValueError: mixed wall counts / settings, or a candidate-slot overflow.
    """
    import jax
    import jax.numpy as jnp

    from jaxssl.acoustics import jax_backend as jb
    from jaxssl.acoustics.jax_backend import _DELAY, _setting, _setting_opt
    from jaxssl.acoustics.rirs import (
        acoustic_draw,
        door_coupling,
        pra_hybrid,
        tail_coherence,
    )

    plans = list(plans)
    p0 = plans[0]
    n_walls = len(p0["geom"][0])
    for i, p in enumerate(plans):
        if len(p["geom"][0]) != n_walls or p["fs"] != p0["fs"] or \
                p["mic_xyz"].shape != p0["mic_xyz"].shape:
            raise ValueError(f"plans[{i}]: wall count / fs / mic count differ from plans[0]")
    fs, settings = int(p0["fs"]), p0["settings"]
    order = int(_setting(settings, "ism_order"))
    use_tail = bool(_setting(settings, "ray_tracing"))
    air = bool(_setting(settings, "air_absorption"))
    max_taps = int(round(float(_setting(settings, "rir_max_len_s")) * fs))
    diffraction = bool(_setting_opt(settings, "jax_diffraction", False))
    import pyroomacoustics as pra

    hpf = bool(pra.constants.get("rir_hpf_enable"))
    s_max = max(len(p["positions"]) for p in plans) if n_sources is None else int(n_sources)
    lays, srcs = [], []
    rooms = [None] * len(plans) if rooms is None else list(rooms)
    for p, r in zip(plans, rooms, strict=True):
        corners, walls, floor, ceiling, height = p["geom"]
        lays.append(jb.prepare_layout(corners, height, walls, floor, ceiling, fs=fs,
                                      air_absorption=air, n_walls=n_walls, rooms=r))
        pos = np.asarray(p["positions"], np.float64)
        srcs.append(np.concatenate([pos, np.repeat(pos[-1:], s_max - len(pos), 0)]))
    arr = jb.as_arrays(jb.stack_layouts(lays))
    dtype = jnp.zeros(()).dtype
    mics = jnp.asarray(np.stack([p["mic_xyz"] for p in plans]), dtype)
    src = jnp.asarray(np.stack(srcs), dtype)
    keys = jnp.broadcast_to(jax.random.PRNGKey(acoustic_draw(settings)), (len(plans), 2))
    # render()'s slot policy: default slots, no sizing pass; on overflow the counting
    # passes size the slots and the early window / arrival count double. Slots found in
    # earlier calls of this wall count are reused (they do not change the RIRs); the early
    # window always starts from render()'s default (it does).
    state = {} if caps_state is None else caps_state
    src_caps, caps = state.get("src_caps"), state.get("caps")
    if caps is None:
        src_caps, caps = jb.default_caps(n_walls, order)
    n_arr, n_early = state.get("n_arrivals"), None
    for _attempt in range(4):
        cfg = jb.make_config(fs=fs, order=order, n_walls=n_walls,
                             n_bands=lays[0].wall_alpha.shape[1], n_taps=max_taps, caps=caps,
                             tail=use_tail, highpass=hpf, diffraction=diffraction,
                             decay=jb.tail_decay(settings), src_caps=src_caps, n_arrivals=n_arr,
                             n_early=n_early, pra_hybrid=pra_hybrid(settings),
                             door_coupling=door_coupling(settings),
                             tail_coherence=tail_coherence(settings))
        rirs, t_max, overflow = _render_fn(cfg)(arr, mics, src, keys)
        if not bool(jnp.any(overflow)):
            break
        n_arr = None if cfg.n_arrivals is None else 2 * cfg.n_arrivals
        n_early = 2 * cfg.n_early
        src_caps = tuple(max(a, b) for a, b in zip(
            src_caps, jb.suggest_src_caps(arr, src, n_walls=n_walls, order=order), strict=True))
        caps = tuple(max(a, b) for a, b in zip(cfg.caps, jb.suggest_caps(
            arr, mics, src, n_walls=n_walls, order=order, src_caps=src_caps), strict=True))
    else:
        raise ValueError(f"caps: {cfg.caps} slots overflowed")
    state.update(src_caps=src_caps, caps=cfg.caps, n_arrivals=cfg.n_arrivals)
    rirs = np.asarray(rirs, np.float32)
    t_max = np.asarray(t_max)
    out = []
    for i, p in enumerate(plans):
        s = len(p["positions"])
        n = max_taps
        if not use_tail:  # render()'s length policy: pyroomacoustics' ISM length
            n = min(max_taps, int(math.ceil(float(t_max[i, :s].max()) * fs + _DELAY + 1)) + 1)
        out.append(rirs[i, :s, :, :n])
    return out


# ----------------------------------------------------------------------------- mixing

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


def mix_batch(sources, rirs, whites, sensors, mixing, scene):
    """Recordings of a batch of samples with the same signal lengths (see :func:`mix_sample`).

    Args:
      sources: ``[N, T_s]`` source signals (``draw_speech``; excerpt at ``LEAD_S``).
      rirs: ``[N, M, taps]``.
      whites: ``[N, M, T_s + taps - 1 + nfft]`` diffuse-noise white draws (ignored when
        ``noise.kind = 'none'``); sensors: ``[N, M, T_s + taps - 1]`` sensor-noise draws
        (ignored without ``noise.sensor_noise_db``).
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
    """WebRTC VAD onset (sample) of each recording's mic 0, or None (as :func:`mix_sample`)."""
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
        out = (np.zeros((n, n_mics, n_rev + nfft), np.float32),
               np.zeros((n, n_mics, n_rev), np.float32))
    whites, sensors = out
    for j, k in enumerate(keys):
        rng = sample_rng(k, TAG_NOISE)
        if diffuse:
            whites[j] = rng.standard_normal((n_mics, n_rev + nfft))
        if sensor:
            sensors[j] = rng.standard_normal((n_mics, n_rev))
    return whites[:n], sensors[:n]


def _now():
    return np.array([time.perf_counter(), time.process_time()])


def _pad_rows(x, n):
    """``x`` with its last row repeated up to ``n`` rows."""
    return x if len(x) == n else np.concatenate([x, np.repeat(x[-1:], n - len(x), 0)])


def _mix_layouts(layouts, mixing, chunk):
    """VAD cuts of every sample of several layouts with one scene recipe (fs, speech,
    noise, mic array, RIR length): per layout ``(cuts [n_kept, M, seg_n], kept, dropped,
    clips)``, the per-sample path's :func:`jaxssl.data.bank.mix_sample` + VAD, batched in
    chunks of ``chunk`` samples that run across the layouts (no padding per layout).

    Args:
      layouts: ``[(scene, rir plan, rirs [n_l, M, taps])]``.
      mixing: :func:`jaxssl.scene.noise.diffuse_mixing` of the array.
    """
    import jax.numpy as jnp

    from jaxssl.acoustics.rirs import TAG_SPEECH, sample_rng
    from jaxssl.scene.sources import draw_speech

    scene = layouts[0][0]
    fs = int(scene.fs)
    seg_n = int(round(float(scene.speech.segment_s) * fs))
    # flat sample list: (layout, index in layout)
    owner = [(li, i) for li, (_, rp, _) in enumerate(layouts) for i in range(len(rp["keys"]))]
    keys = np.concatenate([np.asarray(rp["keys"]) for _, rp, _ in layouts])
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
        rec, _, _ = mix_batch(src, h, w, s_, mixing, scene)
        if b + 1 < len(batches):  # host draws of the next chunk while the device mixes
            nxt = draws(batches[b + 1])
        res = vad_starts(np.asarray(rec[: len(idx), 0]), scene)
        st = np.array([0 if r[0] is None else r[0] for r in res] + [0] * (size(idx) - len(idx)))
        cut = np.asarray(cut_fn(rec, jnp.asarray(st, jnp.int32)))
        for j, i in enumerate(idx):
            starts[int(i)] = res[j]
            cuts[int(i)] = cut[j]
    out, base = [], 0
    for _, rp, _ in layouts:
        ids = range(base, base + len(rp["keys"]))
        kept = [i - base for i in ids if starts[i][0] is not None]
        dropped = [[i - base, starts[i][1]] for i in ids if starts[i][0] is None]
        c = (np.stack([cuts[base + i] for i in kept]) if kept
             else np.zeros((0, m, seg_n), np.float32))
        out.append((c, kept, dropped, [speech[base + i][1]["clip"] for i in kept]))
        base += len(rp["keys"])
    return out


def _mix_layout(scene, rplan, rirs, mixing, chunk):
    """:func:`_mix_layouts` of one layout."""
    return _mix_layouts([(scene, rplan, rirs)], mixing, chunk)[0]


def _mix_signature(scene, rplan, rirs):
    """Layouts with equal signatures are mixed in shared chunks (same recipe and shapes)."""
    return (int(scene.fs), repr(scene.speech), repr(scene.noise), str(scene.path),
            np.asarray(rplan["mic_xyz"]).tobytes(), rirs.shape[1:])


def _alloc(n, m, n_rev):
    from jaxssl.scene import noise as noise_mod

    nfft = int(noise_mod.NOISE_DEFAULTS["nfft"])
    return (np.zeros((n, m, n_rev + nfft), np.float32), np.zeros((n, m, n_rev), np.float32))


def _mix_part(part, rirs, mixings):
    """:func:`_mix_layouts` of a layout batch, layouts grouped by :func:`_mix_signature`."""
    from jaxssl.scene import noise as noise_mod

    groups = {}
    for j, ((_, scene, (rplan, *_)), h) in enumerate(zip(part, rirs, strict=True)):
        groups.setdefault(_mix_signature(scene, rplan, h), []).append(j)
    out = [None] * len(part)
    for js in groups.values():
        scene, rplan = part[js[0]][1], part[js[0]][2][0]
        mk = (np.asarray(rplan["mic_xyz"]).tobytes(), int(scene.fs))
        if mk not in mixings:
            mixings[mk] = noise_mod.diffuse_mixing(rplan["mic_xyz"], int(scene.fs),
                                                   int(noise_mod.NOISE_DEFAULTS["nfft"]))
        res = _mix_layouts([(part[j][1], part[j][2][0], rirs[j]) for j in js], mixings[mk],
                           MIX_CHUNK)
        for j, r in zip(js, res, strict=True):
            out[j] = r
    return out


def _features_part(part, mixed, features, make_fns, encoder=None):
    """Features of a layout batch's cuts: chunks run across layouts with the same feature
    recipe (fs, mics, parameters); per layout a ``{name: array}`` as the bank's
    ``_compute_features`` (geometry per layout)."""
    import json

    from jaxssl.data import bank as bank_mod

    groups = {}
    for j, (_, scene, (rplan, params, *_)) in enumerate(part):
        k = (int(scene.fs), len(rplan["mic_xyz"]), json.dumps(params, sort_keys=True))
        groups.setdefault(k, []).append(j)
    no_geom = tuple(f for f in features if f != "geometry")
    out = [None] * len(part)
    for js in groups.values():
        _, scene, (rplan, params, *_) = part[js[0]]
        cuts = np.concatenate([mixed[j][0] for j in js])
        feats = bank_mod._compute_features(cuts, no_geom, scene, rplan["mic_xyz"], params,
                                           False, make_fns=make_fns,
                                           encoder=encoder) if no_geom else {}
        base = 0
        for j in js:
            n = len(mixed[j][0])
            out[j] = {k: v[base : base + n] for k, v in feats.items()}
            if "geometry" in features:
                g = np.asarray(part[j][1].geometry, np.float32)
                out[j]["geometry"] = np.broadcast_to(g, (n, len(g))).copy()
            out[j] = {f: out[j][f] for f in features if f in out[j]}
            base += n
    return out


def build_batched(todo, features, layout_batch, encoder=None):
    """Build the banks of ``todo = [(index, scene, (rir plan, params, key, path)), ...]``
    (JAX backend; ``encoder``: the auto-encoder of feature ``'ae'``), yielding ``(index, SampleBank)`` per layout as it is done; each bank is
    saved to its cache path (atomically, in a background thread; all saves are finished
    when the generator ends)."""
    import concurrent.futures as cf

    from jaxssl.acoustics.rirs import jax_rooms
    from jaxssl.data import bank as bank_mod
    from jaxssl.data.features import feature_fns

    groups = {}
    for item in todo:
        groups.setdefault(len(item[2][0]["geom"][0]), []).append(item)
    saver = cf.ThreadPoolExecutor(1)
    pending = []
    mixings = {}
    try:
        for _, items in sorted(groups.items()):
            s_max = max(len(it[2][0]["positions"]) for it in items)
            plans_w = [it[1].plan for it in items]  # coupled rooms: one padded shape per group
            poly = all(getattr(pl, "kind", None) == "polygon" for pl in plans_w)
            pad = {"n_walls": int(len(items[0][2][0]["geom"][0])),
                   "n_rooms": max(len(pl.rooms) for pl in plans_w),
                   "n_vertices": max(len(r.polygon) for pl in plans_w for r in pl.rooms)
                   } if poly else {}
            # candidate slots learnt in this process for this wall count and order (they
            # only grow, and do not change the RIRs): later calls start from them
            caps_state = _CAPS.setdefault((pad.get("n_walls", len(items[0][2][0]["geom"][0])),
                                           repr(items[0][2][0]["settings"])), {})
            size = min(layout_batch, len(items))  # one shape per wall count: pad the last batch
            for b in range(0, len(items), size):
                part = items[b : b + size]
                plans = [it[2][0] for it in part]
                t0 = _now()
                plans_p = plans + [plans[-1]] * (size - len(plans))
                rooms = [jax_rooms(it[1], **pad) for it in part]
                rooms = rooms + [rooms[-1]] * (size - len(rooms))
                rirs = render_layouts(plans_p, n_sources=s_max, caps_state=caps_state,
                                      rooms=None if rooms[0] is None else rooms)
                t_rir = (_now() - t0) / len(part)
                rirs = rirs[: len(part)]
                t1 = _now()
                mixed = _mix_part(part, rirs, mixings)
                for (_, scene, _), h, mx in zip(part, rirs, mixed, strict=True):
                    bank_mod._check_kept(scene, mx[1], mx[2], len(h))
                t2 = _now()
                feats_all = _features_part(part, mixed, features, feature_fns, encoder)
                t3 = _now()
                n_mix = np.array([len(h) for h in rirs], float)
                n_feat = np.array([len(mx[1]) for mx in mixed], float)
                for j, ((i, scene, (rplan, params, key, path)), h) in enumerate(zip(part, rirs,
                                                                                    strict=True)):
                    cuts, kept, dropped, clips = mixed[j]
                    feats = feats_all[j]
                    # this layout's share of its batch (RIRs: per layout; mixing and
                    # features: per sample, their chunks run across the layouts)
                    sm, sf = float(n_mix[j] / n_mix.sum()), float(n_feat[j] / n_feat.sum())
                    extra = {
                        "backend": "jax", "pipeline": "batched",
                        "timings": {"rirs": float(t_rir[0]), "mixing": float(t2[0] - t1[0]) * sm,
                                    "features": float(t3[0] - t2[0]) * sf},
                        "cpu_seconds": {"rirs": float(t_rir[1]),
                                        "mixing": float(t2[1] - t1[1]) * sm,
                                        "features": float(t3[1] - t2[1]) * sf},
                        "rir_render_seconds": float(t_rir[0]), "n_rirs_rendered": len(h),
                        "n_taps": int(h.shape[-1]), "layout_batch": len(part),
                        "n_walls": int(len(rplan["geom"][0])), "batch_first": b == 0,
                    }
                    bank = bank_mod._assemble(scene, features, rplan, params, key, feats, kept,
                                              dropped, clips, extra)
                    for f in [f for f in pending if f.done()]:
                        f.result()  # raise a failed save here
                    pending = [f for f in pending if not f.done()]
                    while len(pending) > 2:  # bounded memory: wait for the oldest save
                        pending.pop(0).result()
                    pending.append(saver.submit(bank_mod._save_bank, path,
                                                bank._replace(meta=dict(bank.meta))))
                    bank.meta["path"] = str(path)
                    bank.meta["cache_hit"] = False
                    yield i, bank
    finally:
        for f in pending:
            f.result()
        saver.shutdown()
