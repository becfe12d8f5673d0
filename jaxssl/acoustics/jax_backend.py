"""JAX acoustic backend: 2.5-D image sources with visibility plus a diffuse tail.

``render`` takes the same arguments as pyroomacoustics' renderer
(:func:`jaxssl.acoustics.pyroom.render_pyroomacoustics`) and returns RIRs with the same
conventions (amplitude ``1 / d`` per path, every arrival delayed by 40
samples, pyroomacoustics' 10 Hz high-pass, length policy of
pyroomacoustics). Inside, everything is a jittable kernel on one layout
(:func:`render_layout`) that ``jax.vmap`` batches over layouts
(:func:`render_layouts`). This module is the backend's public face; its parts:
:mod:`.jax_layout` (arrays of a layout), :mod:`.jax_config` (static config and the
buffer :class:`Capacity`), :mod:`.jax_early` (image sources), :mod:`.jax_tail` (tail
models), :mod:`.jax_decay` (decay physics), :mod:`.jax_synth` (signal parts),
:mod:`.jax_kernel` (one layout's RIRs) and :mod:`.jax_driver` (settings, capacity
retries, length policy). Settings: :class:`jaxssl.scene.JaxOptions`.

* early part: exact image sources up to order ``K`` of the extruded polygon
  (horizontal wall sequences with visibility, :mod:`.jax_ism`, times the
  analytic floor/ceiling images), per-octave-band reflection coefficients
  ``sqrt(1 - alpha)``, air absorption, pyroomacoustics' windowed-sinc
  fractional delays and Antoni octave-band filters (:mod:`.jax_synth`).
  Candidates come from beam tracing per source, order by order with a
  fixed number of slots per order (:func:`jax_ism.beam_sources`), then the
  beams that reach the mic array's disc (:func:`jax_ism.beam_subset`); only
  those few get the exact per-mic hit and obstruction tests (exact: the
  beams are supersets of what any receiver sees). Slot counts have
  defaults (:func:`default_caps`); overflow is flagged, never silent, and
  the driver then grows the :class:`Capacity` with counting passes;
* late part (``settings.ray_tracing``): a diffuse noise tail per octave
  band (synthesised by overlap-add of short random-phase frames,
  :func:`jax_synth.ola_noise`; the early part is band-filtered in its own
  short window ``n_early``), decaying as the direction average of the whole volume
  (default ``decay='directional'``: per direction the rate of its hits on the three axis
  groups plan x, plan y, floor + ceiling, :func:`jax_decay.directional_density`; or a single
  Fitzroy / Eyring exponential), diffuse-field (sinc) coherence between mics,
  level from the diffuse energy density, joined to the early part by the
  expected fraction of paths with more than ``K`` reflections
  (:func:`jax_decay.tail_envelope`), and gated so that no late sound arrives
  before the shortest path around the walls (:mod:`.jax_paths`). Without
  ``rooms`` this is a single-volume model (the whole plan's decay and
  level); with ``rooms`` (:mod:`.jax_rooms`) the energy density follows the
  coupled-room balance of the plan's rooms through their doors, from the
  source's room to the array's room (lower level and a double-slope decay
  behind a door; with ``'directional'`` one coupled system per direction of travel,
  averaged, :func:`jax_rooms.directional_modes`); ``decay='2.5d'`` (an option) instead sums
  the floor/ceiling images exactly and keeps only the plan directions resolved
  (:func:`jax_decay.layered_density`, :func:`jax_rooms.plane_modes`);
* optional door diffraction (``diffraction=True``): pairs without a direct
  path get the around-the-jamb path with Maekawa's attenuation
  (:mod:`.jax_paths`), so their first arrival comes from the door with the
  right delay (pyroomacoustics has no diffraction; off by default).

Materials are read with ``pyroom.to_pra_material`` (the same interpretation
as the pyroomacoustics backend) and resampled to octave bands as
pyroomacoustics does.

References: J. B. Allen, D. A. Berkley, "Image method for efficiently
simulating small-room acoustics", JASA 65(4), 1979; J. Borish, JASA 75(6),
1984; R. Scheibler et al., "Pyroomacoustics", ICASSP 2018; C. F. Eyring,
JASA 1, 1930; H. Kuttruff, "Room Acoustics", 2009.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxssl.acoustics.jax_config import (
    C_SOUND,
    Capacity,
    RenderConfig,
    allocate_capacity,
    default_caps,
    grow_capacity,
    make_config,
    suggest_caps,
    suggest_src_caps,
)
from jaxssl.acoustics.jax_driver import render, render_layouts
from jaxssl.acoustics.jax_early import visible_images
from jaxssl.acoustics.jax_kernel import render_layout
from jaxssl.acoustics.jax_layout import Layout, as_arrays, prepare_layout, stack_layouts
from jaxssl.acoustics.jax_tail import LAYERED_MIN_HEIGHT, room_stats, tail_model
from jaxssl.acoustics.settings import tail_decay
from jaxssl.scene.spec import DecayModel, JaxOptions

__all__ = [
    "Layout",
    "RenderConfig",
    "Capacity",
    "make_config",
    "allocate_capacity",
    "grow_capacity",
    "prepare_layout",
    "stack_layouts",
    "render_layout",
    "as_arrays",
    "default_caps",
    "visible_images",
    "suggest_caps",
    "suggest_src_caps",
    "render",
    "render_layouts",
    "room_stats",
    "tail_model",
    "t30",
    "C_SOUND",
    "VERSION",
    "DECAYS",
    "DEFAULT_DECAY",
    "LAYERED",
    "LAYERED_MIN_HEIGHT",
    "tail_decay",
]

#: Version of this backend's output (part of RIR / bank cache keys): bump when RIRs change.
#: 2: beam tracing + overlap-add tail; coupled-room tail with ``rooms``.
#: 3: default tail decay ``'directional'`` (also with ``rooms``); alpha clipped to 0.999
#: in the directional rates.
VERSION = "jax-3"

#: The 2.5-D tail (``decay='2.5d'``): exact floor/ceiling images times the in-plane
#: direction-resolved (coupled) rooms, :func:`jax_decay.layered_density`. Not the default.
LAYERED = DecayModel.LAYERED
#: Tail decay models (``AcousticsSpec.jax_decay``) and the default.
DECAYS = tuple(DecayModel)
DEFAULT_DECAY = JaxOptions().decay


# ----------------------------------------------------------------------------- metrics

def t30(rir, fs: float, *, soft: float = 0.5):
    """Reverberation time from the Schroeder decay, fitted between -5 and -35 dB (differentiable).

    The line is a least-squares fit of the energy decay curve (dB) with
    smooth weights (logistic, width ``soft`` dB) selecting -5 ... -35 dB, so
    gradients flow through the selection.

    Args:
      rir: ``[..., n]`` impulse responses.
      fs: sample rate.

    Returns:
      ``[...]`` seconds, ``-60 / slope``.

    References: M. R. Schroeder, "New method of measuring reverberation
    time", JASA 37, 1965; ISO 3382-1.
    """
    e = jnp.cumsum((rir**2)[..., ::-1], axis=-1)[..., ::-1]
    edc = 10.0 * jnp.log10(e / e[..., :1] + 1e-30)
    w = jax.nn.sigmoid((-5.0 - edc) / soft) * jax.nn.sigmoid((edc + 35.0) / soft)
    t = jnp.arange(rir.shape[-1]) / fs
    sw = jnp.sum(w, axis=-1)
    mt = jnp.sum(w * t, axis=-1) / sw
    my = jnp.sum(w * edc, axis=-1) / sw
    slope = jnp.sum(w * (t - mt) * (edc - my), axis=-1) / jnp.sum(w * (t - mt) ** 2, axis=-1)
    return -60.0 / slope
