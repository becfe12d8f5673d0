"""Placing things in a plan: random source spots with wall clearance, default viewpoints."""

from __future__ import annotations

import numpy as np

__all__ = ["free_clearance", "sample_spots", "default_viewpoint"]


def free_clearance(plan) -> np.ndarray:
    """float64 ``[H, W]`` distance (metres) from each free cell centre to the nearest
    non-free cell centre of ``plan.occupancy`` (0 outside free space)."""
    from scipy import ndimage

    occ = plan.occupancy
    d = ndimage.distance_transform_edt(np.pad(occ.free, 1))[1:-1, 1:-1]
    return d * occ.resolution


def sample_spots(plan, room: int, n: int, rng: np.random.Generator, *, clearance: float = 0.3,
                 min_spacing: float = 0.5, existing=None, clearance_map=None) -> np.ndarray:
    """Up to ``n`` random spots (cell centres) in ``plan.rooms[room]``.

    A spot is at least ``clearance`` metres from walls, furniture and unknown space and at
    least ``min_spacing`` from every other spot (``existing`` included). Draws are a pure
    function of ``rng``'s state.

    Returns:
      float64 ``[m, 2]`` metres, ``m <= n`` (fewer when the room has no space left).
    """
    if n <= 0:
        return np.zeros((0, 2))
    occ = plan.occupancy
    clear = free_clearance(plan) if clearance_map is None else clearance_map
    cand = np.argwhere((plan.labels == room + 1) & (clear >= max(clearance, 1e-12)))
    if len(cand) == 0:
        return np.zeros((0, 2))
    pts = occ.xy_of(cand[rng.permutation(len(cand))])
    taken = [] if existing is None else [np.asarray(p, float) for p in np.asarray(existing)]
    out = []
    for p in pts:
        if all(np.hypot(*(p - q)) >= min_spacing for q in taken):
            out.append(p)
            taken.append(p)
            if len(out) == n:
                break
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def default_viewpoint(plan, room: int, clearance_map=None) -> tuple[float, float]:
    """The free cell of ``plan.rooms[room]`` farthest from any obstacle (metres): where a
    robot entering the room sees most of it."""
    clear = free_clearance(plan) if clearance_map is None else clearance_map
    c = np.where(plan.labels == room + 1, clear, -1.0)
    i = np.unravel_index(int(np.argmax(c)), c.shape)
    if c[i] < 0:
        raise ValueError(f"room: room {plan.rooms[room].name!r} has no free cell")
    xy = plan.occupancy.xy_of(np.asarray(i))
    return (float(xy[0]), float(xy[1]))
