"""Coupled rooms for the JAX backend's late tail: N rooms exchanging energy through doors.

The diffuse energy density ``E_i`` (J/m^3) of room ``i`` (volume ``V_i``,
equivalent absorption area ``A_i``) coupled to room ``j`` through an opening of
area ``S_ij`` obeys (Cremer & Müller; Kuttruff, "Room Acoustics", 5th ed., 2009,
sec. 5.7, for two rooms; the same balance for any number)::

    V_i dE_i/dt = -(c/4) (A_i + sum_j S_ij) E_i + (c/4) sum_j S_ij E_j

i.e. ``dE/dt = -(c/4) V^-1 K E`` with ``K = diag(A + S 1) - S`` symmetric. With
``D = diag(sqrt(V))`` the matrix ``D^-1 K D^-1 = Q diag(lam) Q^T`` is symmetric,
so the response of room ``R`` to unit energy injected into room ``S`` at
``t = 0`` is the sum of exponentials::

    G_RS(t) = sum_k Q_Rk Q_Sk exp(-(c/4) lam_k t) / sqrt(V_R V_S)

which replaces the single-volume ``exp(-delta t) / V`` of the tail: a source
behind a door gets a lower late level and a double-slope decay at the array.
Per room, ``A_i = 4 V_i delta_i / c`` with the room's own decay rate
``delta_i`` (Fitzroy over the room's walls (the acoustic polygon's edges
labelled with the room), floor and ceiling, plus air absorption, as the
single-volume tail); doors are full-height openings (the 2.5-D plan),
``S_ij = width x height``.

References: L. Cremer, H. A. Müller, "Principles and Applications of Room
Acoustics", vol. 1, 1982; H. Kuttruff, "Room Acoustics", 2009; J. E. Summers,
R. R. Torres, Y. Shimizu, "Statistical-acoustics models of energy decay in
systems of coupled rooms", JASA 116(2), 2004.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.acoustics.jax_decay import decay_rates, directional_rates, plane_rates
from jaxssl.acoustics.jax_paths import segment_clear
from jaxssl.acoustics.samples import scene_geometry

__all__ = ["Rooms", "make_rooms", "rooms_of_scene", "room_of", "room_groups", "room_params",
           "directional_modes", "directional_response", "plane_modes",
           "coupled_modes", "coupled_response", "door_solid_angle", "door_views"]


class Rooms(NamedTuple):
    """Rooms of a plan as padded arrays (stackable for ``vmap``).

    Attributes:
      poly: ``[R, P, 2]`` metres, each room's outline (padding repeats the last corner).
      area: ``[R]`` floor area of the room's interior (m^2).
      wall_room: ``[W]`` int32, the room each acoustic-polygon wall bounds (-1: padding).
      door_width: ``[R, R]`` metres of opening between rooms (symmetric, 0 on the diagonal).
      mask: ``[R]`` bool, False for padding rooms.
      door_seg: optional ``[N, 2, 2]`` metres, each door's jamb endpoints ``p0, p1`` on the
        wall centre-line (padding: zeros), for the door view factors of :func:`door_views`.
      door_rooms: optional ``[N, 2]`` int32, the two rooms each door joins (-1: padding).
    """

    poly: jax.Array
    area: jax.Array
    wall_room: jax.Array
    door_width: jax.Array
    mask: jax.Array
    door_seg: jax.Array | None = None
    door_rooms: jax.Array | None = None


def make_rooms(polygons, areas, wall_room, doors, *, n_rooms=None, n_vertices=None,
               n_walls=None, door_segments=None, n_doors=None) -> Rooms:
    """A :class:`Rooms` (NumPy) from room outlines, areas, wall labels and doors.

    Args:
      polygons: list of ``[p_i, 2]`` room outlines (metres).
      areas: floor area of each room (m^2).
      wall_room: ``[k]`` room index of each acoustic-polygon wall.
      doors: list of ``(room_a, room_b, width_m)``.
      n_rooms, n_vertices, n_walls: pad to these sizes (defaults: the actual ones).
      door_segments: optional list of ``(p0, p1)`` jamb endpoints (metres), one per door
        (``Rooms.door_seg``; needed by :func:`door_views`); None: no door geometry.
      n_doors: pad the door geometry to this many doors (default: the number of doors, or
        ``n_rooms (n_rooms - 1) / 2`` if that is larger and ``n_rooms`` is given, so that
        the plans of one padded batch stack).
    """
    n = len(polygons)
    if n == 0:
        raise ValueError("polygons: need at least one room")
    if len(areas) != n:
        raise ValueError(f"areas: expected {n} values, got {len(areas)}")
    r = n if n_rooms is None else int(n_rooms)
    p = max(len(q) for q in polygons) if n_vertices is None else int(n_vertices)
    wr = np.asarray(wall_room, np.int32)
    w = len(wr) if n_walls is None else int(n_walls)
    if r < n or p < max(len(q) for q in polygons) or w < len(wr):
        raise ValueError(f"n_rooms/n_vertices/n_walls: padding ({r}, {p}, {w}) is smaller "
                         f"than the plan ({n}, {max(len(q) for q in polygons)}, {len(wr)})")
    if wr.size and (wr.min() < 0 or wr.max() >= n):
        raise ValueError(f"wall_room: indices must be in [0, {n}), got {wr.min()}..{wr.max()}")
    poly = np.full((r, p, 2), 1e6)
    for i, q in enumerate(polygons):
        q = np.asarray(q, np.float64)
        poly[i, : len(q)] = q
        poly[i, len(q):] = q[-1]
    dw = np.zeros((r, r))
    for a, b, width in doors:
        if not (0 <= a < n and 0 <= b < n) or a == b:
            raise ValueError(f"doors: bad room pair ({a}, {b}) for {n} rooms")
        dw[a, b] += float(width)
        dw[b, a] += float(width)
    area = np.ones(r)
    area[:n] = np.asarray(areas, np.float64)
    if np.any(area[:n] <= 0):
        raise ValueError("areas: every room needs a positive floor area")
    seg, d_rooms = None, None
    if door_segments is not None:
        if len(door_segments) != len(doors):
            raise ValueError(f"door_segments: expected one (p0, p1) per door ({len(doors)}), "
                             f"got {len(door_segments)}")
        n_d = max(len(doors), r * (r - 1) // 2 if n_rooms is not None else 0) \
            if n_doors is None else int(n_doors)
        if n_d < len(doors):
            raise ValueError(f"n_doors: {n_d} is fewer than the plan's {len(doors)} doors")
        seg = np.zeros((n_d, 2, 2))
        d_rooms = np.full((n_d, 2), -1, np.int32)
        for i, ((a, b, _), (p0, p1)) in enumerate(zip(doors, door_segments, strict=True)):
            seg[i] = np.asarray([p0, p1], np.float64).reshape(2, 2)
            d_rooms[i] = (a, b)
    return Rooms(poly, area, np.concatenate([wr, np.full(w - len(wr), -1, np.int32)]), dw,
                 np.arange(r) < n, seg, d_rooms)


def rooms_of_scene(scene, *, n_rooms=None, n_vertices=None, n_walls=None,
                   n_doors=None) -> Rooms:
    """The :class:`Rooms` of a polygon-plan scene (rooms, doors with their jambs, the
    acoustic polygon's labels).

    Floor areas are those of the room interiors (wall centre-lines shrunk by half the
    wall thickness). ``n_doors``: see :func:`make_rooms`.
    """
    plan = scene.plan
    if plan.kind != "polygon":
        raise ValueError(f"scene: coupled rooms need a polygon plan, got {plan.kind!r}")
    wall_room = scene_geometry(scene)[5]
    polys = [np.asarray(r.polygon, np.float64) for r in plan.rooms]
    areas = [float(g.area) for g in plan._interior_geoms]
    doors = [(int(d.rooms[0]), int(d.rooms[1]), float(d.width)) for d in plan.doors]
    segs = [(tuple(d.p0), tuple(d.p1)) for d in plan.doors]
    return make_rooms(polys, areas, wall_room, doors, n_rooms=n_rooms, n_vertices=n_vertices,
                      n_walls=n_walls, door_segments=segs, n_doors=n_doors)


def room_of(xy, rooms: Rooms):
    """Index of the first room whose outline contains ``xy [2]`` (even-odd rule); -1 if none."""
    a = rooms.poly
    b = jnp.roll(rooms.poly, -1, axis=1)
    x, y = xy[0], xy[1]
    cond = (a[..., 1] > y) != (b[..., 1] > y)
    dy = jnp.where(cond, b[..., 1] - a[..., 1], 1.0)
    xc = a[..., 0] + (y - a[..., 1]) * (b[..., 0] - a[..., 0]) / dy
    inside = (jnp.sum(cond & (x < xc), axis=-1) % 2 == 1) & rooms.mask
    return jnp.where(jnp.any(inside), jnp.argmax(inside), -1)


def room_groups(rooms: Rooms, walls, height, wall_alpha, floor_alpha, ceil_alpha):
    """Per-room volumes ``[R]``, surfaces ``[R]``, axis-group areas ``[R, 3]`` (plan x,
    plan y, floor + ceiling; m^2) and their mean absorption ``[R, 3, B]`` (clipped to
    0.999), as :func:`jax_decay.decay_rates` takes them."""
    length = jnp.linalg.norm(walls.b - walls.a, axis=-1) * walls.mask  # [W]
    n_r = rooms.area.shape[0]
    onehot = (rooms.wall_room[:, None] == jnp.arange(n_r)[None]) & walls.mask[:, None]  # [W, R]
    w_area = onehot * (length * height)[:, None]  # [W, R]
    volume = rooms.area * height
    surface = jnp.sum(w_area, axis=0) + 2.0 * rooms.area  # [R]
    groups_a, groups_abs = [], []
    for comp in (0, 1):
        wgt = w_area * walls.normal[:, comp, None] ** 2  # [W, R]
        groups_a.append(jnp.sum(wgt, axis=0))
        groups_abs.append(wgt.T @ wall_alpha)  # [R, B]
    groups_a.append(2.0 * rooms.area)
    groups_abs.append(rooms.area[:, None] * (floor_alpha + ceil_alpha)[None])
    areas = jnp.stack(groups_a, axis=1)  # [R, 3]
    alphas = jnp.clip(jnp.stack(groups_abs, axis=1) / jnp.maximum(areas, 1e-9)[..., None],
                      0.0, 0.999)  # [R, 3, B]
    return volume, surface, areas, alphas


def room_params(rooms: Rooms, walls, height, wall_alpha, floor_alpha, ceil_alpha, air, *,
                c: float = 343.0, model: str = "fitzroy"):
    """Volumes ``[R]``, absorption areas ``[R, B]`` (m^2) and opening areas ``[R, R]`` (m^2).

    Each room's absorption area is ``A_i = 4 V_i delta_i / c`` with ``delta_i`` the
    room's own decay rate over its walls, floor and ceiling, air absorption included:
    ``'fitzroy'`` (default) or ``'eyring'`` (:func:`jax_decay.decay_rates`), or
    ``'directional'``: the mean over directions of :func:`jax_decay.directional_rates`
    (the direction-resolved model itself is :func:`directional_modes`).

    Args:
      rooms: :class:`Rooms`; walls: the layout's ``jax_ism.Walls``; height: metres.
      wall_alpha: ``[W, B]``; floor_alpha, ceil_alpha, air: ``[B]``.
    """
    volume, surface, areas, alphas = room_groups(rooms, walls, height, wall_alpha,
                                                 floor_alpha, ceil_alpha)
    if model == "directional":
        rate = jax.vmap(lambda v, a_, al: jnp.mean(directional_rates(v, a_, al, air, c),
                                                   axis=0))(volume, areas, alphas)
    else:
        rate = jax.vmap(lambda v, s_, a_, al: decay_rates(v, s_, a_, al, air, c, model))(
            volume, surface, areas, alphas)  # [R, B]
    a_eq = 4.0 * volume[:, None] * rate / c
    a_eq = jnp.where(rooms.mask[:, None], a_eq, 1.0)
    return volume, a_eq, rooms.door_width * height


def directional_modes(rooms: Rooms, walls, height, wall_alpha, floor_alpha, ceil_alpha, air,
                      *, c: float = 343.0, n_dir: int = 128):
    """Direction-resolved coupled rooms: decay rates ``[D, B, R]`` and mode shapes
    ``[D, B, R, R]`` (as :func:`coupled_modes`) of ``n_dir`` systems, one per direction.

    Sound travelling along ``u`` is absorbed in room ``i`` at the rate ``r_i(u)`` of
    :func:`jax_decay.directional_rates` (its hits on the room's plan-x / plan-y /
    floor + ceiling surfaces), i.e. ``A_i(u) = 4 V_i r_i(u) / c``, and keeps its direction
    through the doors (the openings ``S_ij`` are the same for all directions). Averaging
    the responses over ``u`` (:func:`directional_response`) gives, for a plan of one room,
    :func:`jax_decay.directional_density` exactly; every direction's system is passive, so
    no term grows.
    """
    volume, _, areas, alphas = room_groups(rooms, walls, height, wall_alpha, floor_alpha,
                                           ceil_alpha)
    rate = jax.vmap(lambda v, a_, al: directional_rates(v, a_, al, air, c, n_dir))(
        volume, areas, alphas)  # [R, D, B]
    a_eq = 4.0 * volume[:, None, None] * rate / c
    a_eq = jnp.where(rooms.mask[:, None, None], a_eq, 1.0)
    s_open = rooms.door_width * height
    return jax.vmap(lambda a: coupled_modes(volume, a, s_open, c), in_axes=1)(a_eq)


def plane_modes(rooms: Rooms, walls, height, wall_alpha, *, n_phi: int = 64):
    """In-plane coupled rooms of the 2.5-D tail (``jax_decay='2.5d'``): decay exponents per
    metre of horizontal travel ``[P, B, R]`` and mode shapes ``[P, B, R, R]`` of ``n_phi``
    systems, one per plan direction ``phi`` (:func:`jax_decay.plane_rates`).

    Floor and ceiling are the same everywhere and the doors span the full height, so the
    floor/ceiling reflections factor out exactly (:func:`jax_decay.layered_density` sums
    them image by image) and the rooms exchange energy in the plan: with ``E_i`` the energy
    per plan area of room ``i`` (area ``A_i``) and ``rho`` the horizontal distance
    travelled, ``A_i dE_i/drho = -A_i b_i(phi) E_i + sum_j (w_ij / pi) (E_j - E_i)``
    (a 2-D diffuse field crosses a door of width ``w`` at ``w / pi`` per metre; the mean
    horizontal speed ``pi c / 4`` of 3-D directions turns this into the 3-D balance's
    ``c S_ij / 4`` with ``S_ij = w h``). :func:`coupled_modes` solves it with ``c = 4``;
    :func:`directional_response` at ``t = rho`` gives the response (1/m^2), which for one
    room is ``<exp(-b(phi) rho)>_phi / A``.
    """
    volume, _, areas, alphas = room_groups(rooms, walls, height, wall_alpha,
                                           jnp.zeros(wall_alpha.shape[-1], wall_alpha.dtype),
                                           jnp.zeros(wall_alpha.shape[-1], wall_alpha.dtype))
    b = jax.vmap(lambda v, a_, al: plane_rates(v, a_, al, n_phi))(volume, areas, alphas)
    a_eq = rooms.area[:, None, None] * b  # [R, P, B] m
    a_eq = jnp.where(rooms.mask[:, None, None], a_eq, 1.0)
    return jax.vmap(lambda a: coupled_modes(rooms.area, a, rooms.door_width / jnp.pi, 4.0),
                    in_axes=1)(a_eq)


def directional_response(rates, phi, rcv_room, t):
    """Energy density ``[T, B, R]`` in ``rcv_room`` at times ``t [T]`` (s) after unit energy
    in each room ``S`` (last axis) at ``t = 0``, averaged over the directions of
    :func:`directional_modes` (J/m^3 per J).

    ``rcv_room``: a room index, or per band the weights ``[B, R]`` of the rooms the receiver
    hears (:func:`door_views`): the response is then ``sum_i w[b, i] G_iS``."""
    if jnp.ndim(rcv_room) == 0:
        w = phi[:, :, rcv_room, None, :] * phi  # [D, B, S, K]
    else:
        w = jnp.einsum("br,dbrk->dbk", rcv_room, phi)[:, :, None, :] * phi
    tp = jnp.clip(t, 0.0, None)
    out = jnp.zeros((t.shape[0], rates.shape[1], phi.shape[2]), rates.dtype)
    n_dir = rates.shape[0]
    for d0 in range(0, n_dir, 16):  # chunks: [T, 16, B, K] at a time
        e = jnp.exp(-rates[None, d0 : d0 + 16] * tp[:, None, None, None])
        out = out + jnp.einsum("tdbk,dbsk->tbs", e, w[d0 : d0 + 16])
    return out / n_dir


def coupled_modes(volume, a_eq, s_open, c: float):
    """Decay rates ``[B, R]`` (1/s, energy) and mode shapes ``[B, R, R]`` of the coupled rooms.

    ``G_RS(t) = sum_k phi[b, R, k] phi[b, S, k] exp(-rate[b, k] t)`` with
    ``phi = D^-1 Q`` (see the module docstring).
    """
    d = jnp.sqrt(volume)
    k_diag = a_eq.T + jnp.sum(s_open, axis=1)[None]  # [B, R]
    k_mat = jax.vmap(jnp.diag)(k_diag) - s_open[None]
    ks = k_mat / (d[None, :, None] * d[None, None, :])
    lam, q = jnp.linalg.eigh(ks)
    return 0.25 * c * lam, q / d[None, :, None]


def coupled_response(rates, phi, src_room, rcv_room, t):
    """Energy density ``[T, B]`` in ``rcv_room`` at times ``t [T]`` (s) after unit energy in
    ``src_room`` at ``t = 0`` (J/m^3 per J). Either room may instead be per-band weights
    ``[B, R]`` over the rooms (:func:`door_views`): ``sum_ij w_rcv[b, i] G_ij w_src[b, j]``."""
    def row(r):
        return phi[:, r, :] if jnp.ndim(r) == 0 else jnp.einsum("br,brk->bk", r, phi)

    w = row(rcv_room) * row(src_room)  # [B, K]
    tp = jnp.clip(t, 0.0, None)
    return jnp.einsum("bk,tbk->tb", w, jnp.exp(-rates[None] * tp[:, None, None]))


def door_solid_angle(p0, p1, z0, z1, point):
    """Solid angle (sr) of the vertical rectangle over the plan segment ``p0 -> p1`` ``[2]``
    between heights ``z0 < z1`` (m), seen from ``point [3]``: the sum of the four
    corner-rectangle terms ``atan(a b / (d sqrt(d^2 + a^2 + b^2)))`` (signed offsets ``a``
    along the segment, ``b`` in height, ``d`` the distance to its plane; exact)."""
    seg = p1 - p0
    e = seg / jnp.maximum(jnp.linalg.norm(seg), 1e-12)
    rel = point[:2] - p0
    u = rel @ e
    d = jnp.maximum(jnp.abs(rel[0] * e[1] - rel[1] * e[0]), 1e-9)
    w = jnp.linalg.norm(seg)

    def corner(a, b):
        return jnp.arctan(a * b / (d * jnp.sqrt(d**2 + a**2 + b**2)))

    a1, a2 = -u, w - u
    b1, b2 = z0 - point[2], z1 - point[2]
    return corner(a2, b2) - corner(a1, b2) - corner(a2, b1) + corner(a1, b1)


def door_views(rooms: Rooms, walls, height, floor_alpha, ceil_alpha, point, room,
               n_images: int = 16, plane: bool = False):
    """Per band the share ``[B, R]`` of the directions around ``point [3]`` (in ``room``)
    that look into each room: the room-coupling weights of a receiver (or, reciprocally,
    of a source's emission) for the coupled-room tail (``door_coupling``).

    A diffuse field of energy density ``E_j`` has the radiance ``c E_j / (4 pi)``, so a
    receiver that sees room ``j`` through a door of solid angle ``Omega`` receives
    ``E_j Omega / (4 pi)`` from it, and the directions it covers no longer see ``room``
    (Kuttruff, "Room Acoustics", 5th ed., 2009, sec. 5.1 (radiance of the diffuse field)
    and 5.7 (coupled rooms); the view factors of acoustic radiosity). A full-height door
    seen through the floor and ceiling of ``room`` (vertical walls, one floor and ceiling)
    is an infinite vertical strip: its images ``m`` (``|m|`` alternating floor / ceiling
    reflections, ``m < 0`` starting with the floor) count with the product ``rho_m`` of
    their ``1 - alpha``: ``w[j] = sum_{doors to j} sum_m rho_m Omega_m / (4 pi)`` (``|m| <=
    n_images``), ``w[room] = 1 - sum_{j != room} w[j]``. Only doors of ``room`` whose
    midpoint ``point`` sees past the walls count (a door partly hidden by a corner counts
    whole or not at all); the doors' depth (wall thickness) is ignored. For a source the
    same weights split its emitted energy between the rooms, so
    ``E = sum_ij w_rcv[i] G_ij w_src[j]`` stays reciprocal (``G`` is symmetric).
    ``plane=True`` (the in-plane response of the ``'2.5d'`` tail, whose floor/ceiling
    reflections are summed image by image elsewhere): the door's plan angle ``theta``
    instead, ``theta / (2 pi)`` in every band (the strip's limit ``sum_m Omega_m / (4 pi)``
    with ``rho_m = 1``).

    Args:
      rooms: :class:`Rooms` with ``door_seg`` / ``door_rooms`` (:func:`rooms_of_scene`).
      walls: the layout's ``jax_ism.Walls``; height: room height (m).
      floor_alpha, ceil_alpha: ``[B]`` energy absorption (clipped to 0.999).
      point: ``[3]`` metres; room: its room index (int, may be traced).
      n_images: floor/ceiling images of the door on each side (static).
    """
    if rooms.door_seg is None or rooms.door_rooms is None:
        raise ValueError("rooms: door views need the doors' jambs (Rooms.door_seg, e.g. from "
                         "rooms_of_scene or make_rooms(door_segments=...))")
    n_r = rooms.area.shape[0]
    seg = rooms.door_seg
    ra, rb = rooms.door_rooms[:, 0], rooms.door_rooms[:, 1]
    m = np.arange(-int(n_images), int(n_images) + 1)
    n_floor = np.where(m < 0, (-m + 1) // 2, m // 2)
    n_ceil = np.abs(m) - n_floor
    lf = jnp.log1p(-jnp.clip(floor_alpha, 0.0, 0.999))
    lc = jnp.log1p(-jnp.clip(ceil_alpha, 0.0, 0.999))
    rho = jnp.exp(jnp.asarray(n_floor)[:, None] * lf[None]
                  + jnp.asarray(n_ceil)[:, None] * lc[None])  # [I, B]
    z0 = jnp.asarray(m) * height  # image m spans [m h, (m + 1) h]

    def one_door(p):
        if plane:
            a, b = p[0] - point[:2], p[1] - point[:2]
            theta = jnp.abs(jnp.arctan2(a[0] * b[1] - a[1] * b[0], a @ b))
            return jnp.broadcast_to(theta / (2.0 * jnp.pi), rho.shape[1:])
        omega = jax.vmap(lambda a: door_solid_angle(p[0], p[1], a, a + height, point))(z0)
        return omega @ rho / (4.0 * jnp.pi)  # [B]

    share = jax.vmap(one_door)(seg)  # [N, B]
    mid = 0.5 * (seg[:, 0] + seg[:, 1])
    seen = segment_clear(jnp.broadcast_to(point[:2], mid.shape), mid, walls)
    mine = (ra >= 0) & ((ra == room) | (rb == room)) & seen
    share = jnp.where(mine[:, None], share, 0.0)
    other = jnp.where(ra == room, rb, ra)
    to = (other[:, None] == jnp.arange(n_r)[None]).astype(share.dtype)  # [N, R]
    here = (jnp.arange(n_r) == room).astype(share.dtype)  # [R]
    w = share.T @ to  # [B, R], 0 at ``room`` (a door joins two different rooms)
    return w + (1.0 - jnp.sum(w, axis=1, keepdims=True)) * here[None]
