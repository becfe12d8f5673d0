"""The early part of the JAX kernel: visible image sources, their pulse trains, diffraction.

Exact image sources up to order ``K`` of the extruded polygon: horizontal wall
sequences with visibility (:mod:`.jax_ism`; beam tracing per source, then the beams
that reach the mic array's disc, then the exact per-mic tests) times the analytic
floor/ceiling images, per-octave-band reflection amplitudes ``sqrt(1 - alpha)``, air
absorption, and pyroomacoustics' windowed-sinc fractional delays (:mod:`.jax_synth`);
optionally the Maekawa-attenuated path around a door jamb (:mod:`.jax_paths`).

References: J. B. Allen, D. A. Berkley, "Image method for efficiently simulating
small-room acoustics", JASA 65(4), 1979; J. Borish, "Extension of the image model to
arbitrary polyhedra", JASA 75(6), 1984; Z. Maekawa, "Noise reduction by screens",
Applied Acoustics 1, 1968.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.acoustics import jax_ism, jax_paths, jax_synth
from jaxssl.acoustics.jax_config import DELAY, RenderConfig
from jaxssl.acoustics.jax_layout import Layout

__all__ = ["SourceSet", "source_set", "images", "early", "visible_images", "sequence_table",
           "wall_reflection", "band_centers", "diffracted", "beam_caps"]


class SourceSet(NamedTuple):
    """Horizontal candidates of one source: ``imgs [K + 1, N, 2]``, ``gen_ok [N]``,
    ``seq [N, K]``, ``length [N]`` (static NumPy), ``r_h [N, B]``, ``overflow``;
    ``beam``: the slots come from beam tracing (:func:`jax_ism.beam_sources`), so the
    per-receiver tests are :func:`jax_ism.beam_visible` on every slot."""

    imgs: jax.Array
    gen_ok: jax.Array
    seq: jax.Array
    length: np.ndarray
    r_h: jax.Array
    overflow: jax.Array
    beam: bool


def beam_caps(cfg: RenderConfig):
    """Beam-tracing slots per order: orders 0 and 1 hold 1 and ``W``, then ``cfg.src_caps``."""
    return ((1, cfg.n_walls) + tuple(cfg.src_caps[2:]))[: cfg.order + 1]


def source_set(layout: Layout, src, cfg: RenderConfig, mic_xyz, table=None):
    """Per-source candidate set (:class:`SourceSet`) for the receivers ``mic_xyz [M, 3]``.

    Without ``cfg.src_caps``: the full sequence table (``table = (seq, length, r_h)``);
    with it: beam tracing order by order (``cfg.src_caps`` slots per order), then the
    beams that reach the disc around the mics (``cfg.caps`` slots per order).
    """
    if cfg.src_caps is None:
        seq, length, r_h = table
        imgs, gen_ok = jax_ism.horizontal_images(src[:2], layout.walls, seq, length)
        return SourceSet(imgs, gen_ok, seq, length, r_h, jnp.zeros((), bool), False)
    bcaps = beam_caps(cfg)
    bset, ovf = jax_ism.beam_sources(src[:2], layout.walls, cfg.order, bcaps)
    centre, radius = jax_ism.array_disc(mic_xyz)
    sub, ovf2 = jax_ism.beam_subset(bset, layout.walls, bcaps, centre, radius, cfg.caps)
    length = jax_ism.beam_lengths(cfg.caps)
    r_h = wall_reflection(layout, cfg, sub.seq, length)
    return SourceSet(sub.imgs, sub.ok, sub.seq, length, r_h, ovf | ovf2, True)


def images(layout: Layout, mic, src, cfg: RenderConfig, sset: SourceSet):
    """Visible 3-D images of one (mic, source) pair (``sset`` from :func:`source_set`).

    Returns:
      ``(pos [N, 3], order [N], amp [N, B], dist [N], ok [N], overflow)`` with
      ``N = sum_k caps[k] (2 (K - k) + 1)``; ``amp`` includes ``1 / dist`` and air
      absorption.
    """
    walls = layout.walls
    imgs, seq, length, r_h = sset.imgs, sset.seq, sset.length, sset.r_h
    if sset.beam:
        valid = jax_ism.beam_visible(mic[:2], src[:2],
                                     jax_ism.BeamSet(imgs, seq, None, None, sset.gen_ok),
                                     walls, length)
        idx = jnp.arange(seq.shape[0], dtype=jnp.int32)
        overflow = sset.overflow
    else:
        idx, valid, overflow = jax_ism.visible_candidates(mic[:2], src[:2], imgs, sset.gen_ok,
                                                          walls, seq, length, cfg.caps)
        overflow = overflow | sset.overflow
    z_all, nf_all, nc_all = jax_ism.vertical_images(src[2], layout.height, cfg.order)  # [V]
    r_floor = jnp.sqrt(1.0 - layout.floor_alpha)
    r_ceil = jnp.sqrt(1.0 - layout.ceil_alpha)
    if cfg.hybrid:
        r_floor = r_floor * jnp.where(jnp.max(layout.floor_scatter) > 0,
                                      jnp.sqrt(1.0 - layout.floor_scatter), 1.0)
        r_ceil = r_ceil * jnp.where(jnp.max(layout.ceil_scatter) > 0,
                                    jnp.sqrt(1.0 - layout.ceil_scatter), 1.0)
    r_v_all = r_floor[None] ** nf_all[:, None] * r_ceil[None] ** nc_all[:, None]  # [V, B]
    out = ([], [], [], [], [])
    start = 0
    for k, cap in enumerate(cfg.caps):
        n_v = 2 * (cfg.order - k) + 1  # vertical images with order <= K - k
        ix = idx[start : start + cap]
        ok = jnp.broadcast_to(valid[start : start + cap, None], (cap, n_v))
        start += cap
        z, r_v = z_all[:n_v], r_v_all[:n_v]
        img_xy = imgs[-1][ix]  # [cap, 2]
        dv = img_xy - mic[:2]
        dxy = dv[:, 0] ** 2 + dv[:, 1] ** 2  # not a length-2 reduce: slow on CPU
        dist = jnp.sqrt(dxy[:, None] + (z[None, :] - mic[2]) ** 2)  # [cap, n_v]
        dist = jnp.where(ok, dist, 1.0)
        amp = r_h[ix][:, None, :] * r_v[None] / dist[..., None]
        amp = amp * jnp.exp(-0.5 * layout.air * dist[..., None])
        amp = jnp.where(ok[..., None], amp, 0.0)
        pos = jnp.concatenate([jnp.broadcast_to(img_xy[:, None, :], (cap, n_v, 2)),
                               jnp.broadcast_to(z[None, :, None], (cap, n_v, 1))], axis=-1)
        order = k + nf_all[None, :n_v] + nc_all[None, :n_v] + jnp.zeros((cap, 1), jnp.int32)
        for lst, v in zip(out, (pos.reshape(-1, 3), order.reshape(-1),
                                amp.reshape(-1, amp.shape[-1]), dist.reshape(-1),
                                ok.reshape(-1)), strict=True):
            lst.append(v)
    pos, order, amp, dist, ok = (jnp.concatenate(v) for v in out)
    return pos, order, amp, dist, ok, overflow


def early(layout: Layout, mic, src, cfg: RenderConfig, sset):
    """Early-part band trains ``[n_early, B]``, the longest arrival (s) and the overflow flag."""
    _, _, amp, dist, ok, overflow = images(layout, mic, src, cfg, sset)
    tau = jnp.where(ok, dist / cfg.c + DELAY / cfg.fs, 0.0)
    t_max = jnp.max(tau)
    if cfg.n_arrivals is not None:
        idx, valid, ovf = jax_ism.compact(ok, cfg.n_arrivals)
        tau = jnp.where(valid, tau[idx], 0.0)
        amp = jnp.where(valid[:, None], amp[idx], 0.0)
        overflow = overflow | ovf
    n_early = cfg.n_early or cfg.n_taps
    if n_early < cfg.n_taps:
        overflow = overflow | (t_max * cfg.fs + DELAY + 2 >= n_early)
    trains = jax_synth.build_trains(tau, amp, n_early, cfg.fs, cfg.exact_sinc)
    return trains, t_max, overflow


def visible_images(layout: Layout, mic, src, cfg: RenderConfig):
    """The visible image sources of one (mic, source) pair (jittable; for checks and plots).

    Args:
      layout: :class:`Layout`; mic, src: ``[3]`` metres; cfg: :class:`RenderConfig`.

    Returns:
      ``(pos [N, 3] metres, order [N] int, amp [N, B], ok [N] bool, overflow)``;
      only entries with ``ok`` are images.
    """
    sset = source_set(layout, src, cfg, mic[None], sequence_table(layout, cfg))
    pos, order, amp, _, ok, overflow = images(layout, mic, src, cfg, sset)
    return pos, order, amp, ok, overflow


def sequence_table(layout: Layout, cfg: RenderConfig):
    """``(seq, length, r_h)`` of the full sequence table (None with beam tracing)."""
    if cfg.src_caps is not None:
        return None
    seq, length = jax_ism.sequence_table(cfg.n_walls, cfg.order)
    return seq, length, wall_reflection(layout, cfg, seq, length)


def wall_reflection(layout: Layout, cfg: RenderConfig, seq, length):
    """Per-candidate horizontal reflection amplitude ``[C, B]``."""
    r = jnp.sqrt(1.0 - layout.wall_alpha)
    if cfg.hybrid:
        scat = layout.wall_scatter
        r = r * jnp.where(jnp.max(scat, axis=-1, keepdims=True) > 0, jnp.sqrt(1.0 - scat), 1.0)
    out = jnp.ones((seq.shape[0], r.shape[-1]), r.dtype)
    for level in range(cfg.order):
        w = jnp.maximum(seq[:, level], 0)
        out = out * jnp.where(jnp.asarray(length > level)[:, None], r[w], 1.0)
    return out


def band_centers(cfg: RenderConfig):
    """Band centres (Hz) of ``cfg``: the octave centres, or 1 kHz for one flat band."""
    if cfg.n_bands == 1:
        return np.array([1000.0])
    return jax_synth.octave_centers(cfg.fs)[: cfg.n_bands]


def diffracted(layout: Layout, mic, src, cfg: RenderConfig, dcorner):
    """Geodesic (around-corner) path: 3-D length (m), direct flag, and its train ``[T, B]``."""
    length2, direct, _ = jax_paths.geodesic(src[:2], mic[:2], layout.walls, dcorner)
    dz2 = (src[2] - mic[2]) ** 2
    length = jnp.sqrt(length2**2 + dz2)
    if not cfg.diffraction:
        return length, direct, None
    straight = jnp.linalg.norm(src - mic)
    gain = jax_paths.maekawa_gain(length - straight, jnp.asarray(band_centers(cfg),
                                                                 length.dtype), cfg.c)
    amp = gain / length * jnp.exp(-0.5 * layout.air * length)
    amp = jnp.where(direct, 0.0, amp)
    tau = length / cfg.c + DELAY / cfg.fs
    train = jax_synth.build_trains(tau[None], amp[None], cfg.n_early or cfg.n_taps, cfg.fs,
                                   cfg.exact_sinc)
    return length, direct, train
