"""Shortest paths around walls and edge diffraction at door jambs / corners, in JAX.

The shortest plan-view path from a source to a receiver inside a simple
polygon bends only at (reflex) polygon corners, e.g. the jambs of a door
opening. It is found on the visibility graph of the corners (a corner pair
is linked when the straight segment between them stays in the room) by
Floyd–Warshall. When the direct path is blocked, this path is the route of
the first-order (or multi-edge) diffracted sound: its length fixes the
first arrival's delay and the direction it comes from is the last corner.

Its level follows Maekawa's barrier chart in the Kurze–Anderson form:
attenuation ``A = 5 + 20 log10(sqrt(2 pi N) / tanh(sqrt(2 pi N)))`` dB with
Fresnel number ``N = 2 delta / lambda`` and ``delta`` the detour (path
length minus straight distance), per octave band at the band centre, on top
of spherical spreading ``1 / L``. This is an approximation (one equivalent
edge for multi-edge paths, no wedge-angle dependence); pyroomacoustics has
no diffraction at all, so it is an option of the JAX backend.

References: Z. Maekawa, "Noise reduction by screens", Applied Acoustics 1,
1968; U. J. Kurze, G. S. Anderson, "Sound attenuation by barriers", Applied
Acoustics 4, 1971; T. Lozano-Pérez, M. A. Wesley, "An algorithm for planning
collision-free paths among polyhedral obstacles", CACM 22(10), 1979.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxssl.acoustics.jax_ism import EPS, Walls, intersect

__all__ = ["corner_distances", "geodesic", "maekawa_gain", "segment_clear"]

_BIG = 1e9


def segment_clear(pa, pb, walls: Walls):
    """``pa -> pb`` (``[..., 2]``) properly crosses no wall (touching corners is allowed)."""
    t, s, good, tt, ts = intersect(pa[..., None, :], pb[..., None, :], walls.a, walls.b)
    cross = good & (t > tt) & (t < 1 - tt) & (s > ts) & (s < 1 - ts) & walls.mask
    return ~jnp.any(cross, axis=-1)


def _inside(p, walls: Walls):
    """Even-odd point-in-polygon test of ``p [..., 2]``."""
    a, b = walls.a, walls.b
    y = p[..., None, 1]
    x = p[..., None, 0]
    cond = (a[:, 1] > y) != (b[:, 1] > y)
    dy = jnp.where(jnp.abs(b[:, 1] - a[:, 1]) > 0, b[:, 1] - a[:, 1], 1.0)
    xc = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / dy
    return jnp.sum(cond & (x < xc) & walls.mask, axis=-1) % 2 == 1


def _corner_points(walls: Walls):
    """Corners pulled ``10 EPS`` into the room along their bisector (so paths touching them
    count as clear), ``[W, 2]``."""
    prev_n = jnp.roll(walls.normal, 1, axis=0)
    inward = -(walls.normal + prev_n)
    inward = inward / jnp.maximum(jnp.linalg.norm(inward, axis=-1, keepdims=True), 1e-12)
    return walls.a + 10 * EPS * inward


def corner_distances(walls: Walls):
    """All-pairs shortest plan-view path lengths between corners ``[W, W]`` (metres).

    Padding corners are unreachable (a large value).
    """
    pts = _corner_points(walls)
    w = pts.shape[0]
    pa = jnp.broadcast_to(pts[:, None, :], (w, w, 2))
    pb = jnp.broadcast_to(pts[None, :, :], (w, w, 2))
    mid_in = _inside(0.5 * (pa + pb), walls)
    link = segment_clear(pa, pb, walls) & mid_in
    link = link & walls.mask[:, None] & walls.mask[None, :]
    d = jnp.linalg.norm(pa - pb, axis=-1)
    dist = jnp.where(link, d, _BIG)
    dist = jnp.where(jnp.eye(w, dtype=bool), 0.0, dist)

    def relax(k, dm):
        col = jax.lax.dynamic_index_in_dim(dm, k, axis=1, keepdims=True)
        row = jax.lax.dynamic_index_in_dim(dm, k, axis=0, keepdims=True)
        return jnp.minimum(dm, col + row)

    return jax.lax.fori_loop(0, w, relax, dist)


def geodesic(src_xy, mic_xy, walls: Walls, dcorner):
    """Shortest plan-view path from ``src_xy`` to ``mic_xy`` ``[2]``.

    Args:
      src_xy, mic_xy: ``[2]`` metres.
      walls: :class:`Walls`; dcorner: from :func:`corner_distances`.

    Returns:
      ``(length, direct_visible, last_corner [2])``: the path length (m),
      whether the straight path is clear, and the last bend before the
      receiver (the source itself when direct).
    """
    pts = _corner_points(walls)
    direct = segment_clear(src_xy, mic_xy, walls)
    vis_s = segment_clear(jnp.broadcast_to(src_xy, pts.shape), pts, walls) & walls.mask
    vis_m = segment_clear(jnp.broadcast_to(mic_xy, pts.shape), pts, walls) & walls.mask
    ds = jnp.where(vis_s, jnp.linalg.norm(pts - src_xy, axis=-1), _BIG)
    dm = jnp.where(vis_m, jnp.linalg.norm(pts - mic_xy, axis=-1), _BIG)
    via = ds[:, None] + dcorner + dm[None, :]  # [W, W]: src -> i ... j -> mic
    best_j = jnp.argmin(jnp.min(via, axis=0))
    around = jnp.min(via)
    straight = jnp.linalg.norm(src_xy - mic_xy)
    length = jnp.where(direct, straight, around)
    last = jnp.where(direct, src_xy, pts[best_j])
    return length, direct, last


def maekawa_gain(detour, centers, c: float):
    """Amplitude factor of a diffracted path with detour ``delta`` metres, per band ``[B]``.

    Kurze–Anderson fit of Maekawa's chart, ``N = 2 delta f / c``; 1 for ``delta <= 0``.
    """
    n = 2.0 * jnp.maximum(detour, 0.0) * centers / c
    x = jnp.sqrt(2.0 * jnp.pi * n + 1e-12)
    att_db = 5.0 + 20.0 * jnp.log10(x / jnp.tanh(x))
    return jnp.where(detour > 1e-6, 10.0 ** (-att_db / 20.0), 1.0)
