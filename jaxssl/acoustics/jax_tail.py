"""The late part of the JAX kernel: tail models as strategies, chosen once per config.

A :class:`TailModel` says how the diffuse tail's energy envelope ``[T, B]`` of a source
is computed. :func:`tail_model` picks one from the decay model and whether the layout
has coupled rooms; :func:`jaxssl.acoustics.jax_kernel.render_layout` only calls
``model.prepare`` once per layout and ``envelope(s)`` per source:

* ``exponential``: one volume, a single Fitzroy / Eyring exponential;
* ``directional``: one volume, the direction average of the decay of each direction of
  travel (:func:`jax_decay.directional_density`);
* ``coupled``: the coupled-room balance of the plan's rooms through their doors
  (:func:`jax_rooms.coupled_response`, per-room exponentials);
* ``coupled-directional``: one coupled system per direction, averaged
  (:func:`jax_rooms.directional_modes`);
* ``layered`` / ``layered-coupled``: the floor/ceiling images summed exactly times the
  in-plane direction-resolved response of the volume / of the coupled rooms
  (:func:`jax_decay.layered_density`).

The options ``pra_hybrid`` (pyroomacoustics' hybrid bookkeeping), ``door_coupling`` (door
view factors) and ``pra_level`` act inside the models that they apply to.

References: H. Kuttruff, "Room Acoustics", 5th ed., 2009 (diffuse field, coupled rooms);
C. F. Eyring, JASA 1, 1930; D. Fitzroy, JASA 31, 1959; R. Scheibler et al.,
"Pyroomacoustics", ICASSP 2018.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.acoustics import jax_decay, jax_rooms, jax_synth
from jaxssl.acoustics.jax_config import DELAY, RenderConfig
from jaxssl.acoustics.jax_layout import Layout
from jaxssl.scene.spec import DecayModel, TailCoherence

__all__ = ["TailModel", "TailContext", "TAIL_MODELS", "tail_model", "room_stats", "axis_groups",
           "tail_mixing", "LAYERED_MIN_HEIGHT"]

#: Lowest ceiling (m) for which ``'2.5d'`` sums every floor/ceiling image inside the RIR
#: (the image count is static: ``c n_taps / (fs LAYERED_MIN_HEIGHT)`` orders).
LAYERED_MIN_HEIGHT = 2.0


def axis_groups(layout: Layout):
    """``(areas [3], alphas [3, B])``: surface area (m^2) and mean absorption of the axis
    groups plan x, plan y, floor + ceiling (walls weighted by their normal's squares)."""
    h = layout.height
    mask = layout.walls.mask
    wall_area = jnp.linalg.norm(layout.walls.b - layout.walls.a, axis=-1) * mask * h
    groups = []
    for comp in (0, 1):
        wgt = wall_area * layout.walls.normal[:, comp] ** 2
        groups.append((jnp.sum(wgt), jnp.sum(wgt[:, None] * layout.wall_alpha, axis=0)))
    groups.append((2.0 * layout.area, layout.area * (layout.floor_alpha + layout.ceil_alpha)))
    areas = jnp.stack([g[0] for g in groups])
    alphas = jnp.stack([g[1] / jnp.maximum(g[0], 1e-9) for g in groups])
    return areas, alphas


def room_stats(layout: Layout, cfg: RenderConfig):
    """Volume (m^3), surface (m^2) and single-exponential decay rates ``[B]`` (1/s) of a
    layout (Fitzroy or Eyring over :func:`axis_groups`; Fitzroy for '2.5d')."""
    volume = layout.area * layout.height
    surface = layout.perimeter * layout.height + 2.0 * layout.area
    areas, alphas = axis_groups(layout)
    model = "fitzroy" if cfg.decay == DecayModel.LAYERED else cfg.decay  # '2.5d': unused
    delta = jax_decay.decay_rates(volume, surface, areas, alphas, layout.air, cfg.c, model)
    return volume, surface, delta


class TailContext(NamedTuple):
    """What every tail model reads: the layout, the mics, the config, the room statistics
    (:func:`room_stats`, :func:`axis_groups`) and the time axis ``t_axis [T]`` (s, after the
    filter delay)."""

    layout: Layout
    mic_xyz: jax.Array
    cfg: RenderConfig
    volume: jax.Array
    surface: jax.Array
    delta: jax.Array
    groups: tuple
    t_axis: jax.Array

    @property
    def coupled(self) -> bool:
        return self.layout.rooms is not None

    @property
    def door(self) -> bool:
        """Door view factors apply (``door_coupling`` with coupled rooms)."""
        return self.cfg.door_coupling and self.coupled

    @property
    def order(self) -> int:
        """Reflections rendered by image sources that the tail leaves out (``K``; ``K - 1``
        with pyroomacoustics' hybrid bookkeeping, which logs order ``K`` in both parts)."""
        return self.cfg.order - 1 if self.cfg.pra_hybrid else self.cfg.order

    @property
    def coarse(self):
        """``(index, t)`` of the 1 ms grid on which direction-resolved densities are made."""
        step = max(self.cfg.fs // 1000, 1)
        idx = np.unique(np.r_[np.arange(0, self.cfg.n_taps, step), self.cfg.n_taps - 1])
        return idx, self.t_axis[idx]

    def views(self, p, room):
        """Room weights ``[B, R]`` of a point seeing through the doors (door_coupling)."""
        lay = self.layout
        return jax_rooms.door_views(lay.rooms, lay.walls, lay.height, lay.floor_alpha,
                                    lay.ceil_alpha, p, room,
                                    plane=self.cfg.decay == DecayModel.LAYERED)

    def receiver_room(self):
        """``(room of the array centre, that room or else the largest room)``."""
        lay = self.layout
        rcv_room = jax_rooms.room_of(jnp.mean(self.mic_xyz[:, :2], axis=0), lay.rooms)
        fix = jnp.where(rcv_room >= 0, rcv_room,
                        jnp.argmax(jnp.where(lay.rooms.mask, lay.rooms.area, 0.0)))
        return rcv_room, fix

    def pra_gain(self, s):
        """pyroomacoustics' synthesis gain ``[T, 1]`` at its own rate argument ``t + t0``."""
        cfg = self.cfg
        t0 = jnp.linalg.norm(s - jnp.mean(self.mic_xyz, axis=0)) / cfg.c
        return jax_decay.pra_sequence_gain(self.t_axis, self.volume, cfg.fs, cfg.c,
                                           t0=t0)[:, None]

    def envelope(self, s, density, *, weighted=False):
        """:func:`jax_decay.tail_envelope` of ``density`` (None: the single exponential)."""
        cfg = self.cfg
        return jax_decay.tail_envelope(cfg.n_taps, cfg.fs, self.volume, self.surface,
                                       self.delta, self.order, cfg.c, DELAY, density,
                                       weighted=weighted)

    def hybrid_level(self, s, env):
        """``env`` with pyroomacoustics' synthesis gain at ``t + t0`` (``pra_hybrid``)."""
        return env * jnp.sqrt(self.pra_gain(s)) if self.cfg.pra_hybrid else env


def _interp(t_axis, t_c, dens_c):
    """A density on the 1 ms grid, linear in time between its points."""
    return jax.vmap(lambda col: jnp.interp(t_axis, t_c, col), 1, 1)(dens_c)


# ----------------------------------------------------------------------------- one volume

def _volume_prepare(ctx: TailContext):
    return None


def _exponential_envelope(ctx: TailContext, aux, s):
    return ctx.hybrid_level(s, ctx.envelope(s, None))


def _directional_envelope(ctx: TailContext, aux, s):
    lay = ctx.layout
    density = jax_decay.directional_density(ctx.t_axis, ctx.volume, ctx.surface, *ctx.groups,
                                            lay.air, ctx.cfg.c)
    return ctx.hybrid_level(s, ctx.envelope(s, density))


# ----------------------------------------------------------------------------- coupled rooms

def _coupled_prepare(ctx: TailContext):
    lay, cfg = ctx.layout, ctx.cfg
    rp = jax_rooms.room_params(lay.rooms, lay.walls, lay.height, lay.wall_alpha,
                               lay.floor_alpha, lay.ceil_alpha, lay.air, c=cfg.c,
                               model=cfg.decay)
    rates, phi = jax_rooms.coupled_modes(*rp, cfg.c)
    rcv_room = jax_rooms.room_of(jnp.mean(ctx.mic_xyz[:, :2], axis=0), lay.rooms)
    return rates, phi, rcv_room


def _source_and_receiver_rooms(ctx: TailContext, rcv_room, s):
    src_room = jax_rooms.room_of(s[:2], ctx.layout.rooms)
    rr = jnp.where(rcv_room >= 0, rcv_room, jnp.maximum(src_room, 0))
    sr = jnp.where(src_room >= 0, src_room, rr)
    return sr, rr


def _coupled_envelope(ctx: TailContext, aux, s):
    rates, phi, rcv_room = aux
    sr, rr = _source_and_receiver_rooms(ctx, rcv_room, s)
    rcv_c = jnp.mean(ctx.mic_xyz, axis=0)
    density = jax_rooms.coupled_response(rates, phi, ctx.views(s, sr) if ctx.door else sr,
                                         ctx.views(rcv_c, rr) if ctx.door else rr, ctx.t_axis)
    return ctx.hybrid_level(s, ctx.envelope(s, density))


def _coupled_directional_prepare(ctx: TailContext):
    lay, cfg = ctx.layout, ctx.cfg
    rates, phi, rcv_room = _coupled_prepare(ctx)  # the rooms' exponentials (their rates)
    _, r_fix = ctx.receiver_room()
    rd, phid = jax_rooms.directional_modes(lay.rooms, lay.walls, lay.height, lay.wall_alpha,
                                           lay.floor_alpha, lay.ceil_alpha, lay.air, c=cfg.c)
    _, t_c = ctx.coarse
    rcv_c = jnp.mean(ctx.mic_xyz, axis=0)
    dir_dens = jax_rooms.directional_response(rd, phid, ctx.views(rcv_c, r_fix) if ctx.door
                                              else r_fix, t_c)  # [Tc, B, R]
    return rcv_room, t_c, dir_dens


def _coupled_directional_envelope(ctx: TailContext, aux, s):
    rcv_room, t_c, dir_dens = aux
    sr, _ = _source_and_receiver_rooms(ctx, rcv_room, s)
    d_s = (jnp.einsum("tbs,bs->tb", dir_dens, ctx.views(s, sr)) if ctx.door
           else dir_dens[:, :, sr])
    return ctx.hybrid_level(s, ctx.envelope(s, _interp(ctx.t_axis, t_c, d_s)))


# ----------------------------------------------------------------------------- 2.5-D

class _Plane(NamedTuple):
    """The in-plane grid of the 2.5-D tail: horizontal distance ``rho`` on a 1 ms grid."""

    d_rho: float
    rho_grid: jax.Array
    n_vert: int
    nu_plane: jax.Array
    t_c: jax.Array


def _plane(ctx: TailContext) -> _Plane:
    cfg, lay = ctx.cfg, ctx.layout
    d_rho = cfg.c / 1000.0
    rho_grid = jnp.arange(int(math.ceil(cfg.n_taps / cfg.fs * 1000.0)) + 2,
                          dtype=lay.wall_alpha.dtype) * d_rho
    n_vert = int(math.ceil(cfg.c * cfg.n_taps / cfg.fs / LAYERED_MIN_HEIGHT)) + 1
    nu_plane = lay.perimeter / (jnp.pi * lay.area)
    return _Plane(d_rho, rho_grid, n_vert, nu_plane, ctx.coarse[1])


def _layered_prepare(ctx: TailContext):
    p = _plane(ctx)
    g_table = jax_decay.direction_average(
        p.rho_grid, jax_decay.plane_rates(ctx.volume, *ctx.groups)) / ctx.layout.area
    return p, g_table


def _layered_coupled_prepare(ctx: TailContext):
    lay = ctx.layout
    p = _plane(ctx)
    _, r_fix = ctx.receiver_room()
    pr, pphi = jax_rooms.plane_modes(lay.rooms, lay.walls, lay.height, lay.wall_alpha)
    rcv_c = jnp.mean(ctx.mic_xyz, axis=0)
    g_table = jax_rooms.directional_response(pr, pphi, ctx.views(rcv_c, r_fix) if ctx.door
                                             else r_fix, p.rho_grid)  # [N, B, S]
    return p, g_table, r_fix


def _layered_density(ctx: TailContext, p: _Plane, g, s):
    cfg, lay = ctx.cfg, ctx.layout
    dens_c = jax_decay.layered_density(
        p.t_c, s[2], jnp.mean(ctx.mic_xyz[:, 2]), lay.height, g, p.d_rho,
        lay.floor_alpha, lay.ceil_alpha, lay.air, cfg.c, p.n_vert,
        order=ctx.order, nu_plane=p.nu_plane)
    density = jnp.clip(_interp(ctx.t_axis, p.t_c, dens_c), 0.0, None)  # interp: -1e-15
    if cfg.pra_hybrid:
        density = density * ctx.pra_gain(s)
    elif cfg.pra_level:
        density = density * jax_decay.pra_sequence_gain(ctx.t_axis, ctx.volume, cfg.fs,
                                                        cfg.c)[:, None]
    return ctx.envelope(s, density, weighted=True)


def _layered_envelope(ctx: TailContext, aux, s):
    p, g_table = aux
    return _layered_density(ctx, p, g_table, s)


def _layered_coupled_envelope(ctx: TailContext, aux, s):
    p, g_table, r_fix = aux
    src_room = jax_rooms.room_of(s[:2], ctx.layout.rooms)
    room = jnp.where(src_room >= 0, src_room, r_fix)
    g = (jnp.einsum("nbs,bs->nb", g_table, ctx.views(s, room)) if ctx.door
         else g_table[:, :, room])
    return _layered_density(ctx, p, g, s)


# ----------------------------------------------------------------------------- registry

class TailModel(NamedTuple):
    """One tail model.

    Attributes:
      name: its name in :data:`TAIL_MODELS`.
      prepare: ``ctx -> aux``, the per-layout part (run once per layout).
      envelope: ``(ctx, aux, s [3]) -> [T, B]``, the amplitude envelope of a source.
      source_free: the envelope does not depend on the source (then it is computed once,
        and its overlap-add spectrum too), unless ``pra_hybrid`` makes it so.
    """

    name: str
    prepare: Callable
    envelope: Callable
    source_free: bool


#: Tail models by ``(decay kind, coupled rooms)``.
TAIL_MODELS = {
    ("exponential", False): TailModel("exponential", _volume_prepare, _exponential_envelope,
                                      True),
    ("directional", False): TailModel("directional", _volume_prepare, _directional_envelope,
                                      True),
    ("exponential", True): TailModel("coupled", _coupled_prepare, _coupled_envelope, False),
    ("directional", True): TailModel("coupled-directional", _coupled_directional_prepare,
                                     _coupled_directional_envelope, False),
    ("layered", False): TailModel("layered", _layered_prepare, _layered_envelope, False),
    ("layered", True): TailModel("layered-coupled", _layered_coupled_prepare,
                                 _layered_coupled_envelope, False),
}

_KIND = {DecayModel.FITZROY: "exponential", DecayModel.EYRING: "exponential",
         DecayModel.DIRECTIONAL: "directional", DecayModel.LAYERED: "layered"}


def tail_model(cfg: RenderConfig, coupled: bool) -> TailModel:
    """The :class:`TailModel` of a config's decay model, with or without coupled rooms."""
    return TAIL_MODELS[(_KIND[DecayModel(cfg.decay)], bool(coupled))]


def tail_mixing(mic_xyz, cfg: RenderConfig, n_mix: int):
    """Per-bin mixing ``[n_mix // 2 + 1, M, M]`` of the tail noise between mics: the
    diffuse-field coherence (:func:`jax_synth.coherence_mixing`), or the identity
    (``'independent'``: one draw per mic, as pyroomacoustics)."""
    if cfg.tail_coherence == TailCoherence.INDEPENDENT:
        n_m = mic_xyz.shape[0]
        return jnp.broadcast_to(jnp.eye(n_m, dtype=mic_xyz.dtype), (n_mix // 2 + 1, n_m, n_m))
    return jax_synth.coherence_mixing(mic_xyz, cfg.fs, n_mix, cfg.c)
