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


def _intersect(p, q, a, b):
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
    len_d = jnp.sqrt(jnp.sum(d * d, axis=-1))
    len_e = jnp.sqrt(jnp.sum(e * e, axis=-1))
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
        dist = jnp.sum(n * (a - p), axis=-1)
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
        t, s, good, tt, ts = _intersect(p, img, walls.a[w], walls.b[w])
        hit = good & (t >= -tt) & (t <= 1 + tt) & (s >= -ts) & (s <= 1 + ts)
        ok = ok & (~act | hit)
        x = p + t[:, None] * (img - p)
        p = jnp.where(act[:, None], x, p)
        hits[level] = p
    return ok, jnp.stack(hits)


def _blocked(pa, pb, walls: Walls, exclude):
    """Whether open segments ``pa -> pb`` ``[N, 2]`` cross a wall other than ``exclude [N]``."""
    t, s, good, tt, ts = _intersect(pa[:, None, :], pb[:, None, :], walls.a[None], walls.b[None])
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
        behind = (jnp.sum(nrm * (walls.a[wn] - a0), -1) > EPS) & \
                 (jnp.sum(nrm * (walls.b[wn] - a0), -1) > EPS)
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
    order had more passing candidates than slots. (``top_k`` compiles far faster than
    ``nonzero``.)
    """
    idx_parts, valid_parts = [], []
    overflow = jnp.zeros((), bool)
    for (a, b), cap in zip(ranges, caps, strict=True):
        okk = ok[a:b]
        n_k = b - a
        count = jnp.sum(okk)
        rank = jnp.where(okk, n_k - jnp.arange(n_k, dtype=jnp.int32), 0)
        ix = jax.lax.top_k(rank, min(cap, n_k))[1].astype(jnp.int32) + a
        if cap > n_k:
            ix = jnp.concatenate([ix, jnp.full(cap - n_k, a, jnp.int32)])
        idx_parts.append(ix)
        valid_parts.append(jnp.arange(cap) < count)
        overflow = overflow | (count > cap)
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
