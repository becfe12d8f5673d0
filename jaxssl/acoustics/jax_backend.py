"""JAX acoustic backend: 2.5-D image sources with visibility plus a diffuse tail.

``render`` takes the same arguments as pyroomacoustics' ``render_polygon``
(:mod:`jaxssl.acoustics.pyroom`) and returns RIRs with the same
conventions (amplitude ``1 / d`` per path, every arrival delayed by 40
samples, pyroomacoustics' 10 Hz high-pass, length policy of
``render_polygon``). Inside, everything is a jittable kernel on one layout
(:func:`render_layout`) that ``jax.vmap`` batches over layouts:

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
  :func:`render` then re-sizes with counting passes;
* late part (``settings.ray_tracing``): a diffuse noise tail per octave
  band (synthesised by overlap-add of short random-phase frames,
  :func:`jax_synth.ola_noise`; the early part is band-filtered in its own
  short window ``n_early``), decaying as the direction average of the whole volume
  (default ``decay='directional'``: per direction the rate of its hits on the three axis
  groups plan x, plan y, floor + ceiling, :func:`jax_synth.directional_density`; or a single
  Fitzroy / Eyring exponential), diffuse-field (sinc) coherence between mics,
  level from the diffuse energy density, joined to the early part by the
  expected fraction of paths with more than ``K`` reflections
  (:func:`jax_synth.tail_envelope`), and gated so that no late sound arrives
  before the shortest path around the walls (:mod:`.jax_paths`). Without
  ``rooms`` this is a single-volume model (the whole plan's decay and
  level); with ``rooms`` (:mod:`.jax_rooms`) the energy density follows the
  coupled-room balance of the plan's rooms through their doors, from the
  source's room to the array's room (lower level and a double-slope decay
  behind a door; with ``'directional'`` one coupled system per direction of travel,
  averaged, :func:`jax_rooms.directional_modes`); ``decay='2.5d'`` (an option) instead sums
  the floor/ceiling images exactly and keeps only the plan directions resolved
  (:func:`jax_synth.layered_density`, :func:`jax_rooms.plane_modes`);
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

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl._checks import check_array, check_finite, check_positive
from jaxssl.acoustics import jax_ism, jax_paths, jax_rooms, jax_synth
from jaxssl.scene.spec import JAX_DECAYS

__all__ = [
    "Layout",
    "RenderConfig",
    "make_config",
    "prepare_layout",
    "stack_layouts",
    "render_layout",
    "as_arrays",
    "default_caps",
    "visible_images",
    "suggest_caps",
    "suggest_src_caps",
    "render",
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
#: direction-resolved (coupled) rooms, :func:`jax_synth.layered_density`. Not the default.
LAYERED = "2.5d"
#: Tail decay models (``AcousticsSpec.jax_decay``) and the default.
DECAYS = tuple(JAX_DECAYS) + tuple(d for d in (LAYERED,) if d not in JAX_DECAYS)
DEFAULT_DECAY = JAX_DECAYS[0]
#: Lowest ceiling (m) for which ``'2.5d'`` sums every floor/ceiling image inside the RIR
#: (the image count is static: ``c n_taps / (fs LAYERED_MIN_HEIGHT)`` orders).
LAYERED_MIN_HEIGHT = 2.0

#: Speed of sound (m/s), pyroomacoustics' default.
C_SOUND = 343.0
_DELAY = (jax_synth.FDL - 1) // 2


class Layout(NamedTuple):
    """One room layout as arrays (stackable along a leading axis for ``vmap``).

    Attributes:
      walls: :class:`jax_ism.Walls` padded to ``W`` walls.
      height: ceiling height (m).
      wall_alpha, wall_scatter: ``[W, B]`` energy absorption / scattering.
      floor_alpha, ceil_alpha, floor_scatter, ceil_scatter: ``[B]``.
      air: ``[B]`` air energy absorption (1/m), zeros when disabled.
      area: floor area (m^2); perimeter: total wall length (m).
      rooms: optional :class:`jax_rooms.Rooms`: the tail then follows the coupled-room
        model (source room -> array room through the doors) instead of one volume.
    """

    walls: jax_ism.Walls
    height: jax.Array
    wall_alpha: jax.Array
    wall_scatter: jax.Array
    floor_alpha: jax.Array
    ceil_alpha: jax.Array
    floor_scatter: jax.Array
    ceil_scatter: jax.Array
    air: jax.Array
    area: jax.Array
    perimeter: jax.Array
    rooms: jax_rooms.Rooms | None = None


class RenderConfig(NamedTuple):
    """Static settings of :func:`render_layout` (hashable)."""

    fs: int
    order: int
    n_walls: int
    n_bands: int
    n_taps: int
    caps: tuple
    tail: bool
    hybrid: bool
    highpass: bool
    c: float = C_SOUND
    diffraction: bool = False
    decay: str = DEFAULT_DECAY
    exact_sinc: bool = False
    src_caps: tuple | None = None
    n_early: int | None = None
    n_arrivals: int | None = None
    tail_frame: int = 0
    pra_level: bool = True
    pra_hybrid: bool = False
    door_coupling: bool = False
    tail_coherence: str = "diffuse"


def make_config(*, fs, order=3, n_walls, n_bands, n_taps, caps=256, tail=True, highpass=True,
                hybrid=None, c=C_SOUND, diffraction=False, decay=DEFAULT_DECAY,
                exact_sinc=False, src_caps=None, n_early=None, n_arrivals=None,
                tail_frame=None, pra_level=True, pra_hybrid=False,
                door_coupling=False, tail_coherence="diffuse") -> RenderConfig:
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
    if decay not in DECAYS:
        raise ValueError(f"decay: expected one of {list(DECAYS)}, got {decay!r}")
    from jaxssl.scene.spec import JAX_TAIL_COHERENCES

    if tail_coherence not in JAX_TAIL_COHERENCES:
        raise ValueError(f"tail_coherence: expected one of {list(JAX_TAIL_COHERENCES)}, "
                         f"got {tail_coherence!r}")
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
    return RenderConfig(int(fs), int(order), int(n_walls), int(n_bands), n_taps, caps,
                        bool(tail), bool(tail if hybrid is None else hybrid), bool(highpass),
                        float(c), bool(diffraction), str(decay), bool(exact_sinc), src_caps,
                        n_early, None if n_arrivals is None else int(n_arrivals),
                        int(tail_frame), bool(pra_level), bool(pra_hybrid),
                        bool(door_coupling), str(tail_coherence))


# ----------------------------------------------------------------------------- materials

def _material_bands(m, centers, name):
    """``(alpha [B], scatter [B], flat)`` of a material at the octave centres."""
    from jaxssl.acoustics.pyroom import to_pra_material

    pm = to_pra_material(m, name=name)
    ab = pm.energy_absorption
    sc = pm.scattering
    flat = len(ab["coeffs"]) == 1 and len(sc["coeffs"]) == 1
    alpha = jax_synth.band_values(ab["coeffs"], ab.get("center_freqs", centers), centers)
    scat = jax_synth.band_values(sc["coeffs"], sc.get("center_freqs", centers), centers)
    return alpha, scat, flat


def _resolve_materials(wall_materials, floor_material, ceiling_material, fs, air_absorption):
    centers = jax_synth.octave_centers(fs)
    mats = [_material_bands(m, centers, f"wall_materials[{i}]")
            for i, m in enumerate(wall_materials)]
    fl = _material_bands(floor_material, centers, "floor_material")
    ce = _material_bands(ceiling_material, centers, "ceiling_material")
    multi = air_absorption or not all(x[2] for x in mats + [fl, ce])
    if not multi:
        centers = centers[:1]
    nb = len(centers)
    wall_alpha = np.stack([m[0][:nb] for m in mats])
    wall_scatter = np.stack([m[1][:nb] for m in mats])
    if air_absorption:
        air = jax_synth.band_values(jax_synth.AIR_ABSORPTION_20C, jax_synth._AIR_CENTERS,
                                    centers)
    else:
        air = np.zeros(nb)
    return wall_alpha, wall_scatter, fl[0][:nb], fl[1][:nb], ce[0][:nb], ce[1][:nb], air


def _ccw(corners):
    c = np.asarray(corners, np.float64)
    x, y = c[:, 0], c[:, 1]
    area2 = np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    # pyroomacoustics reverses clockwise corners (keeping the material list as given)
    return (c[::-1].copy() if area2 <= 0 else c), abs(area2) / 2.0


def prepare_layout(corners, height, wall_materials, floor_material, ceiling_material, *, fs,
                   air_absorption=True, n_walls=None, n_bands=None, rooms=None) -> Layout:
    """A :class:`Layout` (NumPy arrays) from ``render``'s plan arguments.

    Args:
      corners: ``[k, 2]`` metres (clockwise corners are reversed, as
        pyroomacoustics does).
      height: ceiling height (m).
      wall_materials: ``k`` materials (anything ``pyroom.to_pra_material`` takes).
      floor_material, ceiling_material: materials.
      fs: sample rate (fixes the octave bands).
      air_absorption: include air absorption.
      n_walls: pad to this many walls (default ``k``).
      n_bands: force the band count (``1`` only allowed for flat materials
        without air absorption; default: 1 if so, else all octave bands).
      rooms: optional :class:`jax_rooms.Rooms` (``wall_room`` labels the edges of
        ``corners`` as given) for the coupled-room tail.
    """
    corners = check_array("corners", corners, ndim=2, shape=(None, 2), dtype_kind="fiu")
    check_finite("corners", corners)
    if corners.shape[0] < 3:
        raise ValueError(f"corners: need at least 3 corners, got {corners.shape[0]}")
    check_positive("height", height)
    if len(wall_materials) != corners.shape[0]:
        raise ValueError(f"wall_materials: one material per wall edge needed "
                         f"({corners.shape[0]}), got {len(wall_materials)}")
    c, area = _ccw(corners)
    wa, ws, fa, fsc, ca, csc, air = _resolve_materials(wall_materials, floor_material,
                                                       ceiling_material, fs, air_absorption)
    nb = wa.shape[1]
    if n_bands is not None and n_bands != nb:
        if nb != 1:
            raise ValueError(f"n_bands: materials need {nb} bands, got {n_bands}")
        wa, ws, fa, fsc, ca, csc, air = (np.repeat(v, n_bands, axis=-1)
                                         for v in (wa, ws, fa, fsc, ca, csc, air))
    walls = jax_ism.wall_segments(c, n_walls)
    k = c.shape[0]
    pad = walls.a.shape[0] - k
    wa = np.concatenate([wa, np.zeros((pad, wa.shape[1]))])
    ws = np.concatenate([ws, np.zeros((pad, ws.shape[1]))])
    perim = float(np.sum(np.linalg.norm(np.roll(c, -1, 0) - c, axis=1)))
    if rooms is not None:
        wr = np.asarray(rooms.wall_room)[:k]
        if len(wr) != k:
            raise ValueError(f"rooms: wall_room has {len(wr)} labels for {k} walls")
        if not np.array_equal(c, corners):  # reversed: edge i is the input's edge k - 2 - i
            wr = wr[(k - 2 - np.arange(k)) % k]
        rooms = rooms._replace(wall_room=np.concatenate([wr, np.full(pad, -1, np.int32)]))
    return Layout(walls, np.float64(height), wa, ws, fa, ca, fsc, csc, air, np.float64(area),
                  np.float64(perim), rooms)


def as_arrays(layout: Layout) -> Layout:
    """A (stacked) :class:`Layout` of NumPy arrays as JAX arrays: floats in the default
    float dtype, integer and boolean fields (masks, room labels) kept."""
    dtype = jnp.zeros(()).dtype

    def conv(x):
        x = np.asarray(x)
        return jnp.asarray(x, dtype) if x.dtype.kind == "f" else jnp.asarray(x)

    return jax.tree_util.tree_map(conv, layout)


def stack_layouts(layouts) -> Layout:
    """Stack layouts (same ``W`` and ``B``) along a new leading axis for ``vmap``.

    Door geometries of coupled rooms (``Rooms.door_seg`` / ``door_rooms``) are padded to the
    largest door count first (padding doors join no room)."""
    layouts = list(layouts)
    segs = [None if lay.rooms is None else lay.rooms.door_seg for lay in layouts]
    if all(x is not None for x in segs) and len({x.shape[0] for x in segs}) > 1:
        n = max(x.shape[0] for x in segs)

        def pad(lay):
            r = lay.rooms
            k = n - r.door_seg.shape[0]
            return lay._replace(rooms=r._replace(
                door_seg=np.concatenate([r.door_seg, np.zeros((k, 2, 2))]),
                door_rooms=np.concatenate([r.door_rooms, np.full((k, 2), -1, np.int32)])))

        layouts = [pad(lay) for lay in layouts]
    return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *layouts)


# ----------------------------------------------------------------------------- kernel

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


def _array_disc(mic_xyz):
    """Plan-view centre ``[2]`` and radius (m, plus 1 mm) of a set of mics."""
    c = jnp.mean(mic_xyz[:, :2], axis=0)
    return c, jnp.max(jnp.linalg.norm(mic_xyz[:, :2] - c, axis=-1)) + 1e-3


def _beam_caps(cfg: RenderConfig):
    return ((1, cfg.n_walls) + tuple(cfg.src_caps[2:]))[: cfg.order + 1]


def _source_set(layout: Layout, src, cfg: RenderConfig, mic_xyz, table=None):
    """Per-source candidate set (:class:`SourceSet`) for the receivers ``mic_xyz [M, 3]``.

    Without ``cfg.src_caps``: the full sequence table (``table = (seq, length, r_h)``);
    with it: beam tracing order by order (``cfg.src_caps`` slots per order), then the
    beams that reach the disc around the mics (``cfg.caps`` slots per order).
    """
    if cfg.src_caps is None:
        seq, length, r_h = table
        imgs, gen_ok = jax_ism.horizontal_images(src[:2], layout.walls, seq, length)
        return SourceSet(imgs, gen_ok, seq, length, r_h, jnp.zeros((), bool), False)
    bcaps = _beam_caps(cfg)
    bset, ovf = jax_ism.beam_sources(src[:2], layout.walls, cfg.order, bcaps)
    centre, radius = _array_disc(mic_xyz)
    sub, ovf2 = jax_ism.beam_subset(bset, layout.walls, bcaps, centre, radius, cfg.caps)
    length = jax_ism.beam_lengths(cfg.caps)
    r_h = _wall_reflection(layout, cfg, sub.seq, length)
    return SourceSet(sub.imgs, sub.ok, sub.seq, length, r_h, ovf | ovf2, True)


def _images(layout: Layout, mic, src, cfg: RenderConfig, sset: SourceSet):
    """Visible 3-D images of one (mic, source) pair (``sset`` from :func:`_source_set`).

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
        dxy = jnp.sum((img_xy - mic[:2]) ** 2, axis=-1)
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


def _early(layout: Layout, mic, src, cfg: RenderConfig, sset):
    """Early-part band trains ``[n_early, B]``, the longest arrival (s) and the overflow flag."""
    _, _, amp, dist, ok, overflow = _images(layout, mic, src, cfg, sset)
    tau = jnp.where(ok, dist / cfg.c + _DELAY / cfg.fs, 0.0)
    t_max = jnp.max(tau)
    if cfg.n_arrivals is not None:
        idx, valid, ovf = jax_ism._compact(ok, cfg.n_arrivals)
        tau = jnp.where(valid, tau[idx], 0.0)
        amp = jnp.where(valid[:, None], amp[idx], 0.0)
        overflow = overflow | ovf
    n_early = cfg.n_early or cfg.n_taps
    if n_early < cfg.n_taps:
        overflow = overflow | (t_max * cfg.fs + _DELAY + 2 >= n_early)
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
    sset = _source_set(layout, src, cfg, mic[None], _table(layout, cfg))
    pos, order, amp, _, ok, overflow = _images(layout, mic, src, cfg, sset)
    return pos, order, amp, ok, overflow


def _table(layout: Layout, cfg: RenderConfig):
    """``(seq, length, r_h)`` of the full sequence table (None with beam tracing)."""
    if cfg.src_caps is not None:
        return None
    seq, length = jax_ism.sequence_table(cfg.n_walls, cfg.order)
    return seq, length, _wall_reflection(layout, cfg, seq, length)


def _wall_reflection(layout: Layout, cfg: RenderConfig, seq, length):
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


def _room_stats(layout: Layout, cfg: RenderConfig):
    """Volume, surface and tail decay rates ``[B]`` of a layout."""
    h = layout.height
    volume = layout.area * h
    surface = layout.perimeter * h + 2.0 * layout.area
    mask = layout.walls.mask
    wall_area = jnp.linalg.norm(layout.walls.b - layout.walls.a, axis=-1) * mask * h
    groups = []
    for comp in (0, 1):
        wgt = wall_area * layout.walls.normal[:, comp] ** 2
        groups.append((jnp.sum(wgt), jnp.sum(wgt[:, None] * layout.wall_alpha, axis=0)))
    groups.append((2.0 * layout.area, layout.area * (layout.floor_alpha + layout.ceil_alpha)))
    areas = jnp.stack([g[0] for g in groups])
    alphas = jnp.stack([g[1] / jnp.maximum(g[0], 1e-9) for g in groups])
    model = "fitzroy" if cfg.decay == LAYERED else cfg.decay  # '2.5d': delta unused
    delta = jax_synth.decay_rates(volume, surface, areas, alphas, layout.air, cfg.c, model)
    if cfg.decay in ("directional", LAYERED):
        return volume, surface, delta, (areas, alphas)
    return volume, surface, delta


def _band_centers(cfg: RenderConfig):
    if cfg.n_bands == 1:
        return np.array([1000.0])
    return jax_synth.octave_centers(cfg.fs)[: cfg.n_bands]


def _diffracted(layout: Layout, mic, src, cfg: RenderConfig, dcorner):
    """Geodesic (around-corner) path: 3-D length (m), direct flag, and its train ``[T, B]``."""
    length2, direct, _ = jax_paths.geodesic(src[:2], mic[:2], layout.walls, dcorner)
    dz2 = (src[2] - mic[2]) ** 2
    length = jnp.sqrt(length2**2 + dz2)
    if not cfg.diffraction:
        return length, direct, None
    straight = jnp.linalg.norm(src - mic)
    gain = jax_paths.maekawa_gain(length - straight, jnp.asarray(_band_centers(cfg),
                                                                 length.dtype), cfg.c)
    amp = gain / length * jnp.exp(-0.5 * layout.air * length)
    amp = jnp.where(direct, 0.0, amp)
    tau = length / cfg.c + _DELAY / cfg.fs
    train = jax_synth.build_trains(tau[None], amp[None], cfg.n_early or cfg.n_taps, cfg.fs,
                                   cfg.exact_sinc)
    return length, direct, train


def render_layout(layout: Layout, mic_xyz, src_xyz, key, cfg: RenderConfig):
    """RIRs of one layout (jittable; ``vmap`` over stacked layouts).

    Args:
      layout: :class:`Layout` (arrays), e.g. from :func:`prepare_layout`.
      mic_xyz: ``[M, 3]`` metres.
      src_xyz: ``[S, 3]`` metres.
      key: PRNG key of the tail noise (ignored without tail); each source's
        noise uses ``key`` folded with its position, independent of batching.
      cfg: static :class:`RenderConfig`.

    Returns:
      ``(rirs [S, M, n_taps], t_max [S, M] (s, last early arrival incl. the
      filter delay), overflow [S, M] bool)``.
    """
    table = _table(layout, cfg)
    n_fft = 2 ** math.ceil(math.log2(2 * cfg.n_taps))
    n_early = cfg.n_early or cfg.n_taps
    split = n_early < cfg.n_taps or cfg.tail_frame > 0
    n_fft_e = 2 ** math.ceil(math.log2(2 * n_early)) if split else n_fft
    dtype = layout.wall_alpha.dtype
    t_axis = (jnp.arange(cfg.n_taps) - _DELAY) / cfg.fs
    if cfg.tail:
        volume, surface, delta, *groups = _room_stats(layout, cfg)
        coupled = layout.rooms is not None
        layered = cfg.decay == LAYERED
        per_source = coupled or layered or cfg.pra_hybrid  # the envelope depends on the source
        door = cfg.door_coupling and coupled
        rcv_c = jnp.mean(mic_xyz, axis=0)

        def views(p, room):
            """Room weights ``[B, R]`` of a point seeing through the doors (door_coupling)."""
            return jax_rooms.door_views(layout.rooms, layout.walls, layout.height,
                                        layout.floor_alpha, layout.ceil_alpha, p, room,
                                        plane=layered)
        step = max(cfg.fs // 1000, 1)
        if layered:  # in-plane response on a 1 mm-of-sound (1 ms) grid of horizontal distance
            d_rho = cfg.c / 1000.0
            rho_grid = jnp.arange(int(math.ceil(cfg.n_taps / cfg.fs * 1000.0)) + 2,
                                  dtype=dtype) * d_rho
            n_vert = int(math.ceil(cfg.c * cfg.n_taps / cfg.fs / LAYERED_MIN_HEIGHT)) + 1
            nu_plane = layout.perimeter / (jnp.pi * layout.area)
            coarse = np.unique(np.r_[np.arange(0, cfg.n_taps, step), cfg.n_taps - 1])
            t_c = t_axis[coarse]
            if not coupled:
                g_table = jax_synth.direction_average(
                    rho_grid, jax_synth.plane_rates(volume, *groups[0])) / layout.area
        if coupled and layered:
            rcv_room = jax_rooms.room_of(jnp.mean(mic_xyz[:, :2], axis=0), layout.rooms)
            r_fix = jnp.where(rcv_room >= 0, rcv_room,
                              jnp.argmax(jnp.where(layout.rooms.mask, layout.rooms.area, 0.0)))
            pr, pphi = jax_rooms.plane_modes(layout.rooms, layout.walls, layout.height,
                                             layout.wall_alpha)
            g_table = jax_rooms.directional_response(pr, pphi, views(rcv_c, r_fix) if door
                                                     else r_fix, rho_grid)  # [N, B, S]
        elif coupled:
            rp = jax_rooms.room_params(layout.rooms, layout.walls, layout.height,
                                       layout.wall_alpha, layout.floor_alpha, layout.ceil_alpha,
                                       layout.air, c=cfg.c, model=cfg.decay)
            rates, phi = jax_rooms.coupled_modes(*rp, cfg.c)
            rcv_room = jax_rooms.room_of(jnp.mean(mic_xyz[:, :2], axis=0), layout.rooms)
            dir_dens = None
            if cfg.decay == "directional":  # direction-resolved rooms, on a 1 ms grid
                r_fix = jnp.where(rcv_room >= 0, rcv_room,
                                  jnp.argmax(jnp.where(layout.rooms.mask,
                                                       layout.rooms.area, 0.0)))
                rd, phid = jax_rooms.directional_modes(
                    layout.rooms, layout.walls, layout.height, layout.wall_alpha,
                    layout.floor_alpha, layout.ceil_alpha, layout.air, c=cfg.c)
                coarse = np.unique(np.r_[np.arange(0, cfg.n_taps, step), cfg.n_taps - 1])
                t_c = t_axis[coarse]
                dir_dens = jax_rooms.directional_response(
                    rd, phid, views(rcv_c, r_fix) if door else r_fix, t_c)  # [Tc, B, R]

        # pra_hybrid: pyroomacoustics' ray tracer logs paths from the K-th reflection on
        t_ord = cfg.order - 1 if cfg.pra_hybrid else cfg.order
        mic_c = jnp.mean(mic_xyz, axis=0)

        def pra_gain(s):
            """pyroomacoustics' synthesis gain ``[T, 1]`` at its own rate argument ``t + t0``."""
            t0 = jnp.linalg.norm(s - mic_c) / cfg.c
            return jax_synth.pra_sequence_gain(t_axis, volume, cfg.fs, cfg.c, t0=t0)[:, None]

        def envelope(s):
            density = None
            if layered:
                g = g_table
                if coupled:
                    src_room = jax_rooms.room_of(s[:2], layout.rooms)
                    if door:
                        g = jnp.einsum("nbs,bs->nb", g_table,
                                       views(s, jnp.where(src_room >= 0, src_room, r_fix)))
                    else:
                        g = g_table[:, :, jnp.where(src_room >= 0, src_room, r_fix)]
                dens_c = jax_synth.layered_density(
                    t_c, s[2], jnp.mean(mic_xyz[:, 2]), layout.height, g, d_rho,
                    layout.floor_alpha, layout.ceil_alpha, layout.air, cfg.c, n_vert,
                    order=t_ord, nu_plane=nu_plane)
                density = jax.vmap(lambda col: jnp.interp(t_axis, t_c, col), 1, 1)(dens_c)
                density = jnp.clip(density, 0.0, None)  # interp can round 0 to -1e-15
                if cfg.pra_hybrid:
                    density = density * pra_gain(s)
                elif cfg.pra_level:
                    density = density * jax_synth.pra_sequence_gain(t_axis, volume, cfg.fs,
                                                                    cfg.c)[:, None]
                return jax_synth.tail_envelope(cfg.n_taps, cfg.fs, volume, surface, delta,
                                               t_ord, cfg.c, _DELAY, density, weighted=True)
            if coupled:
                src_room = jax_rooms.room_of(s[:2], layout.rooms)
                rr = jnp.where(rcv_room >= 0, rcv_room, jnp.maximum(src_room, 0))
                sr = jnp.where(src_room >= 0, src_room, rr)
                if dir_dens is None:
                    density = jax_rooms.coupled_response(
                        rates, phi, views(s, sr) if door else sr,
                        views(rcv_c, rr) if door else rr, t_axis)
                else:  # linear in time between the 1 ms grid points
                    d_s = (jnp.einsum("tbs,bs->tb", dir_dens, views(s, sr)) if door
                           else dir_dens[:, :, sr])
                    density = jax.vmap(lambda col: jnp.interp(t_axis, t_c, col), 1, 1)(d_s)
            elif cfg.decay == "directional":
                density = jax_synth.directional_density(t_axis, volume, surface, *groups[0],
                                                 layout.air, cfg.c)
            env = jax_synth.tail_envelope(cfg.n_taps, cfg.fs, volume, surface, delta,
                                          t_ord, cfg.c, _DELAY, density)
            return env * jnp.sqrt(pra_gain(s)) if cfg.pra_hybrid else env

        env_plan = None if per_source else envelope(None)  # one volume: same for all sources
        if not per_source and cfg.tail_frame > 0:
            ola_plan = jax_synth.ola_envelope(env_plan, cfg.fs, cfg.tail_frame, _DELAY)
        n_mix = cfg.tail_frame if cfg.tail_frame > 0 else n_fft
        if cfg.tail_coherence == "independent":  # pyroomacoustics: one draw per mic
            n_m = mic_xyz.shape[0]
            mix = jnp.broadcast_to(jnp.eye(n_m, dtype=mic_xyz.dtype),
                                   (n_mix // 2 + 1, n_m, n_m))
        else:
            mix = jax_synth.coherence_mixing(mic_xyz, cfg.fs, n_mix, cfg.c)
    if cfg.tail or cfg.diffraction:
        dcorner = jax_paths.corner_distances(layout.walls)

    def one_pair(m, s, sset):
        trains, t_max, overflow = _early(layout, m, s, cfg, sset)
        onset = jnp.zeros((), trains.dtype)
        if cfg.tail or cfg.diffraction:
            path, direct, train_d = _diffracted(layout, m, s, cfg, dcorner)
            onset = path / cfg.c
            if train_d is not None:
                trains = trains + train_d
                t_d = onset + _DELAY / cfg.fs
                t_max = jnp.where(direct, t_max, jnp.maximum(t_max, t_d))
                if n_early < cfg.n_taps:
                    overflow = overflow | (~direct & (t_d * cfg.fs + _DELAY + 2 >= n_early))
        return trains, t_max, overflow, onset

    def one_source(args):
        s, skey = args
        sset = _source_set(layout, s, cfg, mic_xyz, table)
        trains, t_max, overflow, onset = jax.vmap(lambda m: one_pair(m, s, sset))(mic_xyz)
        # no late sound before the shortest path around the walls can arrive
        gate = (t_axis[None, :] >= onset[:, None]).astype(dtype)  # [M, T]
        if cfg.tail:
            env = envelope(s) if per_source else env_plan
        if cfg.tail and cfg.tail_frame == 0:  # reference: per-band noise, full-length filter
            noise = jax_synth.coherent_noise(skey, mix, cfg.n_taps, n_fft, dtype)  # [M, T]
            trains = jnp.pad(trains, ((0, 0), (0, cfg.n_taps - n_early), (0, 0)))
            trains = trains + (noise * gate)[..., None] * env[None]
            return jax_synth.band_filter(trains, cfg.fs, n_fft), t_max, overflow
        early = jax_synth.band_filter(trains, cfg.fs, n_fft_e)
        rir = jnp.pad(early, ((0, 0), (0, cfg.n_taps - n_early)))
        if cfg.tail:
            amp_t, spec = (jax_synth.ola_envelope(env, cfg.fs, cfg.tail_frame, _DELAY)
                           if per_source else ola_plan)
            noise = jax_synth.ola_noise(skey, mix, spec, cfg.n_taps, dtype)  # [M, T]
            rir = rir + noise * gate * amp_t[None]
        return rir, t_max, overflow

    keys = jax.vmap(lambda s: _position_key(key, s))(src_xyz)
    rirs, t_max, overflow = jax.lax.map(one_source, (src_xyz, keys))
    if cfg.highpass:
        rirs = jax_synth.sosfiltfilt(jax_synth.highpass_sos(float(cfg.fs)), rirs)
    return rirs, t_max, overflow


def _position_key(key, src):
    """Tail-noise key of one source: ``key`` folded with the bits of its position (float32),
    so a source's tail does not depend on which other sources share the call."""
    bits = jax.lax.bitcast_convert_type(src.astype(jnp.float32), jnp.uint32)
    for i in range(3):
        key = jax.random.fold_in(key, bits[i])
    return key


@functools.lru_cache(maxsize=16)
def _jitted(cfg: RenderConfig):
    return jax.jit(functools.partial(render_layout, cfg=cfg))


def _setting(settings, name):
    from jaxssl.acoustics.pyroom import get_setting

    return get_setting(settings, name)


def _setting_opt(settings, name, default):
    if settings is None:
        return default
    v = settings.get(name) if isinstance(settings, dict) else getattr(settings, name, None)
    return default if v is None else v


def tail_decay(settings) -> str:
    """The tail decay model of ``settings`` (``jax_decay``; :data:`DEFAULT_DECAY` if absent)."""
    decay = str(_setting_opt(settings, "jax_decay", DEFAULT_DECAY))
    if decay not in DECAYS:
        raise ValueError(f"settings.jax_decay: expected one of {list(DECAYS)}, got {decay!r}")
    return decay


def render(corners, height, wall_materials, floor_material, ceiling_material, mic_xyz, src_xyz,
           *, fs, settings=None, key=None, caps=None, tail=None, highpass=None,
           diffraction=None, decay=None, prune=True, rooms=None, pra_level=True,
           pra_hybrid=None, door_coupling=None, tail_coherence=None):
    """RIRs from each source to each mic of an extruded polygon room (JAX backend).

    Same arguments and output conventions as
    ``jaxssl.acoustics.render_polygon`` (backend ``'pyroomacoustics'``).

    Args:
      corners: ``[k, 2]`` metres, the floor polygon (simple, possibly non-convex).
      height: ceiling height (m).
      wall_materials: ``k`` materials (edge ``i`` joins corners ``i`` and ``i + 1``).
      floor_material, ceiling_material: materials.
      mic_xyz: ``[M, 3]``; src_xyz: ``[S, 3]`` metres.
      fs: sample rate (Hz).
      settings: ``AcousticsSpec``-like (``ism_order``, ``ray_tracing`` → the
        diffuse tail, ``air_absorption``, ``rir_max_len_s``); missing fields
        take ``pyroom.DEFAULTS``.
      key: PRNG key of the tail noise (default ``PRNGKey(settings.draw)``, i.e.
        ``PRNGKey(0)`` unless an acoustic draw is set).
      caps: slots per horizontal order for candidate images passing the hit
        test (default: :func:`suggest_caps` from a cheap counting pass).
      tail: override ``settings.ray_tracing``.
      diffraction: add the Maekawa-attenuated around-corner path (door jambs)
        for pairs without a direct path (default ``settings.jax_diffraction``
        if present, else off: pyroomacoustics has no diffraction).
      decay: tail decay model, ``'directional'``, ``'fitzroy'``, ``'eyring'`` or ``'2.5d'`` (see
        :func:`make_config`; default ``settings.jax_decay`` if present, else
        :data:`DEFAULT_DECAY`).
      prune: run the receiver-independent beam test per source first
        (exact: it only drops candidates no receiver can see; much faster).
      rooms: optional :class:`jax_rooms.Rooms` of the plan (e.g.
        :func:`jax_rooms.rooms_of_scene`): the tail follows the coupled-room model
        (source room to array room through the doors) instead of one volume.
      pra_level: with ``decay='2.5d'``, apply pyroomacoustics' tail-synthesis gain
        (:func:`jax_synth.pra_sequence_gain`; default) or not (the image-source level).
      pra_hybrid: opt-in tail bookkeeping of pyroomacoustics' hybrid simulator (paths from
        the ``K``-th reflection on, its synthesis gain at ``t + t0``; :func:`make_config`).
        Default ``settings.jax_pra_hybrid`` if present, else off (the jax-3 RIRs and cache
        keys are unchanged).
      door_coupling: opt-in door view factors of the coupled-room tail (needs ``rooms`` with
        door jambs, e.g. :func:`jax_rooms.rooms_of_scene`; :func:`make_config`). Default
        ``settings.jax_door_coupling`` if present, else off.
      tail_coherence: ``'diffuse'`` or ``'independent'`` (per mic, as pyroomacoustics;
        :func:`make_config`). Default ``settings.jax_tail_coherence`` if present, else
        ``'diffuse'``.
      highpass: apply pyroomacoustics' 10 Hz RIR high-pass (default: follow
        ``pyroomacoustics.constants.get('rir_hpf_enable')``, as ``compute_rir`` does).

    Returns:
      ``[S, M, taps]`` float32 (float64 under x64), ``taps = round(rir_max_len_s
      * fs)`` with the tail, else ``min`` of that and the pyroomacoustics
      length of the longest early response.

    References: see the module docstring.
    """
    check_positive("fs", fs)
    mic_xyz = check_array("mic_xyz", mic_xyz, ndim=2, shape=(None, 3), dtype_kind="fiu")
    src_xyz = check_array("src_xyz", src_xyz, ndim=2, shape=(None, 3), dtype_kind="fiu")
    check_finite("mic_xyz", mic_xyz)
    check_finite("src_xyz", src_xyz)
    order = int(_setting(settings, "ism_order"))
    if order < 0:
        raise ValueError(f"settings.ism_order: must be >= 0, got {order}")
    use_tail = bool(_setting(settings, "ray_tracing")) if tail is None else bool(tail)
    air = bool(_setting(settings, "air_absorption"))
    max_taps = int(round(float(_setting(settings, "rir_max_len_s")) * fs))
    if max_taps <= _DELAY + 1:
        raise ValueError(f"settings.rir_max_len_s: too short for fs={fs}")
    layout = prepare_layout(corners, height, wall_materials, floor_material, ceiling_material,
                            fs=fs, air_absorption=air, rooms=rooms)
    _check_inside(layout, mic_xyz, "mic_xyz")
    _check_inside(layout, src_xyz, "src_xyz")
    from jaxssl.acoustics import rirs as _rirs  # the checked scene-setting readers

    if key is None:
        key = jax.random.PRNGKey(_rirs.acoustic_draw(settings))
    if highpass is None:
        import pyroomacoustics as pra

        hpf = bool(pra.constants.get("rir_hpf_enable"))
    else:
        hpf = bool(highpass)
    dtype = jnp.zeros(()).dtype
    arr = as_arrays(layout)
    mic_j = jnp.asarray(mic_xyz, dtype)
    src_j = jnp.asarray(src_xyz, dtype)
    n_walls = layout.walls.a.shape[0]
    if diffraction is None:
        diffraction = bool(_setting_opt(settings, "jax_diffraction", False))
    if decay is None:
        decay = tail_decay(settings)
    if pra_hybrid is None:
        pra_hybrid = _rirs.pra_hybrid(settings)
    if tail_coherence is None:
        tail_coherence = _rirs.tail_coherence(settings)
    if door_coupling is None:
        door_coupling = _rirs.door_coupling(settings)
    if door_coupling and rooms is not None and getattr(rooms, "door_seg", None) is None:
        raise ValueError("rooms: door_coupling needs the doors' jambs (Rooms.door_seg; "
                         "jax_rooms.rooms_of_scene or make_rooms(door_segments=...))")
    door_coupling = bool(door_coupling) and rooms is not None  # one volume: no door, same program
    if decay == LAYERED and use_tail and float(height) < LAYERED_MIN_HEIGHT:
        raise ValueError(f"height: decay '2.5d' needs a ceiling of at least "
                         f"{LAYERED_MIN_HEIGHT} m, got {float(height)}")
    if prune:
        src_caps, caps0 = default_caps(n_walls, order)
        caps = caps0 if caps is None else caps
    else:
        src_caps = None
        if caps is None:
            caps = _pow2(_full_hit_counts(arr, mic_j, src_j, n_walls, order))
    n_arr, n_early = None, None
    for _attempt in range(4):
        cfg = make_config(fs=fs, order=order, n_walls=n_walls,
                          n_bands=layout.wall_alpha.shape[1], n_taps=max_taps, caps=caps,
                          tail=use_tail, highpass=hpf, diffraction=diffraction, decay=decay,
                          src_caps=src_caps, n_arrivals=n_arr, n_early=n_early,
                          pra_level=pra_level, pra_hybrid=pra_hybrid,
                          door_coupling=door_coupling, tail_coherence=tail_coherence)
        rirs, t_max, overflow = _jitted(cfg)(arr, mic_j, src_j, key)
        if not bool(jnp.any(overflow)):
            break
        # rare: more candidates than slots -> size them with the counting passes, retry
        n_arr = None if cfg.n_arrivals is None else 2 * cfg.n_arrivals
        n_early = 2 * cfg.n_early
        if src_caps is not None:
            src_caps = tuple(max(a, b) for a, b in zip(
                src_caps, suggest_src_caps(arr, src_j, n_walls=n_walls, order=order),
                strict=True))
            caps = tuple(max(a, b) for a, b in zip(cfg.caps, suggest_caps(
                arr, mic_j, src_j, n_walls=n_walls, order=order, src_caps=src_caps),
                strict=True))
        else:
            caps = tuple(2 * c for c in cfg.caps)
    else:
        raise ValueError(f"caps: {cfg.caps} slots overflowed; pass larger caps")
    if use_tail:
        n = max_taps
    else:
        # pyroomacoustics' ISM length: ceil(t_max fs + 40 + 1) + 1
        n = min(max_taps, int(math.ceil(float(jnp.max(t_max)) * fs + _DELAY + 1)) + 1)
    return np.asarray(rirs[..., :n])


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
        centre, radius = _array_disc(mic_xyz)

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


#: Default visible 3-D arrivals per (mic, source) pair with beam tracing (measured maximum
#: on random homes at order 3: 46 over seeds 0-39 x 13 spots x 16 mics; overflow doubles it).
DEFAULT_ARRIVALS = 64
#: Default beam-tracing slots per order 2, 3, ... (orders 0 and 1 always hold 1 and W):
#: measured maxima on random homes (44-52 walls, order 3) are ~200 and ~800.
DEFAULT_SRC_CAPS = (512, 2048, 4096, 8192)
#: Default slots per order 1, 2, 3, ... of the beams reaching the array (measured maxima
#: on random homes ~8, ~24, ~64).
DEFAULT_CAPS = (32, 64, 128, 256, 512)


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


def _check_inside(layout: Layout, pts, name):
    """ValueError when a point is outside the polygon or below floor / above ceiling."""
    a = np.asarray(layout.walls.a)[np.asarray(layout.walls.mask)]
    b = np.asarray(layout.walls.b)[np.asarray(layout.walls.mask)]
    for i, p in enumerate(np.asarray(pts, np.float64)):
        x, y = p[0], p[1]
        cond = (a[:, 1] > y) != (b[:, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        inside = np.sum(cond & (x < xc)) % 2 == 1
        if not inside or not 0.0 < p[2] < float(layout.height):
            raise ValueError(f"{name}[{i}] = {tuple(np.round(p, 3))} is outside the room")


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
