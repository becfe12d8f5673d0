"""The samples of a scene: keys, host-side random streams, source positions, geometry.

Sample ``n`` (spot ``n // samples_per_spot`` in spot order) has the key
``jax.random.fold_in(jax.random.PRNGKey(scene.seed), n)`` (``uint32 [2]``).
Host-side draws for the sample (position jitter, speech clip, level, noise)
come from ``numpy.random.default_rng([k0, k1, tag])`` with one ``tag`` per
consumer (:data:`TAG_POSITION`, ...), so they are independent streams and
the same key always gives the same sample.
"""

from __future__ import annotations

import functools

import jax
import numpy as np

__all__ = ["sample_keys", "sample_rng", "sample_positions", "samples_per_spot", "head_range",
           "scene_geometry", "polygon_plan", "polygon_area", "TAG_POSITION", "TAG_SPEECH",
           "TAG_NOISE", "TAG_RT", "WALL_MARGIN"]

TAG_POSITION, TAG_SPEECH, TAG_NOISE, TAG_RT = 1, 2, 3, 4

#: Minimum distance (m) of a jittered source from any wall of the polygon.
WALL_MARGIN = 0.15


def sample_keys(seed: int, n: int) -> np.ndarray:
    """``uint32 [n, 2]``: ``fold_in(PRNGKey(seed), i)`` for ``i < n``."""
    base = jax.random.PRNGKey(int(seed))
    return np.asarray(_fold_in_many()(base, np.arange(n, dtype=np.uint32)), dtype=np.uint32)


@functools.lru_cache(maxsize=1)
def _fold_in_many():
    """Jitted ``vmap(fold_in)`` (integer ops: the same keys as the eager call, without its
    per-call tracing; one compile per key count)."""
    return jax.jit(jax.vmap(jax.random.fold_in, in_axes=(None, 0)))


def sample_rng(key, tag: int) -> np.random.Generator:
    """The NumPy generator of sample ``key`` (``uint32 [2]``) for consumer ``tag``."""
    k = np.asarray(key, dtype=np.uint32).ravel()
    return np.random.default_rng([int(k[0]), int(k[1]), int(tag)])


def samples_per_spot(scene) -> np.ndarray:
    """``int64 [n_spots]``: the scene's samples per spot (a scalar is broadcast), checked."""
    n_spots = len(scene.spots)
    sps = np.asarray(scene.samples_per_spot, dtype=np.int64)
    if sps.ndim == 0:
        sps = np.full(n_spots, int(sps))
    if sps.shape != (n_spots,) or np.any(sps < 0):
        raise ValueError(f"{scene.path}: samples_per_spot must be >= 0 per spot, got {sps}")
    return sps


def head_range(scene):
    """``(lo, hi)`` metres: the range of the sources' head heights."""
    h = float(scene.head_height)
    _, hr = scene.jitter
    if np.ndim(hr) == 1 and len(hr) == 2:
        return float(hr[0]), float(hr[1])
    hr = float(hr)
    return h - hr / 2, h + hr / 2


def scene_geometry(scene):
    """``(corners [k,2], wall_materials (k), floor, ceiling, height, wall_room [k])`` of the plan.

    Floor and ceiling (one surface each in the extruded polygon) take the
    materials of the largest room.
    """
    plan = scene.plan
    max_walls = getattr(scene.acoustics, "max_walls", None) or 40
    corners, wall_room = plan.acoustic_polygon(max_walls=int(max_walls))
    corners = np.asarray(corners, dtype=np.float64)
    wall_room = np.asarray(wall_room, dtype=np.int64)
    rooms = plan.rooms
    walls = [rooms[int(r)].materials.wall for r in wall_room]
    areas = [polygon_area(np.asarray(r.polygon, float)) for r in rooms]
    big = rooms[int(np.argmax(areas))]
    return (corners, walls, big.materials.floor, big.materials.ceiling,
            float(plan.ceiling_height), wall_room)


def polygon_area(p):
    """Area (m^2) of a polygon ``[k, 2]`` (shoelace formula)."""
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def sample_positions(scene):
    """Per-sample source positions: spot + jitter from the sample key.

    Jitter: uniform in a disc of ``scene.jitter[0]`` metres around the spot,
    head height uniform in the scene's range; redrawn (up to 100 times) until
    the point is inside the plan's acoustic polygon at least
    :data:`WALL_MARGIN` from its walls, else the spot itself is used.

    Returns:
      ``(positions float64 [n, 3], spot int32 [n], room int32 [n], keys uint32 [n, 2])``.
    """
    import shapely

    sps = samples_per_spot(scene)
    spot = np.repeat(np.arange(len(sps)), sps).astype(np.int32)
    n_total = getattr(scene, "n_samples", None)
    if n_total is not None:  # samples are taken spot-major and the tail is cut
        spot = spot[: int(n_total)]
    n = len(spot)
    keys = sample_keys(scene.seed, n)
    corners = scene_geometry(scene)[0]
    poly = shapely.Polygon(corners)
    inner = poly.buffer(-WALL_MARGIN)
    radius = float(scene.jitter[0])
    h_lo, h_hi = head_range(scene)
    spots = np.asarray(scene.spots, dtype=np.float64)
    pos = np.zeros((n, 3))
    for i in range(n):
        rng = sample_rng(keys[i], TAG_POSITION)
        c = spots[spot[i]]
        xy = c
        for _ in range(100):
            r = radius * np.sqrt(rng.uniform())
            a = rng.uniform(0, 2 * np.pi)
            cand = c + r * np.array([np.cos(a), np.sin(a)])
            if inner.contains(shapely.Point(cand)):
                xy = cand
                break
        z = rng.uniform(h_lo, h_hi) if h_hi > h_lo else h_lo
        pos[i] = (xy[0], xy[1], z)
    room = np.asarray(scene.spot_room, dtype=np.int32)[spot]
    return pos, spot, room, keys


def polygon_plan(scene) -> bool:
    """Whether the scene's plan is a polygon plan (rooms and doors; maps are one volume)."""
    return getattr(scene.plan, "kind", None) == "polygon"
