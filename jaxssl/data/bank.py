"""The SampleBank: a scene's labelled recordings turned into features, cached on disk.

Pipeline per sample ``n`` (key ``keys[n]``, see :mod:`jaxssl.acoustics.rirs`):

1. source signal (:func:`jaxssl.scene.sources.draw_speech`): ``LEAD_S`` silence + a
   speech excerpt at a drawn level;
2. reverberant speech ``= fftconvolve(source, rirs[n])`` at every mic;
3. + diffuse noise (sinc(kd) coherence, :mod:`jaxssl.scene.noise`) at ``noise.snr_db``
   below the speech power at the array, + white sensor noise at ``noise.sensor_noise_db``
   (both relative to the mean per-mic power of the reverberant speech over the excerpt);
4. an input gain (AGC) scales the recording to a peak of ``AGC_PEAK`` = 0.5 full scale
   (WebRTC VAD is level dependent; the features are not); WebRTC VAD on mic 0 finds the
   onset; every mic is cut to ``speech.segment_s`` from
   there. A sample where no speech is found is **dropped** and listed in
   ``meta['dropped']`` (index, reason), never kept;
5. features of the cut (all in [0, 1]), stored compactly:

   ============  =========  ===================================  =========================
   name          dtype      shape                                stored value
   ============  =========  ===================================  =========================
   spectrum      uint8      ``[n, M, 255, 255]``                 ``round(255 * s)``, s =
                                                                 ``jaxssl.signal.log_spectrum``
   ae            float32    ``[n, M, 256]``                      ``jaxssl.nn.autoencoder.
                                                                 encode`` of the uint8
                                                                 spectrum (``encoder=``)
   gcc           float32    ``[n, P, 2 L + 1]``                  ``jaxssl.doa.gcc_features``
   gccfb         float16    ``[n, P, 40, 2 L + 1]``              ``jaxssl.doa.gccfb``
   geometry      float32    ``[n, 132]``                         ``scene.geometry``
   ============  =========  ===================================  =========================

   ``P`` = all ``M (M-1) / 2`` mic pairs (``jaxssl.arrays.mic_pairs``), ``L =
   max(1, round(d_max fs / c))`` with ``d_max`` the largest mic distance (25 at 48 kHz for
   the thesis array, i.e. GCCFB's −25…25 lags). GCCFB uses a window of the power of two
   nearest ``8192 * fs / 48000`` samples, hop half of it, 40 mel bands 100 Hz …
   ``min(8 kHz, fs/2)``. :meth:`SampleBank.feature` returns any of them as float32 in
   [0, 1] (spectrum ``/ 255``; the uint8 quantisation error is at most 1/510).

   ``ae`` needs a trained auto-encoder (``encoder=`` :class:`jaxssl.nn.autoencoder.AEParams`;
   the SHA-256 of its parameters is part of the bank key): the spectra are encoded chunk by
   chunk as they are computed and only the embeddings are kept (~2 MB per 125-sample home
   instead of ~144 MB of spectra), which is what lets the auto-encoder arms run over
   thousands of homes.

The whole bank is one cache entry ``<cache>/banks/<hash>.npz`` (built under its
:func:`jaxssl.cache.entry_lock`, so two processes never build one bank twice; written
atomically; the uint8 spectra stored, every other member deflated, see
:data:`COMPRESS_SPECTRA`), ``hash`` over
the RIR key, positions, sample keys, speech/noise specs, fs, features, their parameters
and the library versions; the RIRs it uses are cached per position as well. Same scene
and seed ⇒ bit-identical bank.

Many layouts: :func:`build_banks` writes the same per-layout entries (one bar over the
layouts; an interrupted run keeps every finished layout). With the ``'jax'`` backend it
runs the batched path of :mod:`jaxssl.data.batched` (RIRs vmapped per wall count with
one compile each, jitted mixing over chunks of samples, WebRTC VAD on mic 0 per sample
on the host, no per-position RIR cache), whose banks equal the per-sample path's to
float32 round-off; ``jobs > 1`` splits the layouts over worker processes.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
from typing import NamedTuple

import numpy as np

from jaxssl import cache

__all__ = ["SampleBank", "StackedBank", "FEATURES", "DEFAULT_FEATURES", "build_bank",
           "stack_banks", "load_bank", "save_bank", "load_cached", "bank_path", "plan_bank",
           "mix_sample", "feature_params", "check_features", "host_encoder", "check_kept",
           "assemble_bank"]

#: Every bank feature, in the order they are stored and concatenated.
FEATURES = ("spectrum", "ae", "gcc", "gccfb", "geometry")
#: The features built when none are named (``ae`` also needs ``encoder=``).
DEFAULT_FEATURES = ("spectrum", "gcc", "gccfb", "geometry")
_BANK_VERSION = "bank-v1"
#: Peak of a recording after the input gain (fraction of full scale), see :func:`mix_sample`.
AGC_PEAK = 0.5
#: Samples per jitted feature call (fixed, so results never depend on the bank size).
CHUNK = 8


class SampleBank(NamedTuple):
    """Features and labels of every kept sample of a scene (shapes in :mod:`jaxssl.data.bank`).

    Attributes:
      features: ``{name: [n, ...]}`` (stored dtypes, see the module table).
      room: int32 ``[n]`` candidate-room label 0..R-1.
      spot: int32 ``[n]`` spot index.
      keys: uint32 ``[n, 2]`` sample keys.
      positions: float32 ``[n, 3]`` rendered source positions (m).
      travel: float32 ``[R+1, R+1]`` travel distances (m), 0 = station.
      room_names: the R candidate-room names.
      mic_xyz: float64 ``[M, 3]`` mic positions (m).
      fs: sample rate (Hz).
      meta: dict (scene, keys, feature params, timings, ``n_dropped``, ``dropped``, path).
    """

    features: dict
    room: np.ndarray
    spot: np.ndarray
    keys: np.ndarray
    positions: np.ndarray
    travel: np.ndarray
    room_names: tuple
    mic_xyz: np.ndarray
    fs: int
    meta: dict

    def feature(self, name: str) -> np.ndarray:
        """Feature ``name`` as float32 in [0, 1] (uint8 spectra divided by 255)."""
        return _dequantise(self.features, name)

    @property
    def n_samples(self) -> int:
        return int(self.room.shape[0])


class StackedBank(NamedTuple):
    """Banks of several layouts stacked on a leading axis ``L`` (see :func:`stack_banks`).

    Samples are padded to ``n = max n_l`` and rooms to ``R_max``; ``sample_mask [L, n]``
    and ``room_mask [L, R_max]`` mark the real ones. Padded samples have room 0, zero
    features and keys; padded travel entries are 0.
    """

    features: dict
    room: np.ndarray
    spot: np.ndarray
    keys: np.ndarray
    positions: np.ndarray
    travel: np.ndarray
    room_names: tuple
    mic_xyz: np.ndarray
    fs: int
    meta: list
    sample_mask: np.ndarray
    room_mask: np.ndarray

    def feature(self, name: str) -> np.ndarray:
        """Feature ``name`` of every stacked sample as float32 in [0, 1] (uint8 divided by 255)."""
        return _dequantise(self.features, name)


def _dequantise(features, name):
    if name not in features:
        raise ValueError(f"feature: {name!r} not in this bank (has {sorted(features)})")
    x = features[name]
    if x.dtype == np.uint8:
        return x.astype(np.float32) / np.float32(255.0)
    return x.astype(np.float32)


def feature_params(mic_xyz, fs: int, c: float = 343.0) -> dict:
    """The GCC / GCCFB parameters used for an array at ``fs`` (see the module docstring)."""
    mic_xyz = np.asarray(mic_xyz, dtype=np.float64)
    d = np.linalg.norm(mic_xyz[:, None] - mic_xyz[None], axis=-1).max() if len(mic_xyz) > 1 else 0
    max_lag = max(1, int(round(d * fs / c)))
    nperseg = 2 ** int(round(math.log2(8192 * fs / 48000)))
    return {"max_lag": max_lag, "gccfb": {"n_mels": 40, "fmin": 100.0,
                                          "fmax": float(min(8000.0, fs / 2)),
                                          "max_lag": max_lag, "nperseg": nperseg,
                                          "hop": nperseg // 2}}


def check_features(features, encoder=None):
    """``features`` as a tuple of known bank features in :data:`FEATURES` order (a string is
    one feature); ``'ae'`` needs ``encoder``. Raises ValueError naming the bad name."""
    if isinstance(features, str):
        features = tuple(f.strip() for f in features.split(",") if f.strip())
    features = tuple(features)
    bad = [f for f in features if f not in FEATURES]
    if bad or not features:
        raise ValueError(f"features: expected a non-empty subset of {FEATURES}, got {features}")
    if "ae" in features and encoder is None:
        raise ValueError("features: 'ae' (auto-encoder embeddings) needs encoder= a trained "
                         "jaxssl.nn.autoencoder.AEParams")
    if encoder is not None:
        from jaxssl.nn.autoencoder import AEParams

        if not isinstance(encoder, AEParams):
            raise TypeError(f"encoder: expected jaxssl.nn.autoencoder.AEParams, got "
                            f"{type(encoder).__name__}")
    return tuple(f for f in FEATURES if f in features)


def _encoder_params(params, features, encoder):
    """Feature parameters with the auto-encoder's identity (``ae`` only): its config and
    the SHA-256 of its parameters (:func:`jaxssl.nn.autoencoder.to_bytes`)."""
    if "ae" not in features:
        return params
    if _ENCODER_ID[0] is not encoder:  # planned once per layout: hash each encoder once
        import hashlib

        from jaxssl.nn import autoencoder as ae

        _ENCODER_ID[:] = [encoder, {"sha256": hashlib.sha256(ae.to_bytes(encoder)).hexdigest(),
                                    "config": repr(encoder.config)}]
    return params | {"ae": dict(_ENCODER_ID[1])}


#: The last encoder :func:`_encoder_params` hashed and its identity (``[AEParams, dict]``).
_ENCODER_ID = [None, None]


def host_encoder(encoder):
    """``encoder`` with NumPy leaves (pickles cheaply into worker processes)."""
    if encoder is None:
        return None
    import jax

    return jax.tree.map(np.asarray, encoder)


def mix_sample(key, rir, mic_xyz, scene, *, mixing=None):
    """The recording of one sample and its VAD cut.

    Args:
      key: uint32 ``[2]`` sample key.
      rir: ``[M, taps]`` the sample's RIRs.
      mic_xyz: ``[M, 3]``.
      scene: the scene (``fs``, ``speech``, ``noise``, ``path``).
      mixing: optional precomputed :func:`jaxssl.scene.noise.diffuse_mixing`.

    Returns:
      ``(recording [M, T] float64, cut [M, round(segment_s fs)] float32 or None,
      info dict)``; ``cut`` is None (and ``info['dropped']`` the reason) when the VAD
      finds no speech.
    """
    from scipy.signal import fftconvolve

    from jaxssl.acoustics.rirs import TAG_NOISE, TAG_SPEECH, sample_rng
    from jaxssl.scene import noise as noise_mod
    from jaxssl.scene.sources import draw_speech
    from jaxssl.signal.vad import NoSpeechError, vad_segment

    fs = int(scene.fs)
    spec, nspec = scene.speech, scene.noise
    src, info = draw_speech(sample_rng(key, TAG_SPEECH), spec, fs, scene_path=scene.path)
    rev = fftconvolve(src[None, :], np.asarray(rir, np.float64), axes=-1)
    onset = info["onset"]
    seg_n = int(round(float(spec.segment_s) * fs))
    p_speech = float(np.mean(rev[:, onset : onset + seg_n] ** 2))
    rng = sample_rng(key, TAG_NOISE)
    rec = rev
    kind = getattr(nspec, "kind", "diffuse")
    if kind == "diffuse":
        dn = noise_mod.diffuse_noise(rng, mic_xyz, rev.shape[1], fs, mixing=mixing,
                                     nfft=int(noise_mod.NOISE_DEFAULTS["nfft"]))
        rec = rec + dn * math.sqrt(p_speech / 10 ** (float(nspec.snr_db) / 10))
    elif kind != "none":
        raise ValueError(f"noise.kind: expected 'diffuse' or 'none', got {kind!r}")
    sensor_db = getattr(nspec, "sensor_noise_db", None)
    if sensor_db is not None:
        rec = rec + noise_mod.sensor_noise(rng, rev.shape[0], rev.shape[1]) * math.sqrt(
            p_speech * 10 ** (float(sensor_db) / 10))
    # The robot's input gain (an AGC): recording peak at AGC_PEAK of full scale. WebRTC VAD
    # is level dependent (it misses speech below about -40 dBFS), the features are not.
    peak = float(np.max(np.abs(rec)))
    gain = AGC_PEAK / peak if peak > 0 else 1.0
    rec = rec * gain
    info["speech_power"] = p_speech
    info["agc_gain"] = gain
    try:
        cut, start = vad_segment(
            rec, fs, float(spec.segment_s), channel=0,
            aggressiveness=int(getattr(spec, "vad_aggressiveness", 3)),
            frame_ms=int(getattr(spec, "vad_frame_ms", 20)),
        )
        info["vad_onset"] = start
        return rec, cut.astype(np.float32), info
    except NoSpeechError as e:
        info["dropped"] = str(e)
        return rec, None, info


def _noise_key(noise):
    """The noise spec as the bank key sees it (the default generator keeps older keys)."""
    d = {"__dc__": type(noise).__name__, **dataclasses.asdict(noise)}  # as cache.hash_key
    if d.get("draws", "numpy") == "numpy":
        d.pop("draws", None)
    return d


def _bank_key(scene, features, rplan, params):
    import jax
    import pyroomacoustics as pra

    from jaxssl.scene import sources

    return cache.hash_key(
        _BANK_VERSION, rplan["key"], rplan["positions"], rplan["keys"], rplan["seeds"],
        scene.speech, _noise_key(scene.noise), int(scene.fs), features, params, CHUNK,
        sources.LEAD_S, sources.TAIL_S, sources.NOMINAL_RMS, _speech_files(scene),
        scene.geometry if "geometry" in features else None,
        np.asarray(scene.travel), tuple(scene.room_names), np.asarray(scene.spot_room),
        jax.__version__, np.__version__, pra.__version__,
    )


def _speech_files(scene):
    """Names and SHA-256 content hashes of the clips a scene uses, so a changed, added,
    removed or edited-in-place clip is a cache miss (a hash is reused while the file's
    path, size and mtime stay the same)."""
    from jaxssl.scene.sources import speech_directory

    d = speech_directory(getattr(scene.speech, "source", "synthetic"), scene.path)
    if d is None:
        return None
    if not d.is_dir():
        raise FileNotFoundError(f"speech.source: {d} is not a directory")
    return [(f.name, cache.file_digest(f)) for f in sorted(d.glob("*.wav"))]


@functools.lru_cache(maxsize=16)
def _feature_fns(features, fs, n_mics, max_lag, gccfb_items):
    """Jitted per-chunk feature functions (cached so repeated banks compile once)."""
    import jax
    import jax.numpy as jnp

    from jaxssl import arrays, doa
    from jaxssl.signal import log_spectrum

    pairs = arrays.mic_pairs(n_mics)
    g = dict(gccfb_items)
    fns = {}
    if "spectrum" in features:
        fns["spectrum"] = jax.jit(lambda x: jnp.round(log_spectrum(x, fs=fs) * 255.0))
    if "gcc" in features and n_mics > 1:
        fns["gcc"] = jax.jit(jax.vmap(lambda x: doa.gcc_features(x, pairs, max_lag=max_lag)))
    if "gccfb" in features and n_mics > 1:
        fns["gccfb"] = jax.jit(jax.vmap(lambda x: doa.gccfb(x, pairs, fs=fs, **g)))
    return fns


def _compute_features(cuts, features, scene, mic_xyz, params, progress, make_fns=None,
                      encoder=None):
    import jax.numpy as jnp
    from tqdm.auto import tqdm

    fs = int(scene.fs)
    n, m = cuts.shape[0], cuts.shape[1]
    out = {}
    need = tuple(features) + (("spectrum",) if "ae" in features else ())
    fns = (make_fns or _feature_fns)(tuple(f for f in FEATURES if f in need), fs, m,
                                     params["max_lag"], tuple(sorted(params["gccfb"].items())))
    if "ae" in features:
        from jaxssl.nn import autoencoder as ae
    dtypes = {"spectrum": np.uint8, "gcc": np.float32, "gccfb": np.float16}
    parts = {k: [] for k in fns}
    parts.update({"ae": []} if "ae" in features else {})
    bar = tqdm(total=n, desc="features", unit="sample", disable=not progress, leave=False)
    for s in range(0, n, CHUNK):
        chunk = cuts[s : s + CHUNK]
        pad = CHUNK - len(chunk)
        if pad:  # fixed chunk shape: one compile, results independent of n
            chunk = np.concatenate([chunk, np.zeros((pad,) + chunk.shape[1:], chunk.dtype)])
        chunk = jnp.asarray(chunk)  # one transfer for every feature
        for k, f in fns.items():
            parts[k].append(np.asarray(f(chunk))[: CHUNK - pad].astype(dtypes[k]))
        if "ae" in features:  # encode this chunk's spectra; keep them only if asked for
            parts["ae"].append(np.asarray(ae.encode(encoder, parts["spectrum"][-1]),
                                          np.float32))
            if "spectrum" not in features:
                parts["spectrum"].pop()
        bar.update(CHUNK - pad)
    bar.close()
    for k in parts:
        if k in features:
            out[k] = np.concatenate(parts[k]) if parts[k] else np.zeros((0,), dtypes.get(
                k, np.float32))
    for k in ("gcc", "gccfb"):
        if k in features and k not in out:
            raise ValueError(f"features: {k!r} needs at least 2 microphones")
    if "geometry" in features:
        out["geometry"] = np.broadcast_to(np.asarray(scene.geometry, np.float32),
                                          (n, len(scene.geometry))).copy()
    return out


def build_bank(scene, features=DEFAULT_FEATURES, *, jobs=None, cache_dir=None, backend=None,
               progress=True, encoder=None) -> SampleBank:
    """Build (or load from the cache) the SampleBank of ``scene``.

    Args:
      scene: a :class:`jaxssl.scene.Scene`.
      features: subset of :data:`FEATURES` ``('spectrum', 'ae', 'gcc', 'gccfb', 'geometry')``
        (or a comma list); default :data:`DEFAULT_FEATURES` (all but ``'ae'``).
      jobs: RIR worker processes (default all cores).
      cache_dir: cache root (else ``$JAXSSL_CACHE``, else ``~/.cache/jaxssl``).
      backend: acoustic backend override (default ``scene.acoustics.backend``).
      progress: tqdm bars.
      encoder: the trained :class:`jaxssl.nn.autoencoder.AEParams` of feature ``'ae'``.

    Returns:
      :class:`SampleBank`; ``meta['path']`` is the cache file, ``meta['timings']`` the
      seconds spent on RIRs / mixing / features (zeros on a cache hit, with
      ``meta['cache_hit'] = True``).

    References: Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
    Incremental Learning Approach", M.S. thesis, UCLA, 2019 (its data pipeline).
    """
    features = check_features(features, encoder)
    rplan, params, key, path = plan_bank(scene, features, backend, cache_dir, encoder)
    if path.exists():
        return load_cached(path)
    if getattr(scene.noise, "draws", "numpy") != "numpy":
        raise ValueError(f"{scene.name}: noise.draws = {scene.noise.draws!r} is drawn by the JAX "
                         f"backend's batched path only (build_banks); use noise.draws = "
                         f"'numpy' with build_bank or the pyroomacoustics backend")
    with cache.entry_lock(path):  # another process building this bank: wait, then read it
        if path.exists():
            return load_cached(path)
        return _build_new(scene, features, rplan, params, key, path, jobs, cache_dir, backend,
                          progress, encoder)


def _build_new(scene, features, rplan, params, key, path, jobs, cache_dir, backend, progress,
               encoder):
    """Render, mix and featurise the bank ``plan_bank`` planned, and write it to ``path``."""
    from jaxssl.acoustics.rirs import render_rirs
    from jaxssl.scene import noise as noise_mod

    mic_xyz = rplan["mic_xyz"]
    fs = int(scene.fs)
    t0, c0 = time.perf_counter(), time.process_time()
    rb = render_rirs(scene, jobs=jobs, cache_dir=cache_dir, backend=backend, progress=progress)
    t1, c1 = time.perf_counter(), time.process_time()
    mixing = noise_mod.diffuse_mixing(mic_xyz, fs, int(noise_mod.NOISE_DEFAULTS["nfft"]))
    from tqdm.auto import tqdm

    cuts, kept, dropped, clips = [], [], [], []
    for i in tqdm(range(len(rb.rirs)), desc="mixing", unit="sample", disable=not progress,
                  leave=False):
        _, cut, info = mix_sample(rplan["keys"][i], rb.rirs[i], mic_xyz, scene, mixing=mixing)
        if cut is None:
            dropped.append([int(i), info["dropped"]])
            continue
        cuts.append(cut)
        kept.append(i)
        clips.append(info["clip"])
    check_kept(scene, kept, dropped, len(rb.rirs))
    cuts = np.stack(cuts)
    t2, c2 = time.perf_counter(), time.process_time()
    feats = _compute_features(cuts, features, scene, mic_xyz, params, progress,
                              encoder=encoder)
    t3, c3 = time.perf_counter(), time.process_time()
    extra = {
        "backend": rplan["backend"],
        "timings": {"rirs": t1 - t0, "mixing": t2 - t1, "features": t3 - t2},
        # CPU seconds (all threads of this process; RIRs: summed over the worker processes)
        "cpu_seconds": {"rirs": rb.meta["worker_cpu_seconds"] + (c1 - c0), "mixing": c2 - c1,
                        "features": c3 - c2},
        "rir_render_seconds": rb.meta["render_seconds"], "n_rirs_rendered": rb.meta["n_rendered"],
        "n_taps": int(rb.rirs.shape[-1]),
    }
    bank = assemble_bank(scene, features, rplan, params, key, feats, kept, dropped, clips, extra)
    save_bank(path, bank)
    bank.meta["path"] = str(path)
    bank.meta["cache_hit"] = False
    return bank


def plan_bank(scene, features, backend, cache_dir, encoder=None):
    """``(rir plan, feature params, bank key, cache path)`` of a scene's bank."""
    from jaxssl.acoustics.rirs import rir_plan

    rplan = rir_plan(scene, backend=backend, cache_dir=cache_dir)
    params = _encoder_params(feature_params(rplan["mic_xyz"], int(scene.fs)), features, encoder)
    key = _bank_key(scene, features, rplan, params)
    return rplan, params, key, cache.entry_path("banks", key, ".npz", cache_dir)


def bank_path(scene, features=DEFAULT_FEATURES, *, backend=None, cache_dir=None,
              encoder=None):
    """The cache file (``pathlib.Path``) of ``scene``'s bank with ``features``; it exists once
    :func:`build_bank` / :func:`build_banks` has built it."""
    return plan_bank(scene, check_features(features, encoder), backend, cache_dir,
                      encoder)[3]


def load_cached(path):
    """:func:`load_bank` of a cache entry, marked ``meta['cache_hit'] = True``."""
    bank = load_bank(path)
    bank.meta["cache_hit"] = True
    return bank


def check_kept(scene, kept, dropped, n):
    """Warn about the samples the VAD dropped; raise if it kept none of the ``n``."""
    if dropped:
        import warnings

        warnings.warn(f"build_bank({scene.name}): dropped {len(dropped)} sample(s) with no "
                      f"speech found by the VAD: {[d[0] for d in dropped]}", stacklevel=3)
    if not kept:
        raise ValueError(f"{scene.name}: the VAD found speech in none of the {n} samples")


def assemble_bank(scene, features, rplan, params, key, feats, kept, dropped, clips, extra):
    """The :class:`SampleBank` of the kept samples (``extra``: timings etc. for ``meta``)."""
    kept = np.asarray(kept)
    meta = {
        "scene": scene.name, "scene_path": str(scene.path) if scene.path else None,
        "bank_key": key, "rir_key": rplan["key"], "features": list(features),
        "feature_params": params, "n_dropped": len(dropped), "dropped": dropped,
        "sample_index": kept.tolist(), "clips": clips, "format": _BANK_VERSION, **extra,
    }
    return SampleBank(
        features=feats,
        room=np.asarray(rplan["room"], np.int32)[kept],
        spot=np.asarray(rplan["spot"], np.int32)[kept],
        keys=np.asarray(rplan["keys"], np.uint32)[kept],
        positions=np.asarray(rplan["positions"], np.float32)[kept],
        travel=np.asarray(scene.travel, np.float32),
        room_names=tuple(scene.room_names),
        mic_xyz=np.asarray(rplan["mic_xyz"], np.float64),
        fs=int(scene.fs),
        meta=meta,
    )


#: Deflate the uint8 spectra in the bank's ``.npz``? They shrink only to ~72 % (~0.74 of
#: ~1.0 MB per 16-mic sample) at ~35 ms of CPU per sample (zlib, more than computing
#: every feature), so they are stored as is; every other member is deflated.
COMPRESS_SPECTRA = False


def save_bank(path, bank: SampleBank):
    """Write ``bank`` to ``path`` atomically (the format :func:`load_bank` reads)."""
    arrays = {f"feature_{k}": v for k, v in bank.features.items()}
    arrays.update(room=bank.room, spot=bank.spot, keys=bank.keys, positions=bank.positions,
                  travel=bank.travel, mic_xyz=bank.mic_xyz, fs=np.asarray(bank.fs),
                  room_names=np.asarray(bank.room_names, dtype=str),
                  meta=np.asarray(json.dumps(bank.meta, sort_keys=True)))
    stored = () if COMPRESS_SPECTRA else ("feature_spectrum",)
    cache.atomic_write_bytes(path, _npz_bytes(arrays, stored))


def _npz_bytes(arrays, stored=()):
    """An ``.npz`` (what ``np.load`` reads) of ``arrays``: members deflated except the
    names in ``stored`` (kept uncompressed)."""
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for k, v in arrays.items():
            kind = zipfile.ZIP_STORED if k in stored else zipfile.ZIP_DEFLATED
            info = zipfile.ZipInfo(f"{k}.npy", (1980, 1, 1, 0, 0, 0))
            info.compress_type = kind
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(v), allow_pickle=False)
    return buf.getvalue()


def load_bank(path) -> SampleBank:
    """Load a bank written by :func:`build_bank` (``meta['path']``)."""
    z = cache.load_npz(path)
    meta = json.loads(str(z["meta"]))
    meta["path"] = str(path)
    feats = {k[len("feature_"):]: v for k, v in z.items() if k.startswith("feature_")}
    return SampleBank(
        features={k: feats[k] for k in FEATURES if k in feats},
        room=z["room"], spot=z["spot"], keys=z["keys"], positions=z["positions"],
        travel=z["travel"], room_names=tuple(str(s) for s in z["room_names"]),
        mic_xyz=z["mic_xyz"], fs=int(z["fs"]), meta=meta,
    )


def stack_banks(banks) -> StackedBank:
    """Stack banks of several layouts on a leading axis, padding samples and rooms.

    All banks must have the same features (names, per-sample shapes), mic count and fs.

    Returns:
      :class:`StackedBank` with ``features[k] [L, n_max, ...]``, ``room``/``spot``
      ``[L, n_max]``, ``keys [L, n_max, 2]``, ``positions [L, n_max, 3]``, ``travel
      [L, R_max+1, R_max+1]``, ``mic_xyz [L, M, 3]``, ``sample_mask [L, n_max]``,
      ``room_mask [L, R_max]``, ``room_names`` (a tuple of per-layout tuples).
    """
    banks = list(banks)
    if not banks:
        raise ValueError("banks: need at least one bank")
    b0 = banks[0]
    for i, b in enumerate(banks[1:], 1):
        if set(b.features) != set(b0.features):
            raise ValueError(f"banks[{i}]: features {sorted(b.features)} differ from "
                             f"banks[0]'s {sorted(b0.features)}")
        for k in b.features:
            if b.features[k].shape[1:] != b0.features[k].shape[1:]:
                raise ValueError(f"banks[{i}]: feature {k!r} has per-sample shape "
                                 f"{b.features[k].shape[1:]}, banks[0] {b0.features[k].shape[1:]}")
        if b.fs != b0.fs or b.mic_xyz.shape != b0.mic_xyz.shape:
            raise ValueError(f"banks[{i}]: fs / mic count differ from banks[0]")
    n_l = len(banks)
    n_max = max(b.n_samples for b in banks)
    r_max = max(len(b.room_names) for b in banks)

    def pad(get, tail, dtype):
        out = np.zeros((n_l, n_max) + tail, dtype)
        for i, b in enumerate(banks):
            v = get(b)
            out[i, : len(v)] = v
        return out

    feats = {k: pad(lambda b, k=k: b.features[k], b0.features[k].shape[1:],
                    b0.features[k].dtype) for k in b0.features}
    travel = np.zeros((n_l, r_max + 1, r_max + 1), np.float32)
    room_mask = np.zeros((n_l, r_max), bool)
    sample_mask = np.zeros((n_l, n_max), bool)
    for i, b in enumerate(banks):
        r = len(b.room_names)
        travel[i, : r + 1, : r + 1] = b.travel
        room_mask[i, :r] = True
        sample_mask[i, : b.n_samples] = True
    return StackedBank(
        features=feats,
        room=pad(lambda b: b.room, (), np.int32),
        spot=pad(lambda b: b.spot, (), np.int32),
        keys=pad(lambda b: b.keys, (2,), np.uint32),
        positions=pad(lambda b: b.positions, (3,), np.float32),
        travel=travel,
        room_names=tuple(tuple(b.room_names) for b in banks),
        mic_xyz=np.stack([b.mic_xyz for b in banks]),
        fs=int(b0.fs),
        meta=[b.meta for b in banks],
        sample_mask=sample_mask,
        room_mask=room_mask,
    )
