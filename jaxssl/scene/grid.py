"""Occupancy grids and the geometry computed on them: geodesic travel distances,
shortest paths and the thesis' geometry feature.

Grid convention: ``free[iy, ix]`` is the cell whose centre is
``(x0 + (ix + 0.5) * res, y0 + (iy + 0.5) * res)``, i.e. the row index grows with y
(a ROS map's pgm image flipped vertically).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxssl._checks import check_array, check_int, check_positive

__all__ = ["Occupancy", "travel_distances", "shortest_path", "geometry_feature",
           "geodesic_distance"]


@dataclasses.dataclass(frozen=True, eq=False)
class Occupancy:
    """A metric occupancy grid.

    Attributes:
      free: bool ``[H, W]``, True where the robot (and sound) may be.
      resolution: cell size in metres.
      origin: ``(x0, y0)`` world coordinates (metres) of the grid's lower-left corner.
      known: bool ``[H, W]`` cells that are mapped (free or occupied); ``None`` = all known.
    """

    free: np.ndarray
    resolution: float
    origin: tuple[float, float]
    known: np.ndarray | None = None

    def __post_init__(self):
        free = check_array("free", np.asarray(self.free), ndim=2)
        if free.dtype != bool:
            raise ValueError(f"free: expected a bool mask, got dtype {free.dtype}")
        check_positive("resolution", float(self.resolution))
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        if self.known is not None:
            known = np.asarray(self.known, dtype=bool)
            if known.shape != free.shape:
                raise ValueError(f"known: expected shape {free.shape}, got {known.shape}")
            object.__setattr__(self, "known", known | free)

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, x1, y0, y1)`` metres, for ``imshow(..., origin='lower', extent=...)``."""
        h, w = self.free.shape
        x0, y0 = self.origin
        return (x0, x0 + w * self.resolution, y0, y0 + h * self.resolution)

    def known_mask(self) -> np.ndarray:
        """bool ``[H, W]``: the mapped cells (``known``, or the free cells when not given)."""
        return self.free if self.known is None else self.known

    def cell_of(self, xy) -> np.ndarray:
        """int ``[..., 2]`` ``(iy, ix)`` of the cells containing the points ``xy [..., 2]`` (metres).

        Points outside the grid get indices outside ``[0, H) x [0, W)``.
        """
        xy = np.asarray(xy, dtype=np.float64)
        ix = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        iy = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return np.stack([iy, ix], axis=-1)

    def xy_of(self, cells) -> np.ndarray:
        """float64 ``[..., 2]`` world coordinates of the centres of cells ``(iy, ix) [..., 2]``."""
        c = np.asarray(cells, dtype=np.float64)
        return np.stack([self.origin[0] + (c[..., 1] + 0.5) * self.resolution,
                         self.origin[1] + (c[..., 0] + 0.5) * self.resolution], axis=-1)

    def inside(self, cells) -> np.ndarray:
        """bool ``[...]``: the cell indices ``cells [..., 2]`` ``(iy, ix)`` lie in the grid."""
        c = np.asarray(cells)
        h, w = self.free.shape
        return (c[..., 0] >= 0) & (c[..., 0] < h) & (c[..., 1] >= 0) & (c[..., 1] < w)

    def is_free(self, xy) -> np.ndarray:
        """bool ``[...]``: the points ``xy [..., 2]`` lie in free cells."""
        c = self.cell_of(xy)
        ok = self.inside(c)
        out = np.zeros(ok.shape, dtype=bool)
        out[ok] = self.free[c[ok][:, 0], c[ok][:, 1]]
        return out


def _mcp(free: np.ndarray, start, *, fully_connected: bool = True):
    from skimage.graph import MCP_Geometric

    costs = np.where(free, 1.0, np.inf)
    m = MCP_Geometric(costs, fully_connected=fully_connected)
    cum, _ = m.find_costs([tuple(int(v) for v in start)])
    return m, cum


def _start_cell(occupancy: Occupancy, xy, name: str) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    c = occupancy.cell_of(xy)
    if not occupancy.inside(c) or not occupancy.free[c[0], c[1]]:
        raise ValueError(f"{name}: point ({xy[0]:.3f}, {xy[1]:.3f}) m is not in free space")
    return c


def geodesic_distance(occupancy: Occupancy, xy) -> np.ndarray:
    """float64 ``[H, W]`` geodesic (8-connected) distance in metres from the point ``xy``
    through free cells; ``inf`` in walls, unknown and unreachable cells.

    References: scikit-image ``graph.MCP_Geometric``.
    """
    start = _start_cell(occupancy, xy, "xy")
    _, cum = _mcp(occupancy.free, start)
    return np.where(occupancy.free, cum * occupancy.resolution, np.inf)


def _segment_free(free: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For cell-centre points a [2] and b [m, 2] (fractional (iy, ix)), True where the
    straight segment a->b stays in free cells (sampled at 1/4 cell)."""
    d = b - a[None, :]
    n = int(np.ceil(np.max(np.abs(d)) * 4)) + 1 if len(b) else 1
    t = np.linspace(0.0, 1.0, max(n, 2))
    pts = a[None, None, :] + t[None, :, None] * d[:, None, :]  # [m, n, 2]
    c = np.floor(pts + 0.5).astype(np.int64)
    h, w = free.shape
    ok = (c[..., 0] >= 0) & (c[..., 0] < h) & (c[..., 1] >= 0) & (c[..., 1] < w)
    c0 = np.clip(c[..., 0], 0, h - 1)
    c1 = np.clip(c[..., 1], 0, w - 1)
    return np.all(ok & free[c0, c1], axis=1)


def _string_pull(free: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Shorten a grid path (``[n, 2]`` cells) to the vertices of a taut path: from each
    anchor jump to the farthest path cell visible through free space."""
    cells = np.asarray(cells, dtype=np.float64)
    out = [cells[0]]
    i = 0
    n = len(cells)
    while i < n - 1:
        vis = _segment_free(free, cells[i], cells[i + 1:])
        # first invisible point bounds the jump (visibility along a path is mostly monotone)
        bad = np.nonzero(~vis)[0]
        j = i + 1 + (int(bad[0]) - 1 if len(bad) else len(vis) - 1)
        j = max(j, i + 1)
        out.append(cells[j])
        i = j
    return np.asarray(out)


def _polyline_length(p: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0


def _path_between(occupancy: Occupancy, mcp, a_cell, b_cell, a_xy, b_xy) -> np.ndarray:
    cells = np.asarray(mcp.traceback(tuple(int(v) for v in b_cell)))  # from a to b
    taut = _string_pull(occupancy.free, cells)
    xy = occupancy.xy_of(taut)
    xy[0] = a_xy
    xy[-1] = b_xy
    if len(xy) == 1:
        xy = np.stack([np.asarray(a_xy, float), np.asarray(b_xy, float)])
    return xy


def shortest_path(occupancy: Occupancy, a_xy, b_xy) -> np.ndarray:
    """The geodesic shortest path between two points through free space.

    Dijkstra on the 8-connected grid (``skimage.graph.MCP_Geometric``), then string
    pulling (line-of-sight shortcuts) so the path is taut rather than grid-aligned.

    Args:
      occupancy: the grid.
      a_xy, b_xy: ``(x, y)`` endpoints in metres (must lie in free cells).

    Returns:
      float64 ``[n, 2]`` path vertices in metres from ``a_xy`` to ``b_xy``
      (``[0, 2]`` when ``b`` is unreachable from ``a``).

    References: scikit-image ``graph.MCP_Geometric``; string pulling as in grid-based
    any-angle path planning (Botea et al. 2004, "Near optimal hierarchical path-finding").
    """
    a_xy = np.asarray(a_xy, dtype=np.float64)
    b_xy = np.asarray(b_xy, dtype=np.float64)
    a = _start_cell(occupancy, a_xy, "a_xy")
    b = _start_cell(occupancy, b_xy, "b_xy")
    mcp, cum = _mcp(occupancy.free, a)
    if not np.isfinite(cum[b[0], b[1]]):
        return np.zeros((0, 2))
    return _path_between(occupancy, mcp, a, b, a_xy, b_xy)


def travel_distances(occupancy: Occupancy, waypoints) -> np.ndarray:
    """Pairwise geodesic travel distances between waypoints.

    Args:
      occupancy: the grid the robot moves on.
      waypoints: ``[n, 2]`` (or ``[n, 3]`` poses; yaw ignored) points in metres, each in
        a free cell.

    Returns:
      float64 ``[n, n]`` metres, symmetric, 0 on the diagonal, ``inf`` where unreachable.
      Lengths are those of the taut paths of :func:`shortest_path`.

    References: scikit-image ``graph.MCP_Geometric`` (Dijkstra on the 8-connected grid).
    """
    w = check_array("waypoints", np.asarray(waypoints, dtype=np.float64), ndim=2)
    if w.shape[1] not in (2, 3):
        raise ValueError(f"waypoints: expected shape [n, 2] or [n, 3], got {w.shape}")
    w = w[:, :2]
    n = len(w)
    cells = [_start_cell(occupancy, w[i], f"waypoints[{i}]") for i in range(n)]
    d = np.zeros((n, n))
    for i in range(n):
        if i == n - 1:
            break
        mcp, cum = _mcp(occupancy.free, cells[i])
        for j in range(i + 1, n):
            b = cells[j]
            if not np.isfinite(cum[b[0], b[1]]):
                d[i, j] = np.inf
            else:
                p = _path_between(occupancy, mcp, cells[i], b, w[i], w[j])
                d[i, j] = _polyline_length(p)
            d[j, i] = d[i, j]
    return d


def _crop_box(occupancy: Occupancy) -> tuple[slice, slice]:
    known = occupancy.known_mask()
    ys, xs = np.nonzero(known)
    if len(ys) == 0:
        raise ValueError("occupancy: the grid has no known cells")
    return slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1)


def _adaptive_mean_pool(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    h, w = a.shape
    ey = np.round(np.linspace(0, h, shape[0] + 1)).astype(int)
    ex = np.round(np.linspace(0, w, shape[1] + 1)).astype(int)
    s = np.zeros((h + 1, w + 1))
    s[1:, 1:] = np.cumsum(np.cumsum(a, axis=0), axis=1)
    tot = s[ey[1:, None], ex[None, 1:]] - s[ey[:-1, None], ex[None, 1:]] \
        - s[ey[1:, None], ex[None, :-1]] + s[ey[:-1, None], ex[None, :-1]]
    area = np.diff(ey)[:, None] * np.diff(ex)[None, :]
    return tot / np.maximum(area, 1)


def geometry_feature(occupancy: Occupancy, robot_xy, *, shape=(12, 11), decay_length=1.45,
                     rng=None, return_map: bool = False):
    """The thesis' geometry feature g(m): occupancy grid with a diffusion from the robot.

    The grid is cropped to the map boundary (bounding box of the known cells), every free
    cell gets ``exp(-d / decay_length)`` with ``d`` its geodesic distance (metres) from the
    robot's cell through free space (1 at the robot, 0 in walls, unknown and unreachable
    cells), and the result is average-pooled to ``shape`` blocks.

    With ``rng`` given, the original code's diffusion is used instead: a 4-connected BFS
    flood from the robot's cell where ring ``k`` gets the product of ``k`` factors
    ``min(0.0524 * U(0, 1) + 0.94, 0.996)``. The default ``decay_length`` (1.45 m) is the
    mean decay of that flood on a 5 cm grid (``-0.05 / ln(0.9662)``).

    Args:
      occupancy: the map.
      robot_xy: ``(x, y)`` of the robot (mic array centre) in metres, in a free cell.
      shape: ``(rows, cols)`` of the pooled feature; rows run along y (lowest y first).
      decay_length: metres per e-fold of the deterministic diffusion.
      rng: ``None`` (deterministic) or a ``numpy.random.Generator`` / int seed for the
        original random ring factor.
      return_map: also return the un-pooled cropped diffusion map ``[h, w]``.

    Returns:
      float32 ``[shape[0] * shape[1]]`` in [0, 1] (row-major), and the map if requested.

    References: Z. Zhang, "Sound Source Localization in Complex Indoor Environment: A
    Self-Supervised Incremental Learning Approach", M.S. thesis, UCLA, 2019 (the geometry
    feature; its breadth-first flood from the robot).
    """
    if len(shape) != 2:
        raise ValueError(f"shape: expected (rows, cols), got {shape!r}")
    shape = (check_int("shape[0]", shape[0], min_value=1), check_int("shape[1]", shape[1],
                                                                        min_value=1))
    check_positive("decay_length", float(decay_length))
    start = _start_cell(occupancy, robot_xy, "robot_xy")
    sy, sx = _crop_box(occupancy)
    free = occupancy.free[sy, sx]
    if free.shape[0] < shape[0] or free.shape[1] < shape[1]:
        raise ValueError(f"shape: {shape} is finer than the cropped map {free.shape}")
    st = (start[0] - sy.start, start[1] - sx.start)
    if rng is None:
        _, cum = _mcp(free, st, fully_connected=True)
        val = np.exp(-cum * occupancy.resolution / float(decay_length))
    else:
        rng = np.random.default_rng(rng)
        _, cum = _mcp(free, st, fully_connected=False)  # ring index (4-connected BFS)
        ring = np.where(np.isfinite(cum), cum, -1).round().astype(np.int64)
        n_rings = int(ring.max()) + 1
        factors = np.minimum(0.0524 * rng.uniform(size=n_rings) + 0.94, 0.996)
        factors[0] = 1.0
        per_ring = np.cumprod(factors)
        val = np.where(ring >= 0, per_ring[np.maximum(ring, 0)], 0.0)
    val = np.where(free & np.isfinite(cum), val, 0.0)
    g = _adaptive_mean_pool(val, shape).astype(np.float32).reshape(-1)
    g = np.clip(g, 0.0, 1.0)
    return (g, val) if return_map else g
