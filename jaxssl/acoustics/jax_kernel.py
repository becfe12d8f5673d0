"""One layout's RIRs with the JAX kernel: early part + tail model + high-pass (jittable).

:func:`render_layout` is the kernel on one layout; ``jax.vmap`` batches it over
stacked layouts (:func:`batched`). The early part is band-filtered in its own short
window; the tail noise is synthesised by overlap-add of short random-phase frames
(:func:`jax_synth.ola_noise`), shaped by the config's :class:`.jax_tail.TailModel` and
gated so that no late sound arrives before the shortest path around the walls
(:mod:`.jax_paths`).

References: J. B. Allen, D. A. Berkley, JASA 65(4), 1979; R. Scheibler et al.,
"Pyroomacoustics", ICASSP 2018; H. Kuttruff, "Room Acoustics", 2009.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

from jaxssl.acoustics import jax_paths, jax_synth
from jaxssl.acoustics.jax_config import DELAY, RenderConfig
from jaxssl.acoustics.jax_early import diffracted, early, sequence_table, source_set
from jaxssl.acoustics.jax_layout import Layout
from jaxssl.acoustics.jax_tail import (
    TailContext,
    axis_groups,
    room_stats,
    tail_mixing,
    tail_model,
)

__all__ = ["render_layout", "position_key", "jitted", "batched"]


def render_layout(layout: Layout, mic_xyz, src_xyz, key, cfg: RenderConfig):
    """RIRs of one layout (jittable; ``vmap`` over stacked layouts).

    Args:
      layout: :class:`Layout` (arrays), e.g. from :func:`jax_layout.prepare_layout`.
      mic_xyz: ``[M, 3]`` metres.
      src_xyz: ``[S, 3]`` metres.
      key: PRNG key of the tail noise (ignored without tail); each source's
        noise uses ``key`` folded with its position, independent of batching.
      cfg: static :class:`RenderConfig`.

    Returns:
      ``(rirs [S, M, n_taps], t_max [S, M] (s, last early arrival incl. the
      filter delay), overflow [S, M] bool)``.
    """
    table = sequence_table(layout, cfg)
    n_fft = 2 ** math.ceil(math.log2(2 * cfg.n_taps))
    n_early = cfg.n_early or cfg.n_taps
    split = n_early < cfg.n_taps or cfg.tail_frame > 0
    n_fft_e = 2 ** math.ceil(math.log2(2 * n_early)) if split else n_fft
    dtype = layout.wall_alpha.dtype
    t_axis = (jnp.arange(cfg.n_taps) - DELAY) / cfg.fs
    if cfg.tail:
        model = tail_model(cfg, layout.rooms is not None)
        ctx = TailContext(layout, mic_xyz, cfg, *room_stats(layout, cfg), axis_groups(layout),
                          t_axis)
        aux = model.prepare(ctx)
        per_source = not model.source_free or cfg.pra_hybrid  # the envelope needs the source
        env_plan = None if per_source else model.envelope(ctx, aux, None)
        if not per_source and cfg.tail_frame > 0:
            ola_plan = jax_synth.ola_envelope(env_plan, cfg.fs, cfg.tail_frame, DELAY)
        mix = tail_mixing(mic_xyz, cfg, cfg.tail_frame if cfg.tail_frame > 0 else n_fft)
    if cfg.tail or cfg.diffraction:
        dcorner = jax_paths.corner_distances(layout.walls)

    def one_pair(m, s, sset):
        trains, t_max, overflow = early(layout, m, s, cfg, sset)
        onset = jnp.zeros((), trains.dtype)
        if cfg.tail or cfg.diffraction:
            path, direct, train_d = diffracted(layout, m, s, cfg, dcorner)
            onset = path / cfg.c
            if train_d is not None:
                trains = trains + train_d
                t_d = onset + DELAY / cfg.fs
                t_max = jnp.where(direct, t_max, jnp.maximum(t_max, t_d))
                if n_early < cfg.n_taps:
                    overflow = overflow | (~direct & (t_d * cfg.fs + DELAY + 2 >= n_early))
        return trains, t_max, overflow, onset

    def one_source(args):
        s, skey = args
        sset = source_set(layout, s, cfg, mic_xyz, table)
        trains, t_max, overflow, onset = jax.vmap(lambda m: one_pair(m, s, sset))(mic_xyz)
        # no late sound before the shortest path around the walls can arrive
        gate = (t_axis[None, :] >= onset[:, None]).astype(dtype)  # [M, T]
        if cfg.tail:
            env = model.envelope(ctx, aux, s) if per_source else env_plan
        if cfg.tail and cfg.tail_frame == 0:  # reference: per-band noise, full-length filter
            noise = jax_synth.coherent_noise(skey, mix, cfg.n_taps, n_fft, dtype)  # [M, T]
            trains = jnp.pad(trains, ((0, 0), (0, cfg.n_taps - n_early), (0, 0)))
            trains = trains + (noise * gate)[..., None] * env[None]
            return jax_synth.band_filter(trains, cfg.fs, n_fft), t_max, overflow
        early_rir = jax_synth.band_filter(trains, cfg.fs, n_fft_e)
        rir = jnp.pad(early_rir, ((0, 0), (0, cfg.n_taps - n_early)))
        if cfg.tail:
            amp_t, spec = (jax_synth.ola_envelope(env, cfg.fs, cfg.tail_frame, DELAY)
                           if per_source else ola_plan)
            noise = jax_synth.ola_noise(skey, mix, spec, cfg.n_taps, dtype)  # [M, T]
            rir = rir + noise * gate * amp_t[None]
        return rir, t_max, overflow

    keys = jax.vmap(lambda s: position_key(key, s))(src_xyz)
    rirs, t_max, overflow = jax.lax.map(one_source, (src_xyz, keys))
    if cfg.highpass:
        rirs = jax_synth.sosfiltfilt(jax_synth.highpass_sos(float(cfg.fs)), rirs)
    return rirs, t_max, overflow


def position_key(key, src):
    """Tail-noise key of one source: ``key`` folded with the bits of its position (float32),
    so a source's tail does not depend on which other sources share the call."""
    bits = jax.lax.bitcast_convert_type(src.astype(jnp.float32), jnp.uint32)
    for i in range(3):
        key = jax.random.fold_in(key, bits[i])
    return key


@functools.lru_cache(maxsize=16)
def jitted(cfg: RenderConfig):
    """``jax.jit`` of :func:`render_layout` for one config (cached per config)."""
    return jax.jit(functools.partial(render_layout, cfg=cfg))


@functools.lru_cache(maxsize=32)
def batched(cfg: RenderConfig):
    """``jax.jit(jax.vmap(render_layout))`` over stacked layouts, mics, sources and keys."""
    return jax.jit(jax.vmap(lambda lay, m, s, k: render_layout(lay, m, s, k, cfg)))
