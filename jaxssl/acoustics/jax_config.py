"""Static configuration of the JAX kernel: :class:`RenderConfig` and its :class:`Capacity`.

The kernel works on fixed-size buffers (candidate slots per reflection order, the early
window, the arrivals kept per pair), as jax-md's neighbour lists do: a
:class:`Capacity` is *allocated* from defaults or counting passes
(:func:`allocate_capacity`), the kernel reports an overflow flag instead of failing inside
``jit``, and on overflow the capacity is *updated* (:func:`grow_capacity`) and the call
repeated. A capacity never changes the RIRs, only the buffers they are computed in.

References: S. S. Schoenholz, E. D. Cubuk, "JAX MD: A framework for differentiable
physics", NeurIPS 2020 (neighbour lists with a capacity and an overflow flag).
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.acoustics import jax_ism, jax_synth
from jaxssl.scene.spec import JaxOptions

if TYPE_CHECKING:
    from jaxssl.acoustics.jax_layout import Layout

__all__ = ["C_SOUND", "DELAY", "Capacity", "RenderConfig", "make_config", "default_caps",
           "allocate_capacity", "grow_capacity", "suggest_caps", "suggest_src_caps",
           "DEFAULT_ARRIVALS", "DEFAULT_SRC_CAPS", "DEFAULT_CAPS"]

#: Speed of sound (m/s), pyroomacoustics' default.
C_SOUND = 343.0
#: Samples by which every arrival is delayed (centre of the fractional-delay filter).
DELAY = (jax_synth.FDL - 1) // 2

#: Default visible 3-D arrivals per (mic, source) pair with beam tracing (measured maximum
#: on random homes at order 3: 46 over seeds 0-39 x 13 spots x 16 mics; overflow doubles it).
DEFAULT_ARRIVALS = 64
#: Default beam-tracing slots per order 2, 3, ... (orders 0 and 1 always hold 1 and W):
#: measured maxima on random homes (44-52 walls, order 3) are ~200 and ~800.
DEFAULT_SRC_CAPS = (512, 2048, 4096, 8192)
#: Default slots per order 1, 2, 3, ... of the beams reaching the array (measured maxima
#: on random homes ~8, ~24, ~64).
DEFAULT_CAPS = (32, 64, 128, 256, 512)


class Capacity(NamedTuple):
    """Requested buffer sizes of the kernel (static; :func:`make_config` clips them).

    Attributes:
      caps: slots per horizontal order (``K + 1`` ints, or one int for all) for the
        candidates reaching the receivers.
      src_caps: beam-tracing slots per horizontal order (None: no beam tracing, every
        candidate of the full sequence table goes to the per-receiver tests).
      n_early: samples of the early (image-source) window (None: the default).
      n_arrivals: visible 3-D arrivals kept per (mic, source) pair (None: the default).
    """

    caps: tuple | int
    src_caps: tuple | None = None
    n_early: int | None = None
    n_arrivals: int | None = None


class RenderConfig(NamedTuple):
    """Static settings of :func:`jaxssl.acoustics.jax_kernel.render_layout` (hashable).

    Attributes:
      fs, order, n_walls, n_bands, n_taps: sample rate (Hz), image-source order, padded
        wall count, octave bands, RIR length (samples).
      capacity: the effective (clipped) :class:`Capacity`.
      tail: synthesise the diffuse tail; hybrid: scale image sources by
        ``sqrt(1 - scattering)`` as pyroomacoustics' hybrid simulator does;
        highpass: pyroomacoustics' 10 Hz RIR high-pass.
      c: speed of sound (m/s); exact_sinc: exact fractional-delay sinc instead of the table;
      tail_frame: overlap-add frame of the tail synthesis (0: full-length reference);
      pra_level: '2.5d' with pyroomacoustics' tail-synthesis gain.
      options: the :class:`jaxssl.scene.JaxOptions` (decay model, diffraction, pra_hybrid,
        door_coupling, tail_coherence), also readable as attributes of the config.
    """

    fs: int
    order: int
    n_walls: int
    n_bands: int
    n_taps: int
    capacity: Capacity
    tail: bool
    hybrid: bool
    highpass: bool
    c: float = C_SOUND
    exact_sinc: bool = False
    tail_frame: int = 0
    pra_level: bool = True
    options: JaxOptions = JaxOptions()

    caps = property(lambda self: self.capacity.caps, doc="Slots per order (effective).")
    src_caps = property(lambda self: self.capacity.src_caps, doc="Beam-tracing slots.")
    n_early = property(lambda self: self.capacity.n_early, doc="Early window (samples).")
    n_arrivals = property(lambda self: self.capacity.n_arrivals, doc="Arrivals per pair.")
    decay = property(lambda self: self.options.decay, doc="Tail decay model.")
    diffraction = property(lambda self: self.options.diffraction, doc="Door diffraction.")
    pra_hybrid = property(lambda self: self.options.pra_hybrid, doc="pyroomacoustics' "
                          "hybrid bookkeeping of the tail.")
    door_coupling = property(lambda self: self.options.door_coupling, doc="Door views.")
    tail_coherence = property(lambda self: self.options.tail_coherence,
                              doc="Inter-mic coherence of the tail.")


def make_config(*, fs, order=3, n_walls, n_bands, n_taps, caps=256, tail=True, highpass=True,
                hybrid=None, c=C_SOUND, diffraction=False, decay=None,
                exact_sinc=False, src_caps=None, n_early=None, n_arrivals=None,
                tail_frame=None, pra_level=True, pra_hybrid=False,
                door_coupling=False, tail_coherence=None, options=None) -> RenderConfig:
    """A :class:`RenderConfig`.

    ``caps``: slots per horizontal order for candidate images passing the hit
    test (an int for all orders, or ``K + 1`` ints; clipped to the number of
    candidates). ``hybrid`` defaults to ``tail``: pyroomacoustics scales the
    image sources by ``sqrt(1 - scattering)`` in its hybrid simulator.
    ``diffraction``: add the around-corner path of occluded pairs
    (:mod:`.jax_paths`). ``decay``: tail decay model, ``'directional'`` (default: the
    direction-averaged, non-exponential :func:`jax_synth.directional_density`, which
    follows image sources in rooms with an absorbing ceiling where Fitzroy's single
    exponential is 4-8 dB too loud at 25-200 ms; with ``rooms``: direction-resolved
    coupled rooms, :func:`jax_rooms.directional_modes`), or ``'fitzroy'`` / ``'eyring'``
    (single exponentials, :func:`jax_synth.decay_rates`; per room with ``rooms``).
    ``'2.5d'``: the floor/ceiling reflections summed image by image (2.5-D plans: vertical
    walls, one floor and ceiling) times the in-plane direction-resolved response of the plan
    (one volume) or of its coupled rooms (:func:`jax_synth.layered_density`,
    :func:`jax_rooms.plane_modes`); the rendered orders are left out image by image;
    with ``pra_level`` (default) its energy carries pyroomacoustics' tail-synthesis gain
    (:func:`jax_synth.pra_sequence_gain`: +1.3 dB at 16 kHz), off for the plain physics.
    ``pra_hybrid`` (opt-in, any decay): the tail follows pyroomacoustics 0.10.1's hybrid
    bookkeeping instead of leaving out exactly the rendered orders: (a) its ray tracer logs
    a specular ray from its ``K``-th reflection on (``libroom_src/room.cpp``
    ``Room::simul_ray``: only ``specular_counter < ism_order`` is skipped), so order ``K``
    is in both parts and the tail counts paths with ``>= K`` reflections (Poisson weight
    ``P(N > K - 1)``; '2.5d': ``order = K - 1``); (b) its synthesis gain
    :func:`jax_synth.pra_sequence_gain` evaluated at its own rate argument ``t + t0``
    (``simulation/rt.py`` ``poisson_sequence``; ``t0`` = source to array centre / c),
    for every decay (with '2.5d' it replaces ``pra_level``'s gain at ``t``). Not modelled:
    its diffuse rain adds ``scattering x`` the energy of each wall hit without removing it
    from the specular ray (``Room::scat_ray``), a few tenths of a dB at these scatterings.
    ``door_coupling`` (opt-in; coupled rooms only, no effect without ``rooms``): the
    receiver also hears the rooms it sees through the doors, and the source emits part of
    its energy straight into the rooms it sees: per band the room weights of
    :func:`jax_rooms.door_views` (the doors' solid angles, with their floor/ceiling images,
    over ``4 pi``; '2.5d': their plan angles over ``2 pi``) at the array centre and at the
    source, ``E = sum_ij w_rcv[i] G_ij w_src[j]`` instead of ``G_RS`` (reciprocal). A
    line-of-sight pair through a door (source in a room, array in the hallway) then gets
    the source room's reverberation through the aperture from the start, instead of only
    what has leaked into the array room's diffuse field.
    ``options``: a :class:`jaxssl.scene.JaxOptions` instead of ``diffraction``, ``decay``,
    ``pra_hybrid``, ``door_coupling`` and ``tail_coherence`` (their defaults come from it).
    ``tail_coherence``: ``'diffuse'`` (default) gives the tail noise the diffuse-field
    coherence ``sinc(k d_ij)`` between mics (:func:`jax_synth.coherence_mixing`);
    ``'independent'`` draws it independently per mic, as pyroomacoustics 0.10.1 does
    (``room.py`` ``compute_rir`` synthesises every (mic, source) tail with its own
    ``simulation/rt.py`` sequence): same envelopes, no inter-mic coherence.
    ``exact_sinc``: evaluate the
    fractional-delay sinc exactly instead of from pyroomacoustics' table (values
    differ by ~1e-3 of a tap; gradients are the exact sinc's either way).
    ``src_caps``: slots per horizontal order of the per-source candidate set
    after the receiver-independent beam test (None: every candidate goes to
    the per-receiver tests).
    ``n_early``: samples of the early (image-source) window, band-filtered on its own
    (default: ``n_taps`` without tail, else 128 ms rounded up to a power of two);
    arrivals past it set the overflow flag. ``n_arrivals``: visible 3-D arrivals kept
    per (mic, source) pair before the fractional-delay pulses are built (None: all
    slots). ``tail_frame``: frame length of the overlap-add tail synthesis
    (:func:`jax_synth.ola_noise`; default 512 at 16 kHz, scaled with ``fs``; 0: per-band
    noise filtered at full length, the slow reference).
    """
    if options is None:
        options = JaxOptions().updated(decay=decay, diffraction=diffraction,
                                       pra_hybrid=pra_hybrid, door_coupling=door_coupling,
                                       tail_coherence=tail_coherence)
    _, length = jax_ism.sequence_table(int(n_walls), int(order))
    n_per = [b - a for a, b in jax_ism.order_ranges(length)]
    if isinstance(caps, int):
        caps = (caps,) * len(n_per)
    if len(caps) != len(n_per):
        raise ValueError(f"caps: need {len(n_per)} values (orders 0..{order}), got {len(caps)}")
    caps = tuple(max(1, min(int(c_), n)) for c_, n in zip(caps, n_per, strict=True))
    if src_caps is not None:
        if isinstance(src_caps, int):
            src_caps = (src_caps,) * len(n_per)
        src_caps = tuple(max(1, min(int(c_), n)) for c_, n in zip(src_caps, n_per, strict=True))
        caps = tuple(min(a, b) for a, b in zip(caps, src_caps, strict=True))
    n_taps = int(n_taps)
    if n_early is None:
        n_early = n_taps if not tail else 2 ** math.ceil(math.log2(0.128 * fs))
    n_early = max(min(int(n_early), n_taps), 1)
    if n_arrivals is None and src_caps is not None:
        n_arrivals = DEFAULT_ARRIVALS
    if tail_frame is None:
        tail_frame = 2 ** round(math.log2(512 * fs / 16000))
    capacity = Capacity(caps, src_caps, n_early, None if n_arrivals is None else int(n_arrivals))
    return RenderConfig(int(fs), int(order), int(n_walls), int(n_bands), n_taps, capacity,
                        bool(tail), bool(tail if hybrid is None else hybrid), bool(highpass),
                        float(c), bool(exact_sinc), int(tail_frame), bool(pra_level), options)


def allocate_capacity(arr: Layout, mic_xyz, src_xyz, *, n_walls: int, order: int,
                      prune: bool = True, caps=None) -> Capacity:
    """The first :class:`Capacity` of a render (jax-md's ``allocate``).

    With ``prune`` (beam tracing): the defaults :func:`default_caps`, no sizing pass
    (``caps`` overrides the per-receiver slots). Without: every candidate goes to the
    per-receiver tests and ``caps`` defaults to the hit-test survivors counted over the
    full sequence table (powers of two).

    Args:
      arr: :class:`Layout` of JAX arrays (or stacked layouts); mic_xyz ``[M, 3]``;
        src_xyz ``[S, 3]`` (with a leading layout axis when stacked).
    """
    if prune:
        src_caps, caps0 = default_caps(n_walls, order)
        return Capacity(caps0 if caps is None else caps, src_caps)
    if caps is None:
        caps = _pow2(_full_hit_counts(arr, mic_xyz, src_xyz, n_walls, order))
    return Capacity(caps)


def grow_capacity(capacity: Capacity, cfg: RenderConfig, arr: Layout, mic_xyz, src_xyz) -> Capacity:
    """The :class:`Capacity` after an overflow of ``cfg`` (jax-md's re-``allocate``).

    The early window and the arrivals per pair double; with beam tracing the counting
    passes size the slots (:func:`suggest_src_caps`, :func:`suggest_caps`; they only grow),
    without it the slots double.

    Args:
      capacity: the requested capacity of the call that overflowed; cfg: its config.
      arr, mic_xyz, src_xyz: as :func:`allocate_capacity`.
    """
    n_arr = None if cfg.n_arrivals is None else 2 * cfg.n_arrivals
    n_early = 2 * cfg.n_early
    n_walls, order = cfg.n_walls, cfg.order
    src_caps = capacity.src_caps
    if src_caps is None:
        return Capacity(tuple(2 * c for c in cfg.caps), None, n_early, n_arr)
    src_caps = tuple(max(a, b) for a, b in zip(
        src_caps, suggest_src_caps(arr, src_xyz, n_walls=n_walls, order=order), strict=True))
    caps = tuple(max(a, b) for a, b in zip(cfg.caps, suggest_caps(
        arr, mic_xyz, src_xyz, n_walls=n_walls, order=order, src_caps=src_caps), strict=True))
    return Capacity(caps, src_caps, n_early, n_arr)


def _count_caps(n_walls: int, order: int) -> tuple:
    """Slots per order of the sizing pass's beam tracing: every survivor up to order K - 1."""
    caps, n = [1], 1
    for k in range(1, order + 1):
        n = n * (n_walls if k == 1 else n_walls - 1)
        caps.append(min(n, 1 << 15))
    return tuple(caps)


@functools.lru_cache(maxsize=16)
def _src_count_fn(n_walls: int, order: int):
    caps = _count_caps(n_walls, order)

    def count(walls, src_xyz):
        return jnp.max(jax.vmap(lambda s: jax_ism.beam_sources(s[:2], walls, order, caps,
                                                               counts_only=True))(src_xyz),
                       axis=0)

    return jax.jit(count)


@functools.lru_cache(maxsize=16)
def _count_fn(n_walls: int, order: int, src_caps):
    bcaps = ((1, n_walls) + tuple(src_caps[2:]))[: order + 1]

    def count(walls, mic_xyz, src_xyz):
        centre, radius = jax_ism.array_disc(mic_xyz)

        def per_source(s):
            bset, _ = jax_ism.beam_sources(s[:2], walls, order, bcaps)
            return jax_ism.beam_subset(bset, walls, bcaps, centre, radius, bcaps,
                                       counts_only=True)

        return jnp.max(jax.vmap(per_source)(src_xyz), axis=0).astype(jnp.int32)

    return jax.jit(count)


def _full_hit_counts(arr, mic_j, src_j, n_walls, order):
    """Hit-test survivors per order over the full sequence table (``prune=False`` sizing)."""
    seq, length = jax_ism.sequence_table(n_walls, order)

    def per_source(s):
        return jnp.max(jax.vmap(lambda m: jax_ism.hit_counts(m[:2], s[:2], arr.walls, seq,
                                                             length))(mic_j), axis=0)

    return np.asarray(jnp.max(jax.lax.map(per_source, src_j), axis=0))


def _pow2(counts):
    return tuple(int(2 ** math.ceil(math.log2(max(int(c_), 1)))) for c_ in np.asarray(counts))


def _over_layouts(fn, layout, *args):
    if layout.walls.a.ndim == 3:
        n = layout.walls.a.shape[0]
        args = [jnp.broadcast_to(a, (n,) + a.shape[-2:]) for a in args]
        return jax.vmap(fn)(layout.walls, *args).max(axis=0)
    return fn(layout.walls, *args)


def default_caps(n_walls: int, order: int) -> tuple[tuple, tuple]:
    """``(src_caps, caps)`` used by :func:`render` before any overflow (no sizing pass)."""
    src = (1, int(n_walls)) + tuple(DEFAULT_SRC_CAPS[k - 2] if k - 2 < len(DEFAULT_SRC_CAPS)
                                    else DEFAULT_SRC_CAPS[-1] for k in range(2, order + 1))
    arr = (1,) + tuple(DEFAULT_CAPS[min(k - 1, len(DEFAULT_CAPS) - 1)]
                       for k in range(1, order + 1))
    return src[: order + 1], arr


def suggest_src_caps(layout: Layout, src_xyz, *, n_walls: int, order: int) -> tuple:
    """Beam-tracing slots per horizontal order (powers of two) holding every survivor.

    Args:
      layout: :class:`Layout` (or stacked layouts: the maximum over them).
      src_xyz: ``[S, 3]`` (or ``[L, S, 3]``).
    """
    counts = _over_layouts(_src_count_fn(int(n_walls), int(order)), layout, src_xyz)
    return ((1, int(n_walls)) + _pow2(counts)[2:])[: int(order) + 1]


def suggest_caps(layout: Layout, mic_xyz, src_xyz, *, n_walls: int, order: int,
                 src_caps=None) -> tuple:
    """Slots per horizontal order for the beams that reach the mic array (powers of two).

    Args:
      layout: :class:`Layout` (or stacked layouts: the maximum over them).
      mic_xyz: ``[M, 3]`` (or ``[L, M, 3]``); src_xyz: ``[S, 3]`` (or ``[L, S, 3]``).
      n_walls, order: as in :class:`RenderConfig`.
      src_caps: the beam-tracing slots (default :func:`suggest_src_caps`).
    """
    if src_caps is None:
        src_caps = suggest_src_caps(layout, src_xyz, n_walls=n_walls, order=order)
    fn = _count_fn(int(n_walls), int(order), tuple(int(c) for c in src_caps))
    return _pow2(_over_layouts(fn, layout, mic_xyz, src_xyz))
