"""Scenes: a floor plan plus the robot station, the user's source spots, the mic array and
the settings of the later stages, parsed and validated from TOML (``scenes/*.toml``)."""

from __future__ import annotations

import copy
import dataclasses
import math
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from jaxssl._checks import read_toml
from jaxssl.scene.grid import geometry_feature, travel_distances
from jaxssl.scene.plan import FloorPlan
from jaxssl.scene.spec import (
    AcousticsSpec,
    ArraySpec,
    Door,
    Furniture,
    Material,
    NoiseSpec,
    Room,
    RoomMaterials,
    SceneError,
    SegmentationSpec,
    SpeechSpec,
)

__all__ = ["Scene", "load_scene", "scene_from_spec", "scene_to_spec", "plan_to_spec",
           "dumps_toml"]

_DEFAULT_MATERIALS = {"wall": "plasterboard", "floor": "carpet_cotton",
                      "ceiling": "ceiling_plasterboard"}

_TOP_KEYS = {"name", "description", "fs", "seed", "samples_per_spot", "n_samples", "plan",
             "station", "spots", "viewpoints", "array", "speech", "noise", "acoustics"}

_CHOICES = {
    ("array", "kind"): ("uca", "ula"),
    ("noise", "kind"): ("diffuse", "none"),
    ("acoustics", "backend"): ("pyroomacoustics", "jax"),
    ("speech", "vad_aggressiveness"): (0, 1, 2, 3),
    ("speech", "vad_frame_ms"): (10, 20, 30),
    ("speech", "excerpt"): ("first", "random"),
}


# ---------------------------------------------------------------------------- validation
class _Ctx:
    """Error reporting: every message names the file and the key."""

    def __init__(self, file):
        self.file = str(file)

    def error(self, key: str, reason: str) -> SceneError:
        return SceneError(f"{self.file}: key '{key}': {reason}")


def _check_keys(ctx: _Ctx, table: dict, allowed, where: str):
    if not isinstance(table, dict):
        raise ctx.error(where, f"expected a table, got {type(table).__name__}")
    for k in table:
        if k not in allowed:
            raise ctx.error(f"{where}.{k}" if where else k,
                            f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _num(ctx, v, key, *, positive=False, nonneg=False, lo=None, hi=None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ctx.error(key, f"expected a finite number, got {v!r}")
    v = float(v)
    if positive and not v > 0:
        raise ctx.error(key, f"expected > 0, got {v!r}")
    if nonneg and v < 0:
        raise ctx.error(key, f"expected >= 0, got {v!r}")
    if lo is not None and v < lo or hi is not None and v > hi:
        raise ctx.error(key, f"expected a value in [{lo}, {hi}], got {v!r}")
    return v


def _int(ctx, v, key, *, lo=None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ctx.error(key, f"expected an integer, got {v!r}")
    if lo is not None and v < lo:
        raise ctx.error(key, f"expected >= {lo}, got {v!r}")
    return int(v)


def _point(ctx, v, key, n=2) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ctx.error(key, f"expected [{', '.join('xyz'[:n] if n < 3 else ['x', 'y', 'yaw'])}]"
                        f" ({n} numbers), got {v!r}")
    return tuple(_num(ctx, a, key) for a in v)


def _range(ctx, v, key) -> tuple[float, float]:
    lo, hi = _point(ctx, v, key, 2)
    if hi < lo:
        raise ctx.error(key, f"expected [lo, hi] with lo <= hi, got {v!r}")
    return (lo, hi)


def _material(ctx, v, key) -> Material:
    import pyroomacoustics as pra

    given_as_name = isinstance(v, str)
    if given_as_name:
        v = {"name": v}
    _check_keys(ctx, v, {"name", "absorption", "center_freqs", "scattering"}, key)
    name = v.get("name")
    known = {m for group in pra.materials_data["absorption"].values() for m in group}
    if name is not None:
        if name not in known:
            raise ctx.error(key if given_as_name else f"{key}.name",
                            f"unknown pyroomacoustics material {name!r}")
        if "absorption" in v:
            raise ctx.error(f"{key}.absorption", "give either a material name or absorption")
        absorption = None
    else:
        if "absorption" not in v:
            raise ctx.error(key, "expected a material name or an 'absorption' value")
        a = v["absorption"]
        a = a if isinstance(a, list) else [a]
        absorption = tuple(_num(ctx, x, f"{key}.absorption", lo=0.0, hi=1.0) for x in a)
    freqs = v.get("center_freqs")
    if freqs is not None:
        freqs = tuple(_num(ctx, x, f"{key}.center_freqs", positive=True) for x in freqs)
        if absorption is not None and len(freqs) != len(absorption):
            raise ctx.error(f"{key}.center_freqs", f"expected {len(absorption)} values "
                            f"(one per absorption band), got {len(freqs)}")
    elif absorption is not None and len(absorption) > 1:
        raise ctx.error(f"{key}.center_freqs", "required with per-band absorption")
    s = v.get("scattering", 0.0)
    if isinstance(s, list):
        s = tuple(_num(ctx, x, f"{key}.scattering", lo=0.0, hi=1.0) for x in s)
    else:
        s = _num(ctx, s, f"{key}.scattering", lo=0.0, hi=1.0)
    return Material(name=name, absorption=absorption, center_freqs=freqs, scattering=s)


def _materials(ctx, v, key, default: RoomMaterials | None) -> RoomMaterials:
    v = {} if v is None else v
    _check_keys(ctx, v, {"wall", "floor", "ceiling"}, key)
    out = {}
    for s in ("wall", "floor", "ceiling"):
        if s in v:
            out[s] = _material(ctx, v[s], f"{key}.{s}")
        elif default is not None:
            out[s] = getattr(default, s)
        else:
            out[s] = Material(name=_DEFAULT_MATERIALS[s])
    return RoomMaterials(**out)


def _spec_from_table(ctx, cls, table, key):
    table = {} if table is None else table
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _check_keys(ctx, table, set(fields), key)
    out = {}
    for name, val in table.items():
        default = fields[name].default
        k = f"{key}.{name}"
        if (key, name) in _CHOICES and val not in _CHOICES[(key, name)]:
            raise ctx.error(k, f"expected one of {list(_CHOICES[(key, name)])}, got {val!r}")
        if isinstance(default, bool):
            if not isinstance(val, bool):
                raise ctx.error(k, f"expected true or false, got {val!r}")
        elif isinstance(default, int) or (default is None and name == "n_rays"):
            if val is not None:
                val = _int(ctx, val, k, lo=1 if name in ("n_mics", "max_walls", "n_rays") else 0)
        elif isinstance(default, float):
            val = _num(ctx, val, k, positive=name in ("radius", "spacing", "segment_s",
                                                      "rir_max_len_s"),
                       nonneg=name == "height")
        elif isinstance(default, tuple):
            val = _range(ctx, val, k)
        elif isinstance(default, str):
            if not isinstance(val, str):
                raise ctx.error(k, f"expected a string, got {val!r}")
        out[name] = val
    return cls(**out)


# ------------------------------------------------------------------------------- plans
def _parse_polygon_plan(ctx, p: dict, base: Path) -> FloorPlan:
    from shapely.geometry import LineString, Point, Polygon, box

    _check_keys(ctx, p, {"kind", "ceiling_height", "wall_thickness", "resolution", "materials",
                         "rooms", "doors", "furniture"}, "plan")
    ceiling = _num(ctx, p.get("ceiling_height", 2.5), "plan.ceiling_height", positive=True)
    thick = _num(ctx, p.get("wall_thickness", 0.1), "plan.wall_thickness", nonneg=True)
    res = _num(ctx, p.get("resolution", 0.05), "plan.resolution", positive=True)
    default_mats = _materials(ctx, p.get("materials"), "plan.materials", None)
    rooms_t = p.get("rooms")
    if not isinstance(rooms_t, list) or not rooms_t:
        raise ctx.error("plan.rooms", "expected a non-empty array of room tables")
    rooms, geoms = [], []
    for i, r in enumerate(rooms_t):
        key = f"plan.rooms[{i}]"
        _check_keys(ctx, r, {"name", "polygon", "materials"}, key)
        name = r.get("name")
        if not isinstance(name, str) or not name:
            raise ctx.error(f"{key}.name", f"expected a non-empty string, got {name!r}")
        if name in [x.name for x in rooms]:
            raise ctx.error(f"{key}.name", f"duplicate room name {name!r}")
        poly = r.get("polygon")
        if not isinstance(poly, list) or len(poly) < 3:
            raise ctx.error(f"{key}.polygon", "expected at least 3 [x, y] corners")
        corners = [_point(ctx, c, f"{key}.polygon") for c in poly]
        g = Polygon(corners)
        if not g.is_valid or g.area <= 0:
            raise ctx.error(f"{key}.polygon", f"room {name!r} is not a simple polygon")
        if not g.exterior.is_ccw:
            corners = corners[::-1]
            g = Polygon(corners)
        if g.buffer(-thick / 2.0, join_style="mitre").is_empty:
            raise ctx.error(f"{key}.polygon", f"room {name!r} is thinner than its walls")
        for j, h in enumerate(geoms):
            inter = g.intersection(h).area
            if inter > 1e-6:
                raise ctx.error(f"{key}.polygon", f"rooms {rooms[j].name!r} and {name!r} "
                                f"overlap ({inter:.3g} m^2)")
        mats = _materials(ctx, r.get("materials"), f"{key}.materials", default_mats)
        rooms.append(Room(name=name, corners=tuple(corners), materials=mats))
        geoms.append(g)
    names = [r.name for r in rooms]

    doors = []
    for j, d in enumerate(p.get("doors", [])):
        key = f"plan.doors[{j}]"
        _check_keys(ctx, d, {"rooms", "center", "width", "p0", "p1"}, key)
        pair = d.get("rooms")
        if not isinstance(pair, list) or len(pair) != 2 or pair[0] == pair[1]:
            raise ctx.error(f"{key}.rooms", f"expected two different room names, got {pair!r}")
        for nm in pair:
            if nm not in names:
                raise ctx.error(f"{key}.rooms", f"no room named {nm!r} (rooms: {names})")
        a, b = names.index(pair[0]), names.index(pair[1])
        shared = geoms[a].boundary.intersection(geoms[b].boundary)
        if shared.length < 1e-9:
            raise ctx.error(key, f"door not on a shared wall: rooms {pair[0]!r} and "
                            f"{pair[1]!r} share no wall")
        if "center" in d:
            if "p0" in d or "p1" in d:
                raise ctx.error(key, "give either center + width or p0 + p1")
            c = _point(ctx, d["center"], f"{key}.center")
            w = _num(ctx, d.get("width", 0.9), f"{key}.width", positive=True)
            if shared.distance(Point(c)) > 1e-3:
                raise ctx.error(f"{key}.center", f"door not on a shared wall: ({c[0]}, {c[1]}) "
                                f"is {shared.distance(Point(c)):.3g} m from the wall shared by "
                                f"{pair[0]!r} and {pair[1]!r}")
            # the straight piece of the shared wall through the centre
            segs = [s for s in getattr(shared, "geoms", [shared]) if s.length > 0]
            pieces = []
            for s in segs:
                cs = np.asarray(s.coords)
                pieces += [LineString(cs[k:k + 2]) for k in range(len(cs) - 1)]
            seg = min(pieces, key=lambda s: s.distance(Point(c)))
            u = np.diff(np.asarray(seg.coords), axis=0)[0]
            u = u / np.linalg.norm(u)
            cc = np.asarray(seg.interpolate(seg.project(Point(c))).coords)[0]
            p0 = tuple(float(v) for v in cc - u * w / 2)
            p1 = tuple(float(v) for v in cc + u * w / 2)
        else:
            if "p0" not in d or "p1" not in d:
                raise ctx.error(key, "expected center + width, or p0 + p1")
            if "width" in d:
                raise ctx.error(f"{key}.width", "width is implied by p0 and p1")
            p0 = _point(ctx, d["p0"], f"{key}.p0")
            p1 = _point(ctx, d["p1"], f"{key}.p1")
        seg = LineString([p0, p1])
        if seg.length <= 0:
            raise ctx.error(key, "door has zero width")
        if seg.difference(shared.buffer(1e-6)).length > 1e-6:
            raise ctx.error(key, f"door not on a shared wall: it extends beyond the wall shared "
                            f"by {pair[0]!r} and {pair[1]!r}")
        doors.append(Door(p0=p0, p1=p1, rooms=(a, b)))

    furniture = []
    for k, f in enumerate(p.get("furniture", [])):
        key = f"plan.furniture[{k}]"
        _check_keys(ctx, f, {"room", "box", "height"}, key)
        if f.get("room") not in names:
            raise ctx.error(f"{key}.room", f"no room named {f.get('room')!r} (rooms: {names})")
        bx = f.get("box")
        if not isinstance(bx, list) or len(bx) != 4:
            raise ctx.error(f"{key}.box", f"expected [x0, y0, x1, y1], got {bx!r}")
        bx = tuple(_num(ctx, v, f"{key}.box") for v in bx)
        if not (bx[0] < bx[2] and bx[1] < bx[3]):
            raise ctx.error(f"{key}.box", f"expected x0 < x1 and y0 < y1, got {list(bx)}")
        ri = names.index(f["room"])
        if not geoms[ri].buffer(-thick / 2.0 + 1e-9, join_style="mitre").covers(box(*bx)):
            raise ctx.error(f"{key}.box", f"furniture is not inside room {f['room']!r}")
        h = _num(ctx, f.get("height", 0.8), f"{key}.height", positive=True)
        furniture.append(Furniture(room=ri, box=bx, height=h))

    plan = FloorPlan(kind="polygon", rooms=tuple(rooms), doors=tuple(doors),
                     furniture=tuple(furniture), ceiling_height=ceiling, wall_thickness=thick,
                     resolution=res)
    # every room reachable through doors
    adj = {i: set() for i in range(len(rooms))}
    for d in doors:
        adj[d.rooms[0]].add(d.rooms[1])
        adj[d.rooms[1]].add(d.rooms[0])
    seen, todo = {0}, [0]
    while todo:
        for m in adj[todo.pop()] - seen:
            seen.add(m)
            todo.append(m)
    if len(seen) < len(rooms):
        lost = [names[i] for i in range(len(rooms)) if i not in seen]
        raise ctx.error("plan.doors", f"rooms {lost} are not connected to {names[0]!r} "
                        "through doors")
    return plan


def _parse_map_plan(ctx, p: dict, base: Path) -> tuple[FloorPlan, str]:
    from jaxssl.scene.rosmap import load_ros_map
    from jaxssl.scene.segmentation import segment_rooms

    _check_keys(ctx, p, {"kind", "map", "ceiling_height", "materials", "segmentation",
                         "rooms"}, "plan")
    m = p.get("map")
    if not isinstance(m, str):
        raise ctx.error("plan.map", f"expected the path of a map_server .yaml file, got {m!r}")
    map_path = (base / m).resolve()
    if not map_path.is_file():
        raise ctx.error("plan.map", f"map file {map_path} not found")
    try:
        occ = load_ros_map(map_path)
    except (ValueError, FileNotFoundError) as e:
        raise ctx.error("plan.map", str(e)) from None
    ceiling = _num(ctx, p.get("ceiling_height", 2.5), "plan.ceiling_height", positive=True)
    default_mats = _materials(ctx, p.get("materials"), "plan.materials", None)
    seg_t = dict(p.get("segmentation", {}))
    if "thresholds" in seg_t:
        t = seg_t["thresholds"]
        if not isinstance(t, list) or len(t) != 3:
            raise ctx.error("plan.segmentation.thresholds", f"expected [start, stop, step], "
                            f"got {t!r}")
        seg_t["thresholds"] = tuple(_num(ctx, v, "plan.segmentation.thresholds",
                                         positive=True) for v in t)
    _check_keys(ctx, seg_t, {"min_area", "max_area", "thresholds", "obstacle_area"},
                "plan.segmentation")
    for k in ("min_area", "max_area", "obstacle_area"):
        if k in seg_t:
            seg_t[k] = _num(ctx, seg_t[k], f"plan.segmentation.{k}", nonneg=True)
    obstacle_area = seg_t.pop("obstacle_area", 0.25)
    seg = SegmentationSpec(**seg_t)
    try:
        labels = segment_rooms(occ.free, occ.resolution, min_area=seg.min_area,
                               max_area=seg.max_area, thresholds=seg.thresholds,
                               obstacle_area=obstacle_area)
    except ValueError as e:
        raise ctx.error("plan.segmentation", str(e)) from None
    n_seg = int(labels.max())
    if n_seg == 0:
        raise ctx.error("plan.segmentation", "the segmentation found no rooms")
    # name segments by a point inside them; named rooms first in spec order
    order, named = [], []
    for i, r in enumerate(p.get("rooms", [])):
        key = f"plan.rooms[{i}]"
        _check_keys(ctx, r, {"name", "at", "materials"}, key)
        name = r.get("name")
        if not isinstance(name, str) or not name or name in [x[0] for x in named]:
            raise ctx.error(f"{key}.name", f"expected a unique non-empty name, got {name!r}")
        at = _point(ctx, r.get("at"), f"{key}.at")
        c = occ.cell_of(at)
        lab = int(labels[c[0], c[1]]) if occ.inside(c) else 0
        if lab == 0:
            raise ctx.error(f"{key}.at", f"({at[0]}, {at[1]}) lies in no segmented room")
        if lab in order:
            other = named[order.index(lab)][0]
            raise ctx.error(f"{key}.at", f"rooms {other!r} and {name!r} name the same segment")
        order.append(lab)
        named.append((name, _materials(ctx, r.get("materials"), f"{key}.materials",
                                       default_mats)))
    for lab in range(1, n_seg + 1):
        if lab not in order:
            order.append(lab)
            named.append((f"segment{lab}", default_mats))
    remap = np.zeros(n_seg + 1, dtype=np.int32)
    remap[order] = np.arange(1, n_seg + 1)
    labels = remap[labels]
    rooms = tuple(Room(name=nm, corners=_segment_outline(labels == i + 1, occ), materials=mt)
                  for i, (nm, mt) in enumerate(named))
    plan = FloorPlan(kind="map", rooms=rooms, ceiling_height=ceiling,
                     resolution=occ.resolution, map_occupancy=occ, map_labels=labels,
                     segmentation=seg)
    object.__setattr__(plan, "_obstacle_area", obstacle_area)
    return plan, str(map_path)


def _segment_outline(mask: np.ndarray, occ) -> tuple[tuple[float, float], ...]:
    from shapely.geometry import Polygon
    from shapely.geometry.polygon import orient
    from skimage.measure import approximate_polygon, find_contours

    contours = find_contours(np.pad(mask, 1).astype(np.float64), 0.5)
    c = max(contours, key=len) - 1.0
    xy = approximate_polygon(occ.xy_of(c), tolerance=occ.resolution)[:-1]
    poly = orient(Polygon(xy).buffer(0), 1.0) if len(xy) >= 3 else None
    if poly is None or poly.geom_type != "Polygon":
        return tuple((float(x), float(y)) for x, y in xy)
    return tuple((float(x), float(y)) for x, y in np.asarray(poly.exterior.coords)[:-1])


# ------------------------------------------------------------------------------ scene
@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """A validated scene.

    Attributes:
      name: scene name.
      path: the TOML file (or ``None`` for generated scenes).
      plan: the floor plan.
      fs: sample rate in Hz.
      array: the mic array.
      station: ``(x, y, yaw)`` robot pose in the hallway (metres, radians).
      station_room: index into ``plan.rooms`` of the station's room.
      candidate_rooms: indices into ``plan.rooms`` of the rooms the user may be in (all but
        the station's room), in the order of ``room_names``.
      room_names: names of the candidate rooms (length R).
      spots: float64 ``[n_spots, 2]`` source spots in metres (world frame).
      spot_room: int64 ``[n_spots]`` index 0..R-1 into the candidate rooms.
      viewpoints: float64 ``[R, 3]`` robot viewing pose ``(x, y, yaw)`` per candidate room.
      samples_per_spot: recordings per spot.
      n_samples: total number of samples (``<= samples_per_spot * n_spots``; samples are
        taken spot-major and the tail is cut).
      head_height: the user's mouth height in metres.
      jitter: ``(radius_m, (head_lo, head_hi))`` per-sample spot jitter.
      speech, noise, acoustics: settings of the acoustics stage.
      seed: the scene's base random seed.
      spec: the raw parsed spec dict (as read from TOML).
    """

    name: str
    path: Path | None
    plan: FloorPlan
    fs: int
    array: ArraySpec
    station: tuple[float, float, float]
    station_room: int
    candidate_rooms: tuple[int, ...]
    room_names: tuple[str, ...]
    spots: np.ndarray
    spot_room: np.ndarray
    viewpoints: np.ndarray
    samples_per_spot: int
    n_samples: int
    head_height: float
    jitter: tuple[float, tuple[float, float]]
    speech: SpeechSpec
    noise: NoiseSpec
    acoustics: AcousticsSpec
    seed: int
    spec: dict = dataclasses.field(repr=False, default_factory=dict)

    @property
    def n_rooms(self) -> int:
        return len(self.room_names)

    def mic_xyz(self) -> np.ndarray:
        """float64 ``[n_mics, 3]`` world coordinates of the mics at the station.

        The array is centred on the station ``(x, y)`` at ``array.height``, rotated by
        ``station yaw + array.heading``.
        """
        from jaxssl import arrays

        x, y, yaw = self.station
        c = (x, y, self.array.height)
        heading = yaw + self.array.heading
        if self.array.kind == "uca":
            return arrays.uca(self.array.n_mics, self.array.radius, c, heading=heading)
        return arrays.ula(self.array.n_mics, self.array.spacing, c, heading=heading)

    def source_xyz(self) -> np.ndarray:
        """float64 ``[n_spots, 3]`` spot positions at head height (no jitter)."""
        return np.concatenate([self.spots, np.full((len(self.spots), 1), self.head_height)],
                              axis=1)

    @property
    def waypoints(self) -> np.ndarray:
        """float64 ``[R+1, 2]``: the station, then each candidate room's viewpoint (metres)."""
        return np.concatenate([np.asarray(self.station)[None, :2], self.viewpoints[:, :2]])

    @cached_property
    def travel(self) -> np.ndarray:
        """float64 ``[R+1, R+1]`` geodesic travel distances in metres (0 = station,
        i+1 = candidate room i's viewpoint)."""
        return travel_distances(self.plan.occupancy, self.waypoints)

    def travel_path(self, i: int, j: int) -> np.ndarray:
        """float64 ``[n, 2]`` the shortest path from waypoint ``i`` to waypoint ``j``
        (indices as in ``travel``: 0 = station, r+1 = candidate room r); its length is
        ``travel[i, j]``."""
        from jaxssl.scene.grid import shortest_path

        w = self.waypoints
        for name, k in (("i", i), ("j", j)):
            if not 0 <= int(k) < len(w):
                raise ValueError(f"{name}: expected a waypoint index in [0, {len(w)}), got {k}")
        i, j = int(i), int(j)
        if i > j:  # the same path as travel[j, i], reversed
            return shortest_path(self.plan.occupancy, w[j], w[i])[::-1].copy()
        return shortest_path(self.plan.occupancy, w[i], w[j])

    def visit_path(self, rooms) -> np.ndarray:
        """float64 ``[n, 2]`` the robot's path from the station through the viewpoints of
        ``rooms`` (candidate room indices, in visit order) and back to the station."""
        stops = [0, *[int(r) + 1 for r in rooms], 0]
        parts = [self.travel_path(a, b) for a, b in zip(stops[:-1], stops[1:], strict=True)]
        return np.concatenate([parts[0], *[p[1:] for p in parts[1:]]]) if parts else \
            self.waypoints[:1]

    @cached_property
    def geometry(self) -> np.ndarray:
        """float32 ``[132]`` geometry feature of the map with the robot at the station."""
        return geometry_feature(self.plan.occupancy, self.station[:2])

    def acoustic_polygon(self):
        """``plan.acoustic_polygon(acoustics.max_walls)``."""
        return self.plan.acoustic_polygon(self.acoustics.max_walls)


def load_scene(path) -> Scene:
    """Load and validate a scene TOML file.

    Args:
      path: the ``.toml`` file; relative paths inside it are relative to its folder.

    Returns:
      ``Scene``.

    Raises:
      FileNotFoundError: the file does not exist.
      SceneError (a ValueError): the spec is invalid; the message names file, key, reason.
    """
    path = Path(path)
    return scene_from_spec(read_toml(path, "scene file", SceneError), path=path)


def scene_from_spec(spec: dict, *, path=None, base_dir=None) -> Scene:
    """Build a scene from a parsed spec dict (the TOML format of ``scenes/README.md``).

    Args:
      spec: the spec.
      path: the file it came from (for messages and relative paths), or ``None``.
      base_dir: folder for relative paths (default: the file's folder, else the cwd).
    """
    path = Path(path) if path is not None else None
    ctx = _Ctx(path if path is not None else "<spec>")
    base = Path(base_dir) if base_dir is not None else (path.parent if path else Path.cwd())
    raw = copy.deepcopy(spec)
    _check_keys(ctx, spec, _TOP_KEYS, "")
    name = spec.get("name", path.stem if path else "scene")
    if not isinstance(name, str):
        raise ctx.error("name", f"expected a string, got {name!r}")
    fs = _int(ctx, spec.get("fs", 16000), "fs", lo=1)
    seed = _int(ctx, spec.get("seed", 0), "seed", lo=0)
    sps = _int(ctx, spec.get("samples_per_spot", 1), "samples_per_spot", lo=1)

    p = spec.get("plan")
    if not isinstance(p, dict):
        raise ctx.error("plan", "missing [plan] table")
    kind = p.get("kind", "polygon")
    if kind == "polygon":
        plan = _parse_polygon_plan(ctx, p, base)
    elif kind == "map":
        plan, _ = _parse_map_plan(ctx, p, base)
    else:
        raise ctx.error("plan.kind", f"expected 'polygon' or 'map', got {kind!r}")
    occ = plan.occupancy

    array = _spec_from_table(ctx, ArraySpec, spec.get("array"), "array")
    speech = _spec_from_table(ctx, SpeechSpec, spec.get("speech"), "speech")
    if speech.source not in ("arctic", "synthetic"):
        d = (base / speech.source).resolve()
        if not d.is_dir():
            raise ctx.error("speech.source", f"expected 'arctic', 'synthetic' or a directory "
                            f"of wav files; {d} is not a directory")
        speech = dataclasses.replace(speech, source=str(d))
    noise = _spec_from_table(ctx, NoiseSpec, spec.get("noise"), "noise")
    acoustics = _spec_from_table(ctx, AcousticsSpec, spec.get("acoustics"), "acoustics")

    # ---- station
    st = spec.get("station")
    if not isinstance(st, dict):
        raise ctx.error("station", "missing [station] table with pose = [x, y, yaw]")
    _check_keys(ctx, st, {"pose", "room"}, "station")
    pose = st.get("pose")
    if isinstance(pose, list) and len(pose) == 2:
        pose = [*pose, 0.0]
    station = _point(ctx, pose, "station.pose", 3)
    if not occ.is_free(station[:2]):
        raise ctx.error("station.pose", f"station ({station[0]}, {station[1]}) is outside "
                        "the free space")
    station_room = int(plan.room_at(np.asarray(station[:2])))
    if station_room < 0:
        raise ctx.error("station.pose", "station lies in no room")
    if "room" in st and st["room"] != plan.rooms[station_room].name:
        raise ctx.error("station.room", f"the station pose lies in room "
                        f"{plan.rooms[station_room].name!r}, not {st['room']!r}")
    candidates = tuple(i for i in range(len(plan.rooms)) if i != station_room)
    if not candidates:
        raise ctx.error("plan.rooms", "a scene needs at least one room besides the station's")
    room_names = tuple(plan.rooms[i].name for i in candidates)

    # ---- spots
    sp = spec.get("spots", {})
    _check_keys(ctx, sp, {"head_height", "jitter_radius", "head_height_range", "clearance",
                          "min_spacing", "seed", "n_random", "rooms"}, "spots")
    head = _num(ctx, sp.get("head_height", 1.6), "spots.head_height", positive=True)
    if head >= plan.ceiling_height:
        raise ctx.error("spots.head_height", f"{head} m is not below the ceiling "
                        f"({plan.ceiling_height} m)")
    jit_r = _num(ctx, sp.get("jitter_radius", 0.0), "spots.jitter_radius", nonneg=True)
    hrange = _range(ctx, sp.get("head_height_range", [head, head]), "spots.head_height_range")
    if hrange[1] >= plan.ceiling_height:
        raise ctx.error("spots.head_height_range", "heads must stay below the ceiling")
    clearance = _num(ctx, sp.get("clearance", 0.3), "spots.clearance", nonneg=True)
    spacing = _num(ctx, sp.get("min_spacing", 0.5), "spots.min_spacing", nonneg=True)
    spot_seed = _int(ctx, sp.get("seed", seed), "spots.seed", lo=0)
    n_default = _int(ctx, sp.get("n_random", 0), "spots.n_random", lo=0)
    per_room = sp.get("rooms", {})
    _check_keys(ctx, per_room, set(room_names), "spots.rooms")
    from jaxssl.scene.layout import free_clearance, sample_spots

    clear_map = free_clearance(plan)
    spots, spot_room = [], []
    rng = np.random.default_rng(spot_seed)
    for r, ri in enumerate(candidates):
        rname = plan.rooms[ri].name
        t = per_room.get(rname, {})
        key = f"spots.rooms.{rname}"
        _check_keys(ctx, t, {"xy", "n_random"}, key)
        explicit = [_point(ctx, v, f"{key}.xy") for v in t.get("xy", [])]
        for v in explicit:
            _check_spot(ctx, plan, v, ri, f"{key}.xy")
        n_rand = _int(ctx, t.get("n_random", n_default), f"{key}.n_random", lo=0)
        extra = sample_spots(plan, ri, n_rand, rng, clearance=clearance, min_spacing=spacing,
                             existing=np.asarray(explicit).reshape(-1, 2),
                             clearance_map=clear_map)
        if len(extra) < n_rand:
            raise ctx.error(f"{key}.n_random", f"room {rname!r} has room for only "
                            f"{len(extra)} random spots with clearance {clearance} m and "
                            f"spacing {spacing} m")
        for v in [*explicit, *map(tuple, extra)]:
            spots.append(v)
            spot_room.append(r)
    if not spots:
        raise ctx.error("spots", "the scene has no source spots")
    spots = np.asarray(spots, dtype=np.float64).reshape(-1, 2)
    spot_room = np.asarray(spot_room, dtype=np.int64)
    n_samples = _int(ctx, spec.get("n_samples", sps * len(spots)), "n_samples", lo=1)
    if n_samples > sps * len(spots):
        raise ctx.error("n_samples", f"expected <= samples_per_spot * n_spots = "
                        f"{sps * len(spots)}, got {n_samples}")

    # ---- viewpoints
    vp = spec.get("viewpoints", {})
    _check_keys(ctx, vp, set(room_names), "viewpoints")
    from jaxssl.scene.layout import default_viewpoint

    views = []
    for ri in candidates:
        rname = plan.rooms[ri].name
        if rname in vp:
            v = vp[rname]
            if isinstance(v, list) and len(v) == 2:
                v = [*v, 0.0]
            v = _point(ctx, v, f"viewpoints.{rname}", 3)
            if not occ.is_free(v[:2]):
                raise ctx.error(f"viewpoints.{rname}", f"({v[0]}, {v[1]}) is outside the free "
                                "space")
            if int(plan.room_at(np.asarray(v[:2]))) != ri:
                raise ctx.error(f"viewpoints.{rname}", f"({v[0]}, {v[1]}) is not in room "
                                f"{rname!r}")
        else:
            v = (*default_viewpoint(plan, ri, clear_map), 0.0)
        views.append(v)
    viewpoints = np.asarray(views, dtype=np.float64).reshape(-1, 3)

    # ---- reachability and the acoustic polygon
    from scipy import ndimage

    comp, _ = ndimage.label(occ.free, structure=np.ones((3, 3), bool))
    home = comp[tuple(occ.cell_of(station[:2]))]
    for what, pts in (("spots", spots), ("viewpoints", viewpoints[:, :2])):
        c = occ.cell_of(pts)
        bad = np.nonzero(comp[c[:, 0], c[:, 1]] != home)[0]
        if len(bad):
            raise ctx.error(what, f"{what[:-1]} {int(bad[0])} at {tuple(pts[bad[0]])} is not "
                            "reachable from the station")
    try:
        corners, _ = plan.acoustic_polygon(acoustics.max_walls)
    except ValueError as e:
        raise ctx.error("acoustics.max_walls", str(e)) from None
    import shapely
    from shapely.geometry import Polygon

    apoly = Polygon(corners)
    inside = shapely.contains_xy(apoly, spots[:, 0], spots[:, 1])
    if not inside.all():
        i = int(np.nonzero(~inside)[0][0])
        raise ctx.error("acoustics.max_walls", f"spot {i} at {tuple(spots[i])} lies outside the "
                        "simplified acoustic polygon")
    if not shapely.contains_xy(apoly, station[0], station[1]):
        raise ctx.error("acoustics.max_walls", "the station lies outside the simplified "
                        "acoustic polygon")

    return Scene(name=name, path=path, plan=plan, fs=fs, array=array, station=station,
                 station_room=station_room, candidate_rooms=candidates, room_names=room_names,
                 spots=spots, spot_room=spot_room, viewpoints=viewpoints, samples_per_spot=sps,
                 n_samples=n_samples, head_height=head, jitter=(jit_r, hrange), speech=speech,
                 noise=noise, acoustics=acoustics, seed=seed, spec=raw)


def _check_spot(ctx, plan: FloorPlan, xy, ri: int, key: str):
    from shapely.geometry import Point, box

    name = plan.rooms[ri].name
    if int(plan.room_at(np.asarray(xy))) != ri:
        raise ctx.error(key, f"spot ({xy[0]}, {xy[1]}) is outside its room {name!r}")
    if plan.kind == "polygon":
        for f in plan.furniture:
            if box(*f.box).covers(Point(xy)):
                raise ctx.error(key, f"spot ({xy[0]}, {xy[1]}) is inside furniture "
                                f"{list(f.box)}")
        if not plan._interior_geoms[ri].contains(Point(xy)):
            raise ctx.error(key, f"spot ({xy[0]}, {xy[1]}) is inside a wall of room {name!r}")
    if not plan.occupancy.is_free(xy):
        raise ctx.error(key, f"spot ({xy[0]}, {xy[1]}) is not in free space")


# ---------------------------------------------------------------------------- writing
def _material_spec(m: Material):
    if m.name is not None and m.scattering == 0.0:
        return m.name
    d: dict[str, Any] = {}
    if m.name is not None:
        d["name"] = m.name
    else:
        d["absorption"] = list(m.absorption) if len(m.absorption) > 1 else m.absorption[0]
        if m.center_freqs is not None:
            d["center_freqs"] = list(m.center_freqs)
    d["scattering"] = list(m.scattering) if isinstance(m.scattering, tuple) else m.scattering
    return d


def _materials_spec(m: RoomMaterials) -> dict:
    return {s: _material_spec(getattr(m, s)) for s in ("wall", "floor", "ceiling")}


def plan_to_spec(plan: FloorPlan, *, map_path=None) -> dict:
    """The ``[plan]`` table that rebuilds ``plan`` (explicit: every room's materials,
    doors as ``p0``/``p1``). Map plans need ``map_path`` (their ``.yaml``)."""
    if plan.kind == "map":
        if map_path is None:
            raise ValueError("map_path: required for map plans")
        rooms = []
        for i, r in enumerate(plan.rooms):
            from scipy import ndimage

            mask = plan.labels == i + 1
            d = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
            c = np.unravel_index(int(np.argmax(d)), d.shape)
            at = plan.occupancy.xy_of(np.asarray(c))
            rooms.append({"name": r.name, "at": [float(at[0]), float(at[1])],
                          "materials": _materials_spec(r.materials)})
        seg = plan.segmentation
        return {"kind": "map", "map": str(map_path), "ceiling_height": plan.ceiling_height,
                "segmentation": {"min_area": seg.min_area, "max_area": seg.max_area,
                                 "thresholds": list(seg.thresholds),
                                 "obstacle_area": getattr(plan, "_obstacle_area", 0.25)},
                "rooms": rooms}
    out = {"kind": "polygon", "ceiling_height": plan.ceiling_height,
           "wall_thickness": plan.wall_thickness, "resolution": plan.resolution,
           "rooms": [{"name": r.name, "polygon": [list(c) for c in r.corners],
                      "materials": _materials_spec(r.materials)} for r in plan.rooms]}
    if plan.doors:
        out["doors"] = [{"rooms": [plan.rooms[d.rooms[0]].name, plan.rooms[d.rooms[1]].name],
                         "p0": list(d.p0), "p1": list(d.p1)} for d in plan.doors]
    if plan.furniture:
        out["furniture"] = [{"room": plan.rooms[f.room].name, "box": list(f.box),
                             "height": f.height} for f in plan.furniture]
    return out


def scene_to_spec(scene: Scene) -> dict:
    """A fully explicit spec dict that rebuilds ``scene`` (spots and viewpoints as
    coordinates, materials per room); ``scene_from_spec(scene_to_spec(s))`` equals ``s``."""
    map_path = None
    if scene.plan.kind == "map":
        base = scene.path.parent if scene.path else Path.cwd()
        map_path = (base / scene.spec["plan"]["map"]).resolve()
    spots_rooms = {}
    for r, name in enumerate(scene.room_names):
        spots_rooms[name] = {"xy": [list(map(float, p)) for p in scene.spots[scene.spot_room == r]],
                             "n_random": 0}
    out = {
        "name": scene.name, "fs": scene.fs, "seed": scene.seed,
        "samples_per_spot": scene.samples_per_spot, "n_samples": scene.n_samples,
        "plan": plan_to_spec(scene.plan, map_path=map_path),
        "station": {"pose": list(scene.station)},
        "spots": {"head_height": scene.head_height, "jitter_radius": scene.jitter[0],
                  "head_height_range": list(scene.jitter[1]), "n_random": 0,
                  "min_spacing": 0.0, "clearance": 0.0, "rooms": spots_rooms},
        "viewpoints": {n: list(map(float, v)) for n, v in zip(scene.room_names,
                                                              scene.viewpoints, strict=True)},
    }
    for key, spec in (("array", scene.array), ("speech", scene.speech), ("noise", scene.noise),
                      ("acoustics", scene.acoustics)):
        d = dataclasses.asdict(spec)
        out[key] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()
                    if v is not None}
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            raise ValueError(f"cannot write {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise ValueError(f"cannot write {type(v).__name__} to TOML")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def dumps_toml(spec: dict) -> str:
    """Serialise a spec dict (nested tables, arrays of tables, scalars, lists) to TOML."""
    lines: list[str] = []

    def table(d: dict, prefix: str):
        simple = {k: v for k, v in d.items() if not _is_table(v) and not _is_table_array(v)}
        for k, v in simple.items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in d.items():
            name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
            if _is_table(v):
                lines.append("")
                lines.append(f"[{name}]")
                table(v, name)
            elif _is_table_array(v):
                for item in v:
                    lines.append("")
                    lines.append(f"[[{name}]]")
                    table(item, name)

    table(spec, "")
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table(v) -> bool:
    return isinstance(v, dict)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)
