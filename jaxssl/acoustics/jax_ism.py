"""Horizontal image sources with visibility for extruded (2.5-D) polygon rooms, in JAX.

A room is a simple polygon (its walls are full-height vertical segments)
extruded between a floor (z = 0) and a ceiling (z = H). Because the walls are
vertical and the floor/ceiling horizontal, a 3-D image source factorises into
a horizontal part (a sequence of wall reflections of the source's plan
position) and a vertical part (an alternating floor/ceiling sequence, which is
always valid), and a 3-D path is valid exactly when its plan-view projection
is: the plan path's legs fold back into ``0 < z < H`` at every wall hit.

Horizontal candidates are *all* wall sequences up to order ``K`` without
immediate repeats, enumerated once as static NumPy index tables
(:func:`sequence_table`). Each candidate is checked as in pyroomacoustics'
depth-first non-convex image-source method (``Room::is_visible_dfs`` /
``is_obstructed_dfs`` in libroom 0.10.1):

* generation: the parent image must lie strictly on the room side of the next
  reflecting wall (``Wall::reflect`` returning 1);
* the receiver must see the last image *through* the last wall: the segment
  receiver -> image hits the generating wall inside its extent, and so on
  back to the source (every leg hits its reflecting segment);
* no leg crosses another wall (intersections at the leg's end points and on
  the generating wall itself do not count; touching a wall's end counts).

Everything works on fixed-size candidate arrays with masks; candidates that
pass the cheap hit test are compacted into ``cap`` slots (overflow is a flag)
before the more expensive obstruction test.

References: J. Borish, "Extension of the image model to arbitrary polyhedra",
JASA 75(6), 1984; R. Scheibler et al., "Pyroomacoustics", ICASSP 2018
(libroom ``image_sources_dfs``).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Walls",
    "array_disc",
    "intersect",
    "compact",
    "wall_segments",
    "sequence_table",
    "vertical_table",
    "horizontal_images",
    "hit_test",
    "beam_test",
    "order_ranges",
    "source_candidates",
    "source_counts",
    "hit_counts",
    "visible_candidates",
    "TOL_BEAM",
    "BeamSet",
    "clip_to_beam",
    "beam_lengths",
    "beam_sources",
    "beam_subset",
    "beam_visible",
]

#: Geometric tolerance in metres (pyroomacoustics' ``libroom_eps``).
EPS = 1e-5


class Walls(NamedTuple):
    """Walls of a plan as padded 2-D segments.

    Attributes:
      a, b: ``[W, 2]`` metres, segment end points (edge ``i`` runs from corner
        ``i`` to corner ``i + 1`` of a counter-clockwise polygon).
      normal: ``[W, 2]`` outward unit normals.
      mask: ``[W]`` bool, ``False`` for padding walls.
    """

    a: jax.Array
    b: jax.Array
    normal: jax.Array
    mask: jax.Array


def wall_segments(corners, n_walls: int | None = None) -> Walls:
    """Walls of a counter-clockwise polygon, padded to ``n_walls`` (NumPy, float64).

    Args:
      corners: ``[k, 2]`` metres, counter-clockwise.
      n_walls: padded wall count (``>= k``); default ``k``.

    Returns:
      :class:`Walls` of NumPy arrays (padding walls are far-away, zero-length
      and masked).
    """
    c = np.asarray(corners, np.float64)
    k = c.shape[0]
    n = k if n_walls is None else int(n_walls)
    if n < k:
        raise ValueError(f"n_walls: {n} is less than the polygon's {k} walls")
    a = c
    b = np.roll(c, -1, axis=0)
    e = b - a
    length = np.linalg.norm(e, axis=1)
    if np.any(length <= EPS):
        raise ValueError("corners: repeated consecutive corners (zero-length wall)")
    normal = np.stack([e[:, 1], -e[:, 0]], axis=1) / length[:, None]
    pad = n - k
    far = np.full((pad, 2), 1e6)
    nrm = np.tile([[1.0, 0.0]], (pad, 1))
    return Walls(
        a=np.concatenate([a, far]),
        b=np.concatenate([b, far]),
        normal=np.concatenate([normal, nrm]),
        mask=np.concatenate([np.ones(k, bool), np.zeros(pad, bool)]),
    )


@functools.lru_cache(maxsize=32)
def sequence_table(n_walls: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """All wall sequences of length ``0..order`` without immediate repeats.

    Args:
      n_walls: number of (padded) walls ``W``.
      order: maximum horizontal reflection order ``K``.

    Returns:
      ``(seq, length)``: ``seq [C, max(K, 1)]`` int32 wall indices in
      reflection order (source side first), ``-1`` past ``length``;
      ``length [C]`` int32. ``C = 1 + W + W(W-1) + ... + W(W-1)^(K-1)``.
    """
    width = max(order, 1)
    rows = [np.full((1, width), -1, np.int32)]
    lengths = [np.zeros(1, np.int32)]
    prev = np.full((1, 0), -1, np.int32)
    for level in range(order):
        w = np.arange(n_walls, dtype=np.int32)
        if level == 0:
            cur = w[:, None]
        else:
            rep = np.repeat(prev, n_walls, axis=0)
            nxt = np.tile(w, prev.shape[0])
            keep = rep[:, -1] != nxt
            cur = np.concatenate([rep[keep], nxt[keep, None]], axis=1)
        padded = np.full((cur.shape[0], width), -1, np.int32)
        padded[:, : cur.shape[1]] = cur
        rows.append(padded)
        lengths.append(np.full(cur.shape[0], level + 1, np.int32))
        prev = cur
    seq = np.concatenate(rows)
    seq.setflags(write=False)
    length = np.concatenate(lengths)
    length.setflags(write=False)
    return seq, length


def array_disc(mic_xyz):
    """Plan-view centre ``[2]`` and radius (m, plus 1 mm) of a set of mics ``[M, 3]``."""
    c = jnp.mean(mic_xyz[:, :2], axis=0)
    return c, jnp.max(jnp.linalg.norm(mic_xyz[:, :2] - c, axis=-1)) + 1e-3


@functools.lru_cache(maxsize=32)
def vertical_table(order: int) -> tuple[tuple[str, ...], ...]:
    """Floor/ceiling reflection sequences of length ``0..order`` ('F'/'C', alternating)."""
    out = [()]
    for v in range(1, order + 1):
        for first in ("F", "C"):
            s = [first]
            while len(s) < v:
                s.append("C" if s[-1] == "F" else "F")
            out.append(tuple(s))
    return tuple(out)


def vertical_images(z0, height, order: int):
    """Vertical image heights and floor/ceiling counts.

    Args:
      z0: source height (metres).
      height: ceiling height (metres).
      order: maximum order.

    Returns:
      ``(z [V], n_floor [V], n_ceil [V])`` with ``V = 2 * order + 1``.
    """
    zs, nf, nc = [], [], []
    for s in vertical_table(order):
        z = z0
        for r in s:
            z = -z if r == "F" else 2.0 * height - z
        zs.append(z)
        nf.append(s.count("F"))
        nc.append(s.count("C"))
    return jnp.stack(jnp.broadcast_arrays(*zs)), np.array(nf), np.array(nc)


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _dot(u, v):
    """``sum(u * v, -1)`` of plan-view vectors ``[..., 2]``, written out: XLA's CPU reduce
    fusions are ~10x slower on a length-2 axis than the two products."""
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def intersect(p, q, a, b):
    """Crossing ``p + t (q - p) = a + s (b - a)``: ``(t, s, ok, tol_t, tol_s)``.

    ``tol_t``/``tol_s`` are :data:`EPS` metres expressed in each segment's parameter.
    """
    d = q - p
    e = b - a
    den = _cross(d, e)
    ok = jnp.abs(den) > 1e-12
    safe = jnp.where(ok, den, 1.0)
    ap = a - p
    t = _cross(ap, e) / safe
    s = _cross(ap, d) / safe
    len_d = jnp.sqrt(_dot(d, d))
    len_e = jnp.sqrt(_dot(e, e))
    tol_t = EPS / jnp.maximum(len_d, EPS)
    tol_s = EPS / jnp.maximum(len_e, EPS)
    return t, s, ok, tol_t, tol_s


def horizontal_images(src_xy, walls: Walls, seq, length):
    """Plan-view images of one source for every candidate sequence.

    Args:
      src_xy: ``[2]`` metres.
      walls: :class:`Walls`.
      seq, length: from :func:`sequence_table`.

    Returns:
      ``(imgs [K + 1, C, 2], gen_ok [C])``: ``imgs[l]`` is the image after
      ``min(l, length)`` reflections; ``gen_ok`` is the generation condition
      (each parent on the room side of the next wall, no padding walls).
    """
    n_cand, width = seq.shape
    order = int(np.max(length)) if len(length) else 0
    p = jnp.broadcast_to(src_xy, (n_cand, 2))
    imgs = [p]
    ok = jnp.ones(n_cand, bool)
    for level in range(order):
        act = length > level
        w = jnp.maximum(seq[:, level], 0)
        a = walls.a[w]
        n = walls.normal[w]
        dist = _dot(n, a - p)
        new = p + 2.0 * dist[:, None] * n
        ok = ok & (~act | ((dist > EPS) & walls.mask[w]))
        p = jnp.where(act[:, None], new, p)
        imgs.append(p)
    while len(imgs) < width + 1:
        imgs.append(p)
    return jnp.stack(imgs), ok


def hit_test(mic_xy, imgs, walls: Walls, seq, length, gen_ok):
    """Receiver-to-source hit test of every candidate (no obstruction yet).

    Args:
      mic_xy: ``[2]`` metres.
      imgs, gen_ok: from :func:`horizontal_images`.
      walls, seq, length: as there.

    Returns:
      ``(ok [C], hits [K + 1, C, 2])``: ``hits[l]`` (``1 <= l <= length``) is
      where the path reflects on its ``l``-th wall; ``hits[0]`` is unused.
    """
    n_cand, width = seq.shape
    order = int(np.max(length)) if len(length) else 0
    p = jnp.broadcast_to(mic_xy, (n_cand, 2))
    ok = gen_ok
    hits = [p] * (width + 1)
    for level in range(order, 0, -1):
        act = length >= level
        w = jnp.maximum(seq[:, level - 1], 0)
        img = imgs[level]
        t, s, good, tt, ts = intersect(p, img, walls.a[w], walls.b[w])
        hit = good & (t >= -tt) & (t <= 1 + tt) & (s >= -ts) & (s <= 1 + ts)
        ok = ok & (~act | hit)
        x = p + t[:, None] * (img - p)
        p = jnp.where(act[:, None], x, p)
        hits[level] = p
    return ok, jnp.stack(hits)


def _blocked(pa, pb, walls: Walls, exclude):
    """Whether open segments ``pa -> pb`` ``[N, 2]`` cross a wall other than ``exclude [N]``."""
    t, s, good, tt, ts = intersect(pa[:, None, :], pb[:, None, :], walls.a[None], walls.b[None])
    cross = good & (t > tt) & (t < 1 - tt) & (s >= -ts) & (s <= 1 + ts) & walls.mask[None]
    cross = cross & (jnp.arange(walls.a.shape[0])[None] != exclude[:, None])
    return jnp.any(cross, axis=-1)


def beam_test(imgs, walls: Walls, seq, length):
    """Receiver-independent necessary condition for each candidate: ``[C]`` bool.

    For every level ``l >= 2`` the wall ``w_l`` must meet the beam of image
    ``I_{l-1}`` through the window ``w_{l-1}``: the cone from ``I_{l-1}``
    spanned by the window's end points, on the room side of the window's
    line (separating-axis test with the cone's two edges and the window
    line, so it only rejects candidates that cannot pass :func:`hit_test`
    for any receiver). Computed once per source, it removes most long
    sequences before the per-receiver work.

    References: P. Heckbert, P. Hanrahan, "Beam tracing polygonal objects",
    SIGGRAPH 1984; Funkhouser et al., "A beam tracing method for interactive
    architectural acoustics", JASA 115(2), 2004.
    """
    order = int(np.max(length)) if len(length) else 0
    ok = jnp.ones(seq.shape[0], bool)
    for level in range(2, order + 1):
        act = length >= level
        wp = jnp.maximum(seq[:, level - 2], 0)
        wn = jnp.maximum(seq[:, level - 1], 0)
        apex = imgs[level - 1]
        u = walls.a[wp] - apex
        v = walls.b[wp] - apex
        flip = _cross(u, v) < 0
        u, v = jnp.where(flip[:, None], v, u), jnp.where(flip[:, None], u, v)
        qa = walls.a[wn] - apex
        qb = walls.b[wn] - apex
        tol = 1e-4  # m^2: keep anything near the cone's edges
        out_u = (_cross(u, qa) < -tol) & (_cross(u, qb) < -tol)
        out_v = (_cross(qa, v) < -tol) & (_cross(qb, v) < -tol)
        nrm = walls.normal[wp]
        a0 = walls.a[wp]
        # both end points on the outer side of the window line (the image's side)
        behind = (_dot(nrm, walls.a[wn] - a0) > EPS) & \
                 (_dot(nrm, walls.b[wn] - a0) > EPS)
        ok = ok & (~act | ~(out_u | out_v | behind))
    return ok


def order_ranges(length) -> list[tuple[int, int]]:
    """``[(start, stop)]`` per horizontal order: candidates of order ``k`` are contiguous."""
    length = np.asarray(length)
    return [(int(np.searchsorted(length, k, "left")), int(np.searchsorted(length, k, "right")))
            for k in range(int(length.max()) + 1)]


def _compact_orders(ok, ranges, caps):
    """The first ``caps[k]`` passing candidates of each order range, in index order.

    Returns ``(idx [sum(caps)] int32, valid [sum(caps)] bool, overflow bool)``; slots beyond
    an order's count point at the range start and are invalid; ``overflow`` is set when an
    order had more passing candidates than slots (:func:`compact`).
    """
    idx_parts, valid_parts = [], []
    overflow = jnp.zeros((), bool)
    for (a, b), cap in zip(ranges, caps, strict=True):
        ix, valid, ovf = compact(ok[a:b], cap)
        idx_parts.append(ix + a)
        valid_parts.append(valid)
        overflow = overflow | ovf
    return jnp.concatenate(idx_parts), jnp.concatenate(valid_parts), overflow


def source_candidates(src_xy, walls: Walls, seq, length, src_caps):
    """Per-source compaction of the candidates passing generation and beam tests.

    Args:
      src_xy: ``[2]``; walls, seq, length: as in :func:`horizontal_images`.
      src_caps: static slots per horizontal order.

    Returns:
      ``(idx [N], seq_c [N, K], length_c [N] (static NumPy), imgs_c [K + 1, N, 2],
      ok_c [N], overflow)``: the candidates ``idx`` of the full table, grouped
      by order with ``src_caps[k]`` slots each.
    """
    imgs, gen_ok = horizontal_images(src_xy, walls, seq, length)
    ok = gen_ok & beam_test(imgs, walls, seq, length)
    idx, ok_c, overflow = _compact_orders(ok, order_ranges(length), src_caps)
    len_c = np.concatenate([np.full(cap, k, np.int32) for k, cap in enumerate(src_caps)])
    return (idx, jnp.asarray(seq)[idx], len_c, imgs[:, idx], ok_c, overflow)


def source_counts(src_xy, walls: Walls, seq, length):
    """Candidates per horizontal order passing generation + beam tests, ``[K + 1]``."""
    imgs, gen_ok = horizontal_images(src_xy, walls, seq, length)
    ok = gen_ok & beam_test(imgs, walls, seq, length)
    return jnp.stack([jnp.sum(ok[a:b]) for a, b in order_ranges(length)]).astype(jnp.int32)


def hit_counts(mic_xy, src_xy, walls: Walls, seq, length):
    """Number of candidates of each horizontal order passing the hit test, ``[K + 1]`` int32.

    Cheap (no obstruction test); used to size the ``caps`` of :func:`visible_candidates`.
    """
    imgs, gen_ok = horizontal_images(src_xy, walls, seq, length)
    ok, _ = hit_test(mic_xy, imgs, walls, seq, length, gen_ok)
    return jnp.stack([jnp.sum(ok[a:b]) for a, b in order_ranges(length)]).astype(jnp.int32)


def visible_candidates(mic_xy, src_xy, imgs, gen_ok, walls: Walls, seq, length, caps):
    """Compacted indices of the horizontal candidates visible from one receiver.

    Args:
      mic_xy, src_xy: ``[2]`` metres.
      imgs, gen_ok: from :func:`horizontal_images` for ``src_xy``.
      walls, seq, length: as there.
      caps: static slots per horizontal order ``k = 0..K`` for the candidates
        passing the hit test (an int: the same for every order).

    Returns:
      ``(idx [N] int32, valid [N] bool, overflow bool)`` with ``N = sum(caps)``,
      slots grouped by order: ``seq[idx[valid]]`` are the visible sequences;
      ``overflow`` is set when more candidates of some order passed the hit
      test than it has slots (images may then be missing).
    """
    ok, hits = hit_test(mic_xy, imgs, walls, seq, length, gen_ok)
    ranges = order_ranges(length)
    if isinstance(caps, int):
        caps = (caps,) * len(ranges)
    idx, valid, overflow = _compact_orders(ok, ranges, caps)
    n_slots = idx.shape[0]
    h = hits[:, idx]  # [K + 1, N, 2]
    ln = jnp.asarray(length)[idx]
    sq = jnp.asarray(seq)[idx]
    width = seq.shape[1]
    order = len(ranges) - 1
    mic = jnp.broadcast_to(mic_xy, (n_slots, 2))
    src = jnp.broadcast_to(src_xy, (n_slots, 2))
    blocked = jnp.zeros(n_slots, bool)
    for leg in range(order + 1):
        act = ln >= leg
        start = src if leg == 0 else h[leg]
        end = jnp.where((ln >= leg + 1)[:, None], h[min(leg + 1, width)], mic)
        excl = jnp.full(n_slots, -1, jnp.int32) if leg == 0 else sq[:, leg - 1]
        blocked = blocked | (act & _blocked(start, end, walls, excl))
    return idx, valid & ~blocked, overflow


# ----------------------------------------------------------------------------- beam tracing

#: Margin (metres) of the beam clipping: windows and wedges are widened by this much, so
#: the beam sets are supersets of the exact (pyroomacoustics-tolerance) visible sets.
TOL_BEAM = 1e-4


class BeamSet(NamedTuple):
    """Candidate image sequences of one source with their beams, grouped by order.

    Attributes:
      imgs: ``[K + 1, N, 2]`` image after ``min(l, length)`` reflections (as
        :func:`horizontal_images`).
      seq: ``[N, max(K, 1)]`` int32 wall indices, ``-1`` past the order.
      win_a, win_b: ``[N, 2]`` end points of the clipped window on the last wall:
        the part of the wall the image's beam passes through (unused for order 0).
      ok: ``[N]`` bool, slot holds a candidate.

    The orders of the slots (``length``) are static and returned separately.
    """

    imgs: jax.Array
    seq: jax.Array
    win_a: jax.Array
    win_b: jax.Array
    ok: jax.Array


def _lin_clip(lo, hi, feas, f0, g, tol):
    """Intersect ``[lo, hi]`` with ``{s : f0 + s g >= -tol}``."""
    tiny = 1e-12
    pos = g > tiny
    neg = g < -tiny
    root = (-tol - f0) / jnp.where(pos | neg, g, 1.0)
    lo = jnp.where(pos, jnp.maximum(lo, root), lo)
    hi = jnp.where(neg, jnp.minimum(hi, root), hi)
    feas = feas & (pos | neg | (f0 >= -tol))
    return lo, hi, feas


def clip_to_beam(a, b, apex, wa, wb, line_a, line_n):
    """The part of segments ``a -> b`` inside beams (broadcasting ``[..., 2]``).

    A beam is the wedge from ``apex`` spanned by the window ``wa, wb`` on the room side
    (``n . (x - line_a) <= 0``) of the window's wall line. Margins of
    :data:`TOL_BEAM` make the result a superset.

    Returns:
      ``(lo, hi, nonempty)``: the kept part is ``a + s (b - a)``, ``lo <= s <= hi``.
    """
    d = b - a
    len_d = jnp.sqrt(_dot(d, d))
    ts = TOL_BEAM / jnp.maximum(len_d, EPS)
    lo = -ts
    hi = 1.0 + ts
    feas = jnp.ones(lo.shape, bool)
    e1 = wa - apex
    e2 = wb - apex
    flip = _cross(e1, e2) < 0
    e1, e2 = jnp.where(flip[..., None], e2, e1), jnp.where(flip[..., None], e1, e2)
    ap = a - apex
    n1 = jnp.sqrt(_dot(e1, e1))
    n2 = jnp.sqrt(_dot(e2, e2))
    lo, hi, feas = _lin_clip(lo, hi, feas, _cross(e1, ap), _cross(e1, d), TOL_BEAM * n1)
    lo, hi, feas = _lin_clip(lo, hi, feas, _cross(ap, e2), _cross(d, e2), TOL_BEAM * n2)
    lo, hi, feas = _lin_clip(lo, hi, feas, -_dot(line_n, a - line_a),
                             -_dot(line_n, d), TOL_BEAM)
    return lo, hi, feas & (hi >= lo)


def compact(ok, cap: int):
    """The first ``cap`` true entries of ``ok [n]``: ``(idx [cap], valid [cap], overflow)``.

    Slots past the count hold index 0. A running count places each true entry in its slot
    (one scatter; ~10x faster on CPU than ``top_k`` over 20k candidates, same result).
    """
    n = ok.shape[0]
    count = jnp.sum(ok)
    slot = jnp.cumsum(ok.astype(jnp.int32)) - 1
    slot = jnp.where(ok & (slot < cap), slot, cap)  # out of range -> dropped
    ix = jnp.zeros(cap, jnp.int32).at[slot].set(jnp.arange(n, dtype=jnp.int32), mode="drop")
    return ix, jnp.arange(cap) < count, count > cap


def beam_lengths(caps) -> np.ndarray:
    """Static order of each slot of a :class:`BeamSet` with ``caps[k]`` slots per order."""
    return np.concatenate([np.full(int(c), k, np.int32) for k, c in enumerate(caps)])


def beam_sources(src_xy, walls: Walls, order: int, caps, *, counts_only: bool = False):
    """Image sources of one source by order-by-order beam tracing (no receiver yet).

    Order ``k + 1`` candidates are the ``caps[k]`` order-``k`` survivors times every
    wall: a child is kept when its parent image lies strictly on the room side of the new
    wall (generation) and the new wall meets the parent's beam (the wall is clipped to
    it: :func:`clip_to_beam`); survivors are compacted into ``caps[k + 1]`` slots. The
    per-order work is ``caps[k] x W`` instead of the ``W (W - 1)^k`` of
    :func:`sequence_table`. The sets are supersets of the visible images of any
    receiver (exact: a receiver sees the image only through every window).

    Args:
      src_xy: ``[2]`` metres.
      walls: :class:`Walls`.
      order: maximum horizontal order ``K``.
      caps: static slots per order ``k = 0..K`` (``caps[0]`` is 1).
      counts_only: return only the survivor count per order ``[K + 1]``.

    Returns:
      ``(BeamSet, overflow)`` with ``sum(caps)`` slots (orders from
      :func:`beam_lengths`), or the counts.

    References: P. Heckbert, P. Hanrahan, "Beam tracing polygonal objects", SIGGRAPH
    1984; T. Funkhouser et al., JASA 115(2), 2004.
    """
    caps = tuple(int(c) for c in caps)
    width = max(order, 1)
    n_w = walls.a.shape[0]
    dtype = walls.a.dtype
    img0 = jnp.broadcast_to(src_xy.astype(dtype), (1, 2))
    chain = jnp.broadcast_to(img0, (order + 1, 1, 2))
    cur = BeamSet(chain, jnp.full((1, width), -1, jnp.int32), img0, img0,
                  jnp.ones(1, bool))
    parts = [cur]
    counts = [jnp.ones((), jnp.int32)]
    overflow = jnp.zeros((), bool)
    for level in range(1, order + 1):
        par = cur
        p_img = par.imgs[level - 1]  # [P, 2]
        n_p = p_img.shape[0]
        wa = walls.a[None]  # [1, W, 2]
        wb = walls.b[None]
        wn = walls.normal[None]
        dist = _dot(wn, wa - p_img[:, None])  # [P, W]
        ok = par.ok[:, None] & walls.mask[None] & (dist > EPS)
        if level >= 2:
            last = par.seq[:, level - 2]
            ok = ok & (jnp.arange(n_w)[None] != last[:, None])
            lo, hi, feas = clip_to_beam(wa, wb, p_img[:, None], par.win_a[:, None],
                                        par.win_b[:, None], walls.a[last][:, None],
                                        walls.normal[last][:, None])
            ok = ok & feas
        else:
            lo = jnp.zeros((n_p, n_w), dtype)
            hi = jnp.ones((n_p, n_w), dtype)
        count = jnp.sum(ok).astype(jnp.int32)
        counts.append(count)
        if counts_only and level == order:
            break
        flat = ok.reshape(-1)
        cap = caps[level] if not counts_only else flat.shape[0]
        ix, valid, ovf = compact(flat, cap)
        overflow = overflow | ovf
        pi, wi = ix // n_w, ix % n_w
        d = walls.b[wi] - walls.a[wi]
        l_sel = lo.reshape(-1)[ix][:, None]
        h_sel = hi.reshape(-1)[ix][:, None]
        new_img = p_img[pi] + 2.0 * dist.reshape(-1)[ix][:, None] * walls.normal[wi]
        chain = par.imgs[:, pi]
        chain = jnp.concatenate([chain[:level], jnp.broadcast_to(
            new_img, (order + 1 - level,) + new_img.shape)], axis=0)
        seq = par.seq[pi].at[:, level - 1].set(wi.astype(jnp.int32))
        cur = BeamSet(chain, seq, walls.a[wi] + l_sel * d, walls.a[wi] + h_sel * d,
                      valid & ok.reshape(-1)[ix])
        parts.append(cur)
    if counts_only:
        return jnp.stack(counts)
    out = BeamSet(*(jnp.concatenate([getattr(p, f) for p in parts], axis=1 if f == "imgs"
                                    else 0) for f in BeamSet._fields))
    return out, overflow


def beam_subset(bset: BeamSet, walls: Walls, caps_in, centre, radius, caps_out, *,
                counts_only: bool = False):
    """Candidates whose beam meets a disc (the mic array), compacted per order.

    Superset test: the disc (``centre``, ``radius``) reaches each of the beam's three
    boundaries (the wedge's two edges, the room side of the last wall's line) within
    ``radius`` plus a margin.

    Args:
      bset: from :func:`beam_sources` with ``caps_in`` slots per order.
      walls: :class:`Walls`.
      centre: ``[2]`` disc centre; radius: metres.
      caps_out: static slots per order of the result.

    Returns:
      ``(BeamSet, overflow)`` with ``sum(caps_out)`` slots, or the counts ``[K + 1]``.
    """
    lengths = beam_lengths(caps_in)
    k_img = jnp.take_along_axis(bset.imgs, jnp.asarray(lengths)[None, :, None], axis=0)[0]
    e1 = bset.win_a - k_img
    e2 = bset.win_b - k_img
    flip = _cross(e1, e2) < 0
    e1, e2 = jnp.where(flip[:, None], e2, e1), jnp.where(flip[:, None], e1, e2)
    c = centre - k_img
    tol = radius + TOL_BEAM
    n1 = jnp.maximum(jnp.sqrt(_dot(e1, e1)), EPS)
    n2 = jnp.maximum(jnp.sqrt(_dot(e2, e2)), EPS)
    last = jnp.maximum(jnp.take_along_axis(
        bset.seq, np.maximum(lengths - 1, 0)[:, None], axis=1)[:, 0], 0)
    side = _dot(walls.normal[last], centre - walls.a[last])
    ok = (_cross(e1, c) / n1 >= -tol) & (_cross(c, e2) / n2 >= -tol) & (side <= tol)
    ok = bset.ok & (ok | (jnp.asarray(lengths) == 0))
    ranges = order_ranges(lengths)
    if counts_only:
        return jnp.stack([jnp.sum(ok[a:b]) for a, b in ranges]).astype(jnp.int32)
    idx, valid, overflow = _compact_orders(ok, ranges, tuple(int(c_) for c_ in caps_out))
    out = BeamSet(bset.imgs[:, idx], bset.seq[idx], bset.win_a[idx], bset.win_b[idx], valid)
    return out, overflow


def beam_visible(mic_xy, src_xy, bset: BeamSet, walls: Walls, lengths):
    """Exact visibility (hit and obstruction tests) of every slot of a beam set, ``[N]`` bool.

    Same tests and tolerances as :func:`visible_candidates` (pyroomacoustics' DFS), with
    the legs of each order tested only up to that order.

    Args:
      mic_xy, src_xy: ``[2]`` metres.
      bset: a :class:`BeamSet`; lengths: its static slot orders (:func:`beam_lengths`).
    """
    ok, hits = hit_test(mic_xy, bset.imgs, walls, bset.seq, lengths, bset.ok)
    width = bset.seq.shape[1]
    blocked = []
    for k, (a, b) in enumerate(order_ranges(lengths)):
        n = b - a
        if n == 0:
            continue
        h = hits[:, a:b]
        sq = bset.seq[a:b]
        blk = jnp.zeros(n, bool)
        for leg in range(k + 1):
            start = jnp.broadcast_to(src_xy, (n, 2)) if leg == 0 else h[leg]
            end = h[min(leg + 1, width)] if leg < k else jnp.broadcast_to(mic_xy, (n, 2))
            excl = jnp.full(n, -1, jnp.int32) if leg == 0 else sq[:, leg - 1]
            blk = blk | _blocked(start, end, walls, excl)
        blocked.append(blk)
    return ok & ~jnp.concatenate(blocked)
