"""The one driver of the JAX kernel: settings → layouts → a sized, compiled call → RIRs.

:func:`render` renders one layout (``render_polygon``'s arguments), :func:`render_layouts`
several layouts of one wall count in one ``vmap`` (one compile per shape). Both read the
settings once (:mod:`.settings`), start from a :class:`.jax_config.Capacity`
(:func:`jax_config.allocate_capacity`, or the capacity kept from earlier calls), call the
compiled kernel, and on its overflow flag grow the capacity and call again
(:func:`_drive`); then both cut the RIRs with pyroomacoustics' length policy
(:func:`rir_length`).

References: R. Scheibler et al., "Pyroomacoustics", ICASSP 2018 (length policy);
S. S. Schoenholz, E. D. Cubuk, "JAX MD", NeurIPS 2020 (capacity and overflow flag).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pyroomacoustics as pra

from jaxssl._checks import check_array, check_finite, check_positive
from jaxssl.acoustics.jax_config import (
    DELAY,
    Capacity,
    allocate_capacity,
    grow_capacity,
    make_config,
)
from jaxssl.acoustics.jax_kernel import batched, jitted
from jaxssl.acoustics.jax_layout import as_arrays, check_inside, prepare_layout, stack_layouts
from jaxssl.acoustics.jax_tail import LAYERED_MIN_HEIGHT
from jaxssl.acoustics.settings import acoustic_draw, get_setting, jax_options
from jaxssl.scene.spec import DecayModel

__all__ = ["render", "render_layouts", "rir_length", "capacity_state", "MAX_ATTEMPTS"]

#: Calls of the kernel per render before an overflow is an error.
MAX_ATTEMPTS = 4

#: Capacities learnt in this process, per (wall count, settings) (:func:`capacity_state`).
_STATES: dict = {}


def capacity_state(n_walls: int, settings) -> dict:
    """The mutable capacity holder of :func:`render_layouts` for one wall count and one set
    of acoustic settings, kept for the life of the process: capacities only grow and do
    not change the RIRs, so later calls start from them and share one compile."""
    return _STATES.setdefault((int(n_walls), repr(settings)), {})


def _simulation(settings, fs):
    """``(order, tail, air, max_taps)`` of ``settings``, checked."""
    order = int(get_setting(settings, "ism_order"))
    if order < 0:
        raise ValueError(f"settings.ism_order: must be >= 0, got {order}")
    use_tail = bool(get_setting(settings, "ray_tracing"))
    air = bool(get_setting(settings, "air_absorption"))
    max_taps = int(round(float(get_setting(settings, "rir_max_len_s")) * fs))
    if max_taps <= DELAY + 1:
        raise ValueError(f"settings.rir_max_len_s: too short for fs={fs}")
    return order, use_tail, air, max_taps


def rir_length(t_max, *, fs: int, max_taps: int, tail: bool) -> int:
    """Taps kept of a render: ``max_taps`` with the tail, else pyroomacoustics' image-source
    length ``ceil(t_max fs + 40 + 1) + 1`` of the longest arrival ``t_max`` (s), at most
    ``max_taps``."""
    if tail:
        return max_taps
    return min(max_taps, int(math.ceil(float(np.max(np.asarray(t_max))) * fs + DELAY + 1)) + 1)


def _drive(fn, make, capacity: Capacity, arr, mic_j, src_j, keys):
    """Call ``fn(make(capacity))(arr, mic_j, src_j, keys)`` until no overflow, growing the
    capacity (:func:`jax_config.grow_capacity`); returns ``(rirs, t_max, cfg, capacity)``
    with the capacity to start the next call of this shape from."""
    for _attempt in range(MAX_ATTEMPTS):
        cfg = make(capacity)
        rirs, t_max, overflow = fn(cfg)(arr, mic_j, src_j, keys)
        if not bool(jnp.any(overflow)):
            return rirs, t_max, cfg, Capacity(cfg.caps, capacity.src_caps, None,
                                              cfg.n_arrivals)
        # rare: more candidates than slots -> size them with the counting passes, retry
        capacity = grow_capacity(capacity, cfg, arr, mic_j, src_j)
    raise ValueError(f"caps: {cfg.caps} slots overflowed; pass larger caps")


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
        take :data:`jaxssl.acoustics.settings.DEFAULTS`.
      key: PRNG key of the tail noise (default ``PRNGKey(settings.draw)``, i.e.
        ``PRNGKey(0)`` unless an acoustic draw is set).
      caps: slots per horizontal order for candidate images passing the hit
        test (default: :func:`jax_config.allocate_capacity`; grown on overflow).
      tail: override ``settings.ray_tracing``.
      diffraction: add the Maekawa-attenuated around-corner path (door jambs)
        for pairs without a direct path (default ``settings.jax_diffraction``
        if present, else off: pyroomacoustics has no diffraction).
      decay: tail decay model, ``'directional'``, ``'fitzroy'``, ``'eyring'`` or ``'2.5d'`` (see
        :func:`jax_config.make_config`; default ``settings.jax_decay`` if present, else
        :data:`DEFAULT_DECAY`).
      prune: run the receiver-independent beam test per source first
        (exact: it only drops candidates no receiver can see; much faster).
      rooms: optional :class:`jax_rooms.Rooms` of the plan (e.g.
        :func:`jax_rooms.rooms_of_scene`): the tail follows the coupled-room model
        (source room to array room through the doors) instead of one volume.
      pra_level: with ``decay='2.5d'``, apply pyroomacoustics' tail-synthesis gain
        (:func:`jax_synth.pra_sequence_gain`; default) or not (the image-source level).
      pra_hybrid: opt-in tail bookkeeping of pyroomacoustics' hybrid simulator (paths from
        the ``K``-th reflection on, its synthesis gain at ``t + t0``; :func:`jax_config.make_config`).
        Default ``settings.jax_pra_hybrid`` if present, else off (the jax-3 RIRs and cache
        keys are unchanged).
      door_coupling: opt-in door view factors of the coupled-room tail (needs ``rooms`` with
        door jambs, e.g. :func:`jax_rooms.rooms_of_scene`; :func:`jax_config.make_config`). Default
        ``settings.jax_door_coupling`` if present, else off.
      tail_coherence: ``'diffuse'`` or ``'independent'`` (per mic, as pyroomacoustics;
        :func:`jax_config.make_config`). Default ``settings.jax_tail_coherence`` if present, else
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
    order, use_tail, air, max_taps = _simulation(settings, fs)
    use_tail = use_tail if tail is None else bool(tail)
    opts = jax_options(settings).updated(decay=decay, diffraction=diffraction,
                                         pra_hybrid=pra_hybrid, door_coupling=door_coupling,
                                         tail_coherence=tail_coherence)
    layout = prepare_layout(corners, height, wall_materials, floor_material, ceiling_material,
                            fs=fs, air_absorption=air, rooms=rooms)
    check_inside(layout, mic_xyz, "mic_xyz")
    check_inside(layout, src_xyz, "src_xyz")
    if key is None:
        key = jax.random.PRNGKey(acoustic_draw(settings))
    hpf = bool(pra.constants.get("rir_hpf_enable")) if highpass is None else bool(highpass)
    if opts.door_coupling and rooms is not None and getattr(rooms, "door_seg", None) is None:
        raise ValueError("rooms: door_coupling needs the doors' jambs (Rooms.door_seg; "
                         "jax_rooms.rooms_of_scene or make_rooms(door_segments=...))")
    if rooms is None:  # one volume: no door, the same program
        opts = opts.updated(door_coupling=False)
    if opts.decay == DecayModel.LAYERED and use_tail and float(height) < LAYERED_MIN_HEIGHT:
        raise ValueError(f"height: decay '2.5d' needs a ceiling of at least "
                         f"{LAYERED_MIN_HEIGHT} m, got {float(height)}")
    dtype = jnp.zeros(()).dtype
    arr = as_arrays(layout)
    mic_j = jnp.asarray(mic_xyz, dtype)
    src_j = jnp.asarray(src_xyz, dtype)
    n_walls = layout.walls.a.shape[0]
    capacity = allocate_capacity(arr, mic_j, src_j, n_walls=n_walls, order=order, prune=prune,
                                 caps=caps)

    def make(cap):
        return make_config(fs=fs, order=order, n_walls=n_walls,
                           n_bands=layout.wall_alpha.shape[1], n_taps=max_taps, caps=cap.caps,
                           tail=use_tail, highpass=hpf, src_caps=cap.src_caps,
                           n_arrivals=cap.n_arrivals, n_early=cap.n_early,
                           pra_level=pra_level, options=opts)

    rirs, t_max, _, _ = _drive(jitted, make, capacity, arr, mic_j, src_j, key)
    n = rir_length(t_max, fs=fs, max_taps=max_taps, tail=use_tail)
    return np.asarray(rirs[..., :n])


def render_layouts(plans, *, n_sources=None, n_walls=None, caps_state=None, rooms=None):
    """RIRs of several layouts, one jitted ``vmap`` call.

    Args:
      plans: :func:`jaxssl.acoustics.rirs.rir_plan` dicts (backend ``'jax'``), all
        with the same mic array, fs and acoustic settings (and, without ``n_walls``, the
        same number of walls).
      n_sources: pad every layout's sources to this count (default: the largest; the
        sources of a layout are padded by repeating its last one).
      n_walls: pad every layout's walls to this count (masked walls; default: the wall
        count they share), so layouts of different wall counts share one compile.
      rooms: per layout a ``jax_rooms.Rooms`` (coupled-room tail; all padded to one shape,
        see :func:`jaxssl.acoustics.rirs.jax_rooms`) or None (one volume).
      caps_state: optional dict kept between calls of one wall count (e.g.
        :func:`capacity_state`): the :class:`.jax_config.Capacity` of earlier calls is
        reused (grown only on overflow), so the calls share one compile.

    Returns:
      list of float32 ``[S_l, M, taps]`` RIRs, equal (to float32 round-off) to
      :func:`render` of each layout (default tail key, same length policy).

    Raises:
      ValueError: mixed wall counts / settings, or a candidate-slot overflow.
    """
    plans = list(plans)
    p0 = plans[0]
    same_walls = n_walls is None
    n_walls = len(p0["geom"][0]) if same_walls else int(n_walls)
    for i, p in enumerate(plans):
        k = len(p["geom"][0])
        if (k != n_walls if same_walls else k > n_walls) or p["fs"] != p0["fs"] or \
                p["mic_xyz"].shape != p0["mic_xyz"].shape:
            raise ValueError(f"plans[{i}]: wall count ({k}; n_walls = {n_walls}) / fs / mic "
                             f"count differ from plans[0]")
    fs, settings = int(p0["fs"]), p0["settings"]
    order, use_tail, air, max_taps = _simulation(settings, fs)
    opts = jax_options(settings)
    hpf = bool(pra.constants.get("rir_hpf_enable"))
    s_max = max(len(p["positions"]) for p in plans) if n_sources is None else int(n_sources)
    lays, srcs = [], []
    rooms = [None] * len(plans) if rooms is None else list(rooms)
    for p, r in zip(plans, rooms, strict=True):
        corners, walls, floor, ceiling, height = p["geom"]
        lays.append(prepare_layout(corners, height, walls, floor, ceiling, fs=fs,
                                   air_absorption=air, n_walls=n_walls, rooms=r))
        pos = np.asarray(p["positions"], np.float64)
        srcs.append(np.concatenate([pos, np.repeat(pos[-1:], s_max - len(pos), 0)]))
    arr = as_arrays(stack_layouts(lays))
    dtype = jnp.zeros(()).dtype
    mics = jnp.asarray(np.stack([p["mic_xyz"] for p in plans]), dtype)
    src = jnp.asarray(np.stack(srcs), dtype)
    keys = jnp.broadcast_to(jax.random.PRNGKey(acoustic_draw(settings)), (len(plans), 2))
    state = {} if caps_state is None else caps_state
    capacity = state.get("capacity") or allocate_capacity(arr, mics, src, n_walls=n_walls,
                                                          order=order)

    def make(cap):
        return make_config(fs=fs, order=order, n_walls=n_walls,
                           n_bands=lays[0].wall_alpha.shape[1], n_taps=max_taps, caps=cap.caps,
                           tail=use_tail, highpass=hpf, src_caps=cap.src_caps,
                           n_arrivals=cap.n_arrivals, n_early=cap.n_early, options=opts)

    rirs, t_max, _, state["capacity"] = _drive(batched, make, capacity, arr, mics, src, keys)
    rirs = np.asarray(rirs, np.float32)
    t_max = np.asarray(t_max)
    out = []
    for i, p in enumerate(plans):
        s = len(p["positions"])
        n = rir_length(t_max[i, :s], fs=fs, max_taps=max_taps, tail=use_tail)
        out.append(rirs[i, :s, :, :n])
    return out
