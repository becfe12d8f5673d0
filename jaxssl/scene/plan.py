"""Floor plans: polygon plans (rooms, doors, furniture in metres) and map plans (a ROS
occupancy map whose rooms come from segmentation), with their occupancy grid, room labels
and the single simple polygon acoustic backends render."""

from __future__ import annotations

import dataclasses
from functools import cached_property

import numpy as np

from jaxssl.scene.grid import Occupancy
from jaxssl.scene.spec import Door, Furniture, Room, SegmentationSpec

__all__ = ["FloorPlan", "rasterize"]


def _remove_collinear(p: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Drop vertices of a closed polygon ``[k, 2]`` that lie on the line of their neighbours."""
    changed = True
    while changed and len(p) > 3:
        changed = False
        prev = np.roll(p, 1, axis=0)
        nxt = np.roll(p, -1, axis=0)
        a = prev - p
        b = nxt - p
        cross = np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
        scale = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        dup = np.linalg.norm(b, axis=1) < 1e-9
        bad = (cross <= tol * np.maximum(scale, 1e-300)) | dup
        if bad.any():
            i = int(np.nonzero(bad)[0][0])
            p = np.delete(p, i, axis=0)
            changed = True
    return p


def _ccw_corners(poly) -> np.ndarray:
    from shapely.geometry.polygon import orient

    poly = orient(poly, sign=1.0)
    c = np.asarray(poly.exterior.coords)[:-1]
    return _remove_collinear(c)


@dataclasses.dataclass(frozen=True, eq=False)
class FloorPlan:
    """A floor plan.

    Attributes:
      kind: ``"polygon"`` or ``"map"``.
      rooms: the rooms (polygon plans: wall centre-lines; map plans: segment outlines).
      doors: door openings (polygon plans only).
      furniture: box obstacles (polygon plans only).
      ceiling_height: metres.
      wall_thickness: metres (polygon plans; walls are centred on the room outlines).
      resolution: occupancy grid cell size in metres.
      map_occupancy: the loaded occupancy grid (map plans).
      map_labels: int ``[H, W]`` segment labels (map plans; 0 = none, i+1 = ``rooms[i]``).
      segmentation: the segmentation parameters (map plans).
    """

    kind: str
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...] = ()
    furniture: tuple[Furniture, ...] = ()
    ceiling_height: float = 2.5
    wall_thickness: float = 0.1
    resolution: float = 0.05
    map_occupancy: Occupancy | None = None
    map_labels: np.ndarray | None = None
    segmentation: SegmentationSpec | None = None

    # ----------------------------------------------------------------- lookup
    @property
    def room_names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.rooms)

    def room_index(self, name: str) -> int:
        """Index of the room called ``name`` (``ValueError`` naming the rooms if none is)."""
        try:
            return self.room_names.index(name)
        except ValueError:
            raise ValueError(f"room: no room named {name!r}; rooms are "
                             f"{list(self.room_names)}") from None

    def room_at(self, xy) -> np.ndarray:
        """int ``[...]`` index into ``rooms`` of the room containing each point (-1: none).

        Polygon plans: the room whose wall centre-line polygon covers the point (points in
        the walls belong to the nearer side). Map plans: the segment label of the cell.
        """
        xy = np.asarray(xy, dtype=np.float64)
        if self.kind == "map":
            occ = self.occupancy
            c = occ.cell_of(xy)
            ok = occ.inside(c)
            out = np.full(ok.shape, -1, dtype=np.int64)
            out[ok] = self.labels[c[ok][..., 0], c[ok][..., 1]] - 1
            return out
        import shapely

        pts = xy.reshape(-1, 2)
        out = np.full(len(pts), -1, dtype=np.int64)
        for i, g in enumerate(self._room_geoms):
            inside = shapely.intersects_xy(g, pts[:, 0], pts[:, 1]) & (out < 0)
            out[inside] = i
        return out.reshape(xy.shape[:-1])

    # ----------------------------------------------------------- polygon geometry
    @cached_property
    def _room_geoms(self):
        from shapely.geometry import Polygon

        return [Polygon(r.polygon) for r in self.rooms]

    @cached_property
    def _interior_geoms(self):
        """Room interiors: centre-line polygons shrunk by half the wall thickness."""
        t = self.wall_thickness / 2.0
        return [g.buffer(-t, join_style="mitre") if t > 0 else g for g in self._room_geoms]

    def door_geometry(self, door: Door):
        """The door opening: a rectangle across the wall (shapely Polygon)."""
        from shapely.geometry import LineString

        half = self.wall_thickness / 2.0 + 1e-7
        return LineString([door.p0, door.p1]).buffer(half, cap_style="flat")

    @cached_property
    def free_space(self):
        """shapely geometry of the space air fills: room interiors joined through doors."""
        import shapely
        from shapely.ops import unary_union

        parts = list(self._interior_geoms) + [self.door_geometry(d) for d in self.doors]
        return shapely.set_precision(unary_union(parts), 1e-6)

    @cached_property
    def floor_space(self):
        """``free_space`` minus furniture (where the robot and the user can stand)."""
        from shapely.geometry import box
        from shapely.ops import unary_union

        if not self.furniture:
            return self.free_space
        return self.free_space.difference(unary_union([box(*f.box) for f in self.furniture]))

    # ------------------------------------------------------------------ grids
    @cached_property
    def occupancy(self) -> Occupancy:
        """The occupancy grid (map plans: the map; polygon plans: :func:`rasterize`)."""
        if self.kind == "map":
            return self.map_occupancy
        return rasterize(self, self.resolution)

    @cached_property
    def labels(self) -> np.ndarray:
        """int32 ``[H, W]`` room labels on ``occupancy``: 0 = no room, i+1 = ``rooms[i]``."""
        if self.kind == "map":
            return self.map_labels
        occ = self.occupancy
        h, w = occ.shape
        iy, ix = np.indices((h, w))
        xy = occ.xy_of(np.stack([iy, ix], axis=-1))
        lab = (self.room_at(xy) + 1).astype(np.int32)
        return np.where(occ.free, lab, 0).astype(np.int32)

    # -------------------------------------------------------------- acoustics
    def acoustic_polygon(self, max_walls: int = 40):
        """The simple polygon of the plan's free space for single-room acoustic backends.

        Polygon plans: room interiors (wall centre-lines shrunk by ``wall_thickness / 2``)
        joined through the door openings; furniture and interior holes are dropped.
        Map plans: the outer contour of the free space (obstacles dropped), simplified
        (Douglas-Peucker with a growing tolerance) until it has at most ``max_walls`` edges.

        Args:
          max_walls: the most edges the polygon may have.

        Returns:
          ``(corners, wall_room)``: float64 ``[k, 2]`` corners in metres, counter-clockwise,
          and int64 ``[k]`` with ``wall_room[i]`` the index into ``rooms`` of the room the edge
          ``corners[i] -> corners[(i + 1) % k]`` bounds.

        Raises:
          ValueError: when the free space is not one simple polygon within ``max_walls``.
        """
        max_walls = int(max_walls)
        if max_walls < 3:
            raise ValueError(f"max_walls: expected >= 3, got {max_walls}")
        cache = self.__dict__.setdefault("_acoustic_cache", {})
        if max_walls not in cache:
            if self.kind == "map":
                cache[max_walls] = self._map_polygon(max_walls)
            else:
                cache[max_walls] = self._polygon_polygon(max_walls)
        corners, wall_room = cache[max_walls]
        return corners.copy(), wall_room.copy()

    def _polygon_polygon(self, max_walls: int):
        from shapely.geometry import Point, Polygon

        fs = self.free_space
        if fs.geom_type != "Polygon":
            raise ValueError(f"plan: the free space is not one connected polygon "
                             f"({fs.geom_type}); check the doors")
        corners = _ccw_corners(Polygon(fs.exterior))
        if len(corners) > max_walls:
            raise ValueError(f"max_walls: the plan's acoustic polygon has {len(corners)} walls, "
                             f"more than max_walls={max_walls}")
        nxt = np.roll(corners, -1, axis=0)
        mid = (corners + nxt) / 2.0
        d = nxt - corners
        normal = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1)[:, None]
        probe = mid + 1e-4 * normal  # just inside (interior is to the left of a CCW edge)
        room = self.room_at(probe)
        for i in np.nonzero(room < 0)[0]:
            p = Point(mid[i])
            room[i] = int(np.argmin([g.distance(p) for g in self._room_geoms]))
        return corners, room.astype(np.int64)

    def _map_polygon(self, max_walls: int):
        from scipy import ndimage
        from shapely.geometry import Polygon
        from skimage.measure import approximate_polygon, find_contours

        occ = self.occupancy
        res = occ.resolution
        mask = occ.free.copy()
        lab, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
        if n == 0:
            raise ValueError("plan: the map has no free space")
        # keep the largest component (the connected home), drop all holes (obstacles)
        sizes = np.bincount(lab.ravel())[1:]
        mask = lab == (int(np.argmax(sizes)) + 1)
        mask = ndimage.binary_closing(mask, structure=np.ones((3, 3), bool), iterations=2,
                                      border_value=0) | mask
        mask = ndimage.binary_fill_holes(mask)
        padded = np.pad(mask, 1).astype(np.float64)
        contours = find_contours(padded, 0.5)
        contour = max(contours, key=len) - 1.0  # (row, col) cell coordinates
        xy = occ.xy_of(contour)
        tol = res
        best = None
        while tol < 5.0:
            approx = approximate_polygon(xy, tolerance=tol)
            if len(approx) > 1 and np.allclose(approx[0], approx[-1]):
                approx = approx[:-1]
            poly = Polygon(approx)
            if len(approx) >= 3 and poly.is_valid and poly.exterior.is_simple:
                corners = _ccw_corners(poly)
                if len(corners) <= max_walls:
                    best = corners
                    break
            tol *= 1.15
        if best is None:
            raise ValueError(f"plan: the map's free-space contour does not simplify to a simple "
                             f"polygon with <= {max_walls} walls")
        # each edge bounds the room of the nearest labelled cell to its midpoint
        labels = self.labels
        _, (ny, nx) = ndimage.distance_transform_edt(labels == 0, return_indices=True)
        mid = (best + np.roll(best, -1, axis=0)) / 2.0
        c = occ.cell_of(mid)
        c[:, 0] = np.clip(c[:, 0], 0, labels.shape[0] - 1)
        c[:, 1] = np.clip(c[:, 1], 0, labels.shape[1] - 1)
        room = labels[ny[c[:, 0], c[:, 1]], nx[c[:, 0], c[:, 1]]] - 1
        return best, np.maximum(room, 0).astype(np.int64)


def rasterize(plan: FloorPlan, resolution: float = 0.05) -> Occupancy:
    """Rasterize a polygon plan's floor space (rooms joined through doors, minus furniture).

    The grid covers the plan's outer wall boundary plus one cell; a cell is free when its
    centre lies in ``plan.floor_space``; ``known`` marks cells inside the outer walls.

    Args:
      plan: a polygon plan (map plans are returned as loaded).
      resolution: cell size in metres.

    Returns:
      ``Occupancy``.

    References: shapely ``contains_xy`` on cell centres.
    """
    import shapely
    from shapely.ops import unary_union

    if plan.kind == "map":
        return plan.map_occupancy
    res = float(resolution)
    if not res > 0:
        raise ValueError(f"resolution: expected > 0, got {resolution!r}")
    outer = unary_union(plan._room_geoms).buffer(plan.wall_thickness / 2.0, join_style="mitre")
    x0, y0, x1, y1 = outer.bounds
    x0 = np.floor(x0 / res) * res - res
    y0 = np.floor(y0 / res) * res - res
    w = int(np.ceil((x1 - x0) / res)) + 1
    h = int(np.ceil((y1 - y0) / res)) + 1
    xs = x0 + (np.arange(w) + 0.5) * res
    ys = y0 + (np.arange(h) + 0.5) * res
    gx, gy = np.meshgrid(xs, ys)
    free = shapely.contains_xy(plan.floor_space, gx, gy)
    known = shapely.contains_xy(outer, gx, gy) | free
    return Occupancy(free=free, resolution=res, origin=(float(x0), float(y0)), known=known)
