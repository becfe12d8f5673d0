"""Scenes: a floor plan plus the robot station, the user's source spots, the mic array and
the settings of the later stages, parsed and validated from TOML (``scenes/*.toml``)."""

from __future__ import annotations

import copy
import dataclasses
from functools import cached_property
from pathlib import Path

import numpy as np

from jaxssl._checks import read_toml
from jaxssl.scene.checks import (
    SpecContext,
    check_keys,
    spec_from_table,
    spec_int,
    spec_number,
    spec_point,
    spec_range,
)
from jaxssl.scene.grid import geometry_feature, travel_distances
from jaxssl.scene.plan import FloorPlan
from jaxssl.scene.plan_parse import parse_map_plan, parse_polygon_plan
from jaxssl.scene.spec import (
    AcousticsSpec,
    ArraySpec,
    NoiseSpec,
    SceneError,
    SpeechSpec,
)

__all__ = ["Scene", "load_scene", "scene_from_spec", "TOP_KEYS"]

#: The top-level keys of a scene file.
TOP_KEYS = {"name", "description", "fs", "seed", "samples_per_spot", "n_samples", "plan",
             "station", "spots", "viewpoints", "array", "speech", "noise", "acoustics"}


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
    ctx = SpecContext(path if path is not None else "<spec>")
    base = Path(base_dir) if base_dir is not None else (path.parent if path else Path.cwd())
    raw = copy.deepcopy(spec)
    check_keys(ctx, spec, TOP_KEYS, "")
    name = spec.get("name", path.stem if path else "scene")
    if not isinstance(name, str):
        raise ctx.error("name", f"expected a string, got {name!r}")
    fs = spec_int(ctx, spec.get("fs", 16000), "fs", lo=1)
    seed = spec_int(ctx, spec.get("seed", 0), "seed", lo=0)
    sps = spec_int(ctx, spec.get("samples_per_spot", 1), "samples_per_spot", lo=1)

    p = spec.get("plan")
    if not isinstance(p, dict):
        raise ctx.error("plan", "missing [plan] table")
    kind = p.get("kind", "polygon")
    if kind == "polygon":
        plan = parse_polygon_plan(ctx, p, base)
    elif kind == "map":
        plan, _ = parse_map_plan(ctx, p, base)
    else:
        raise ctx.error("plan.kind", f"expected 'polygon' or 'map', got {kind!r}")
    occ = plan.occupancy

    array = spec_from_table(ctx, ArraySpec, spec.get("array"), "array")
    speech = spec_from_table(ctx, SpeechSpec, spec.get("speech"), "speech")
    if speech.source not in ("arctic", "synthetic"):
        d = (base / speech.source).resolve()
        if not d.is_dir():
            raise ctx.error("speech.source", f"expected 'arctic', 'synthetic' or a directory "
                            f"of wav files; {d} is not a directory")
        speech = dataclasses.replace(speech, source=str(d))
    noise = spec_from_table(ctx, NoiseSpec, spec.get("noise"), "noise")
    acoustics = spec_from_table(ctx, AcousticsSpec, spec.get("acoustics"), "acoustics")

    # ---- station
    st = spec.get("station")
    if not isinstance(st, dict):
        raise ctx.error("station", "missing [station] table with pose = [x, y, yaw]")
    check_keys(ctx, st, {"pose", "room"}, "station")
    pose = st.get("pose")
    if isinstance(pose, list) and len(pose) == 2:
        pose = [*pose, 0.0]
    station = spec_point(ctx, pose, "station.pose", 3)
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
    check_keys(ctx, sp, {"head_height", "jitter_radius", "head_height_range", "clearance",
                          "min_spacing", "seed", "n_random", "rooms"}, "spots")
    head = spec_number(ctx, sp.get("head_height", 1.6), "spots.head_height", positive=True)
    if head >= plan.ceiling_height:
        raise ctx.error("spots.head_height", f"{head} m is not below the ceiling "
                        f"({plan.ceiling_height} m)")
    jit_r = spec_number(ctx, sp.get("jitter_radius", 0.0), "spots.jitter_radius", nonneg=True)
    hrange = spec_range(ctx, sp.get("head_height_range", [head, head]), "spots.head_height_range")
    if hrange[1] >= plan.ceiling_height:
        raise ctx.error("spots.head_height_range", "heads must stay below the ceiling")
    clearance = spec_number(ctx, sp.get("clearance", 0.3), "spots.clearance", nonneg=True)
    spacing = spec_number(ctx, sp.get("min_spacing", 0.5), "spots.min_spacing", nonneg=True)
    spot_seed = spec_int(ctx, sp.get("seed", seed), "spots.seed", lo=0)
    n_default = spec_int(ctx, sp.get("n_random", 0), "spots.n_random", lo=0)
    per_room = sp.get("rooms", {})
    check_keys(ctx, per_room, set(room_names), "spots.rooms")
    from jaxssl.scene.layout import free_clearance, sample_spots

    clear_map = free_clearance(plan)
    spots, spot_room = [], []
    rng = np.random.default_rng(spot_seed)
    for r, ri in enumerate(candidates):
        rname = plan.rooms[ri].name
        t = per_room.get(rname, {})
        key = f"spots.rooms.{rname}"
        check_keys(ctx, t, {"xy", "n_random"}, key)
        explicit = [spec_point(ctx, v, f"{key}.xy") for v in t.get("xy", [])]
        for v in explicit:
            _check_spot(ctx, plan, v, ri, f"{key}.xy")
        n_rand = spec_int(ctx, t.get("n_random", n_default), f"{key}.n_random", lo=0)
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
    n_samples = spec_int(ctx, spec.get("n_samples", sps * len(spots)), "n_samples", lo=1)
    if n_samples > sps * len(spots):
        raise ctx.error("n_samples", f"expected <= samples_per_spot * n_spots = "
                        f"{sps * len(spots)}, got {n_samples}")
    from jaxssl.limits import over_limit
    from jaxssl.scene.sources import LEAD_S, TAIL_S

    # the bank's recordings: float32 [n_samples, n_mics, (lead + segment + tail + RIR) * fs]
    seconds = LEAD_S + speech.segment_s + TAIL_S + acoustics.rir_max_len_s
    msg = over_limit(float(n_samples) * array.n_mics * seconds * fs * 4,
                     f"{n_samples} samples ({sps} per spot x {len(spots)} spots, "
                     f"{array.n_mics} mics, {seconds:.2f} s)")
    if msg:
        raise ctx.error("n_samples" if "n_samples" in spec else "samples_per_spot", msg)

    # ---- viewpoints
    vp = spec.get("viewpoints", {})
    check_keys(ctx, vp, set(room_names), "viewpoints")
    from jaxssl.scene.layout import default_viewpoint

    views = []
    for ri in candidates:
        rname = plan.rooms[ri].name
        if rname in vp:
            v = vp[rname]
            if isinstance(v, list) and len(v) == 2:
                v = [*v, 0.0]
            v = spec_point(ctx, v, f"viewpoints.{rname}", 3)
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
