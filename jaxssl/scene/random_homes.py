"""Random homes: a hallway with 2-6 rectangular rooms along it, each with a door to the
hallway, random sizes, materials and furniture, the robot in the hallway.

``random_home(settings, seed)`` is a pure function of ``(settings, seed)``: it draws a
layout from ``numpy.random.default_rng(seed)``, writes it as a polygon-plan spec and
validates it with the normal scene loader; an invalid draw (a room with no space for its
spots, furniture cutting a spot off, too many walls) is redrawn from the same stream.

Room counts (``generator.room_counts``): ``"uniform"`` draws each home's count uniformly
from ``n_rooms`` (so N homes cover the counts only on average: 22 homes gave 2, 1, 5, 6, 8
homes with 2..6 rooms); ``"balanced"`` gives home ``seed`` exactly
``n_rooms[0] + seed % (n_rooms[1] - n_rooms[0] + 1)`` rooms, so any run of consecutive
seeds covers every count evenly (5 k homes -> k per count for 2-6), the rest of the
layout still drawn from ``default_rng(seed)``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from jaxssl._checks import read_toml
from jaxssl.scene.checks import (
    SpecContext,
    check_keys,
    spec_from_table,
    spec_int,
    spec_number,
    spec_range,
)
from jaxssl.scene.scene import Scene
from jaxssl.scene.scene import scene_from_spec as _scene_from_spec
from jaxssl.scene.spec import AcousticsSpec, ArraySpec, NoiseSpec, SceneError, SpeechSpec

__all__ = ["RandomHomeSettings", "GeneratorSpec", "load_random_homes", "random_home",
           "random_home_spec", "home_room_count", "ROOM_COUNTS"]

#: Values of ``generator.room_counts``.
ROOM_COUNTS = ("uniform", "balanced")


@dataclasses.dataclass(frozen=True)
class GeneratorSpec:
    """Ranges of the random layout generator (metres; ``(lo, hi)`` uniform ranges).

    Attributes:
      n_rooms: ``(min, max)`` rooms besides the hallway (inclusive).
      room_counts: ``"uniform"`` (drawn per home) or ``"balanced"`` (home ``seed`` has
        ``n_rooms[0] + seed % (n_rooms[1] - n_rooms[0] + 1)`` rooms).
      hallway_width: hallway width.
      room_width: room extent along the hallway.
      room_depth: room extent away from the hallway.
      door_width: door opening width.
      wall_thickness: wall thickness (one draw per home).
      ceiling_height: ceiling height (one draw per home).
      wall_absorption, wall_scattering: per-room flat wall coefficients.
      floor_materials, ceiling_materials: pyroomacoustics names drawn per room.
      furniture_prob: probability that a room has furniture.
      furniture_max: most boxes per furnished room.
      furniture_size: box side lengths.
      furniture_height: box heights.
      spots_per_room: random source spots per room.
      grid: coordinates are rounded to this step (metres).
      max_tries: draws before giving up.
    """

    n_rooms: tuple[int, int] = (2, 6)
    room_counts: str = "uniform"
    hallway_width: tuple[float, float] = (1.2, 2.0)
    room_width: tuple[float, float] = (2.5, 5.0)
    room_depth: tuple[float, float] = (2.5, 5.0)
    door_width: tuple[float, float] = (0.8, 1.2)
    wall_thickness: tuple[float, float] = (0.1, 0.2)
    ceiling_height: tuple[float, float] = (2.4, 3.0)
    wall_absorption: tuple[float, float] = (0.02, 0.2)
    wall_scattering: tuple[float, float] = (0.0, 0.2)
    floor_materials: tuple[str, ...] = ("linoleum_on_concrete", "carpet_cotton",
                                        "carpet_tufted_9.5mm", "wood_16mm")
    ceiling_materials: tuple[str, ...] = ("ceiling_plasterboard", "ceiling_fissured_tile")
    furniture_prob: float = 0.5
    furniture_max: int = 2
    furniture_size: tuple[float, float] = (0.5, 1.6)
    furniture_height: tuple[float, float] = (0.4, 1.0)
    spots_per_room: int = 3
    grid: float = 0.05
    max_tries: int = 100


@dataclasses.dataclass(frozen=True)
class RandomHomeSettings:
    """Settings of a family of random homes (``scenes/random_homes.toml``)."""

    name: str = "random_homes"
    fs: int = 16000
    samples_per_spot: int = 4
    n_layouts: int = 100
    generator: GeneratorSpec = GeneratorSpec()
    head_height: float = 1.6
    jitter_radius: float = 0.1
    head_height_range: tuple[float, float] = (1.5, 1.75)
    clearance: float = 0.4
    min_spacing: float = 0.8
    resolution: float = 0.05
    array: ArraySpec = ArraySpec()
    speech: SpeechSpec = SpeechSpec()
    noise: NoiseSpec = NoiseSpec()
    acoustics: AcousticsSpec = AcousticsSpec()
    path: str | None = None


def load_random_homes(path) -> RandomHomeSettings:
    """Load and validate random-home settings from TOML (format: ``scenes/README.md``)."""
    import pyroomacoustics as pra

    path = Path(path)
    d = read_toml(path, "settings file", SceneError)
    ctx = SpecContext(path)
    check_keys(ctx, d, {"name", "description", "fs", "samples_per_spot", "n_layouts",
                         "generator", "spots", "resolution", "array", "speech", "noise",
                         "acoustics"}, "")
    g = d.get("generator", {})
    fields = {f.name: f for f in dataclasses.fields(GeneratorSpec)}
    check_keys(ctx, g, set(fields), "generator")
    known = {m for group in pra.materials_data["absorption"].values() for m in group}
    gen = {}
    for k, v in g.items():
        key = f"generator.{k}"
        default = fields[k].default
        if k == "n_rooms":
            lo, hi = (spec_int(ctx, x, key, lo=1) for x in (v if isinstance(v, list) else [v, v]))
            if hi < lo or hi > 12:
                raise ctx.error(key, f"expected [lo, hi] with 1 <= lo <= hi <= 12, got {v!r}")
            gen[k] = (lo, hi)
        elif k == "room_counts":
            if v not in ROOM_COUNTS:
                raise ctx.error(key, f"expected one of {', '.join(map(repr, ROOM_COUNTS))}, "
                                f"got {v!r}")
            gen[k] = v
        elif k in ("floor_materials", "ceiling_materials"):
            if not isinstance(v, list) or not v:
                raise ctx.error(key, "expected a non-empty list of material names")
            for m in v:
                if m not in known:
                    raise ctx.error(key, f"unknown pyroomacoustics material {m!r}")
            gen[k] = tuple(v)
        elif k in ("furniture_max", "spots_per_room", "max_tries"):
            gen[k] = spec_int(ctx, v, key, lo=0 if k == "furniture_max" else 1)
        elif k == "furniture_prob":
            gen[k] = spec_number(ctx, v, key, lo=0.0, hi=1.0)
        elif k == "grid":
            gen[k] = spec_number(ctx, v, key, positive=True)
        else:
            lo, hi = spec_range(ctx, v, key)
            if lo < 0 or ("absorption" in k or "scattering" in k) and hi > 1:
                raise ctx.error(key, f"out of range: {v!r}")
            if k not in ("wall_absorption", "wall_scattering") and not lo > 0:
                raise ctx.error(key, f"expected positive lengths, got {v!r}")
            gen[k] = (lo, hi)
        del default
    gen = GeneratorSpec(**gen)
    if gen.door_width[1] + 2 * (gen.wall_thickness[1] + 0.1) > gen.room_width[0]:
        raise ctx.error("generator.door_width", "doors must fit in the narrowest room "
                        "(door_width + 2 * (wall_thickness + 0.1) <= room_width)")
    sp = d.get("spots", {})
    check_keys(ctx, sp, {"head_height", "jitter_radius", "head_height_range", "clearance",
                          "min_spacing"}, "spots")
    out = dict(
        name=d.get("name", path.stem),
        fs=spec_int(ctx, d.get("fs", 16000), "fs", lo=1),
        samples_per_spot=spec_int(ctx, d.get("samples_per_spot", 4), "samples_per_spot", lo=1),
        n_layouts=spec_int(ctx, d.get("n_layouts", 100), "n_layouts", lo=1),
        resolution=spec_number(ctx, d.get("resolution", 0.05), "resolution", positive=True),
        generator=gen,
        array=spec_from_table(ctx, ArraySpec, d.get("array"), "array"),
        speech=spec_from_table(ctx, SpeechSpec, d.get("speech"), "speech"),
        noise=spec_from_table(ctx, NoiseSpec, d.get("noise"), "noise"),
        acoustics=spec_from_table(ctx, AcousticsSpec, d.get("acoustics"), "acoustics"),
        path=str(path.resolve()),
    )
    for k in ("head_height", "jitter_radius", "clearance", "min_spacing"):
        if k in sp:
            out[k] = spec_number(ctx, sp[k], f"spots.{k}", nonneg=True)
    if "head_height_range" in sp:
        out["head_height_range"] = spec_range(ctx, sp["head_height_range"], "spots.head_height_range")
    if max(out.get("head_height", 1.6), out.get("head_height_range", (0, 1.75))[1]) >= \
            gen.ceiling_height[0]:
        raise ctx.error("spots.head_height", "heads must stay below the lowest ceiling")
    return RandomHomeSettings(**out)


def _r(x: float, step: float) -> float:
    return float(round(round(x / step) * step, 6))


def home_room_count(generator: GeneratorSpec, seed: int) -> int | None:
    """Rooms (besides the hallway) of home ``seed``: fixed by ``"balanced"``, else None
    (``"uniform"``: drawn inside :func:`random_home_spec`)."""
    if generator.room_counts == "balanced":
        lo, hi = generator.n_rooms
        return lo + int(seed) % (hi - lo + 1)
    if generator.room_counts != "uniform":
        raise ValueError(f"generator.room_counts: expected one of {ROOM_COUNTS}, got "
                         f"{generator.room_counts!r}")
    return None


def random_home_spec(settings: RandomHomeSettings, rng: np.random.Generator,
                     n_rooms: int | None = None) -> dict:
    """One random layout as a scene spec dict (not yet validated).

    ``n_rooms``: rooms besides the hallway (within ``generator.n_rooms``); None draws it
    uniformly from ``rng``.
    """
    g = settings.generator
    q = g.grid

    def u(rng_range):
        return float(rng.uniform(*rng_range))

    if n_rooms is None:
        n = int(rng.integers(g.n_rooms[0], g.n_rooms[1] + 1))
    elif isinstance(n_rooms, bool) or not isinstance(n_rooms, (int, np.integer)) or \
            not g.n_rooms[0] <= n_rooms <= g.n_rooms[1]:
        raise ValueError(f"n_rooms: expected an int in generator.n_rooms {list(g.n_rooms)}, "
                         f"got {n_rooms!r}")
    else:
        n = int(n_rooms)
    k_min = max(1, math.ceil(n / 3)) if n > 1 else 1
    n_top = int(np.clip(rng.binomial(n, 0.5), k_min, max(k_min, n - k_min))) if n > 1 else 1
    sides = [("top", n_top), ("bottom", n - n_top)]
    thick = _r(u(g.wall_thickness), 0.01)
    hw = _r(u(g.hallway_width), q)
    widths = {s: [_r(u(g.room_width), q) for _ in range(k)] for s, k in sides}
    length = max(sum(w) for w in widths.values())
    rooms = []
    doors = []
    furniture = []
    room_defs = []
    for side, _ in sides:
        ws = widths[side]
        x = _r(float(rng.uniform(0.0, length - sum(ws))), q) if sum(ws) < length else 0.0
        for w in ws:
            depth = _r(u(g.room_depth), q)
            x0, x1 = x, _r(x + w, q)
            if side == "top":
                y0, y1, wall_y = hw, _r(hw + depth, q), hw
            else:
                y0, y1, wall_y = -depth, 0.0, 0.0
            room_defs.append((side, x0, x1, y0, y1, wall_y))
            x = x1
    order = rng.permutation(len(room_defs))  # names not tied to positions
    names = [f"room{int(i) + 1}" for i in np.argsort(order)]
    rooms.append({"name": "hallway",
                  "polygon": [[0.0, 0.0], [length, 0.0], [length, hw], [0.0, hw]]})
    margin = thick + 0.1
    for (_side, x0, x1, y0, y1, wall_y), name in zip(room_defs, names, strict=True):
        mats = {"wall": {"absorption": _r(u(g.wall_absorption), 0.001),
                         "scattering": _r(u(g.wall_scattering), 0.001)},
                "floor": str(rng.choice(list(g.floor_materials))),
                "ceiling": str(rng.choice(list(g.ceiling_materials)))}
        rooms.append({"name": name, "polygon": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
                      "materials": mats})
        dw = _r(u(g.door_width), 0.01)
        lo, hi = x0 + margin + dw / 2, x1 - margin - dw / 2
        cx = _r(float(rng.uniform(lo, hi)), 0.01) if hi > lo else _r((x0 + x1) / 2, 0.01)
        doors.append({"rooms": ["hallway", name], "center": [cx, wall_y], "width": dw})
        if rng.uniform() < g.furniture_prob and g.furniture_max > 0:
            boxes = []
            for _ in range(int(rng.integers(1, g.furniture_max + 1))):
                b = _place_box(rng, g, (x0, y0, x1, y1), thick, cx, dw, wall_y, boxes)
                if b is not None:
                    boxes.append(b)
                    furniture.append({"room": name, "box": list(b),
                                      "height": _r(u(g.furniture_height), 0.01)})
    sx = _r(float(rng.uniform(0.6, length - 0.6)), q)
    station = [sx, _r(hw / 2, q / 2), _r(float(rng.uniform(-np.pi, np.pi)), 0.001)]
    spec = {
        "name": "", "fs": settings.fs, "samples_per_spot": settings.samples_per_spot,
        "plan": {"kind": "polygon", "ceiling_height": _r(u(g.ceiling_height), 0.01),
                 "wall_thickness": thick, "resolution": settings.resolution,
                 "materials": {"wall": "plasterboard"}, "rooms": rooms, "doors": doors},
        "station": {"pose": station, "room": "hallway"},
        "spots": {"head_height": settings.head_height, "jitter_radius": settings.jitter_radius,
                  "head_height_range": list(settings.head_height_range),
                  "clearance": settings.clearance, "min_spacing": settings.min_spacing,
                  "n_random": g.spots_per_room, "seed": int(rng.integers(0, 2**31 - 1))},
    }
    if furniture:
        spec["plan"]["furniture"] = furniture
    for key, s in (("array", settings.array), ("speech", settings.speech),
                   ("noise", settings.noise), ("acoustics", settings.acoustics)):
        spec[key] = {k: (list(v) if isinstance(v, tuple) else v)
                     for k, v in dataclasses.asdict(s).items() if v is not None}
    return spec


def _place_box(rng, g: GeneratorSpec, room, thick, door_x, door_w, wall_y, boxes):
    """A furniture box against a random wall of the room, clear of the door's approach."""
    x0, y0, x1, y1 = room
    t = thick / 2 + 0.02
    ix0, iy0, ix1, iy1 = x0 + t, y0 + t, x1 - t, y1 - t
    for _ in range(10):
        w = _r(float(rng.uniform(*g.furniture_size)), 0.05)
        h = _r(float(rng.uniform(*g.furniture_size)), 0.05)
        if w > (ix1 - ix0) - 1.0 or h > (iy1 - iy0) - 1.0:
            continue
        wall = int(rng.integers(4))
        if wall in (0, 1):  # bottom / top wall
            bx = float(rng.uniform(ix0, ix1 - w))
            by = iy0 if wall == 0 else iy1 - h
        else:  # left / right wall
            by = float(rng.uniform(iy0, iy1 - h))
            bx = ix0 if wall == 2 else ix1 - w
        b = (_r(bx, 0.01), _r(by, 0.01), _r(bx + w, 0.01), _r(by + h, 0.01))
        b = (max(b[0], round(ix0 + 0.005, 3)), max(b[1], round(iy0 + 0.005, 3)),
             min(b[2], round(ix1 - 0.005, 3)), min(b[3], round(iy1 - 0.005, 3)))
        # keep 1.2 m in front of the door and 0.3 m beside it clear
        dx0, dx1 = door_x - door_w / 2 - 0.3, door_x + door_w / 2 + 0.3
        dy0, dy1 = (wall_y, wall_y + 1.2) if wall_y > 0 else (wall_y - 1.2, wall_y)
        if b[0] < dx1 and b[2] > dx0 and b[1] < dy1 and b[3] > dy0:
            continue
        if any(b[0] < c[2] + 0.6 and b[2] > c[0] - 0.6 and b[1] < c[3] + 0.6 and b[3] > c[1] - 0.6
               for c in boxes):
            continue
        return b
    return None


def random_home(settings: RandomHomeSettings, seed: int) -> Scene:
    """A random home: a pure function of ``(settings, seed)``.

    Args:
      settings: from :func:`load_random_homes`.
      seed: non-negative int; layouts ``0..n-1`` of a settings file are reproducible
        (the room count follows ``settings.generator.room_counts``).

    Returns:
      a validated ``Scene`` named ``"<settings.name>_<seed>"`` (``path`` = settings file,
      ``spec`` = the generated polygon-plan spec, loadable with ``scene_from_spec``).

    Raises:
      ValueError: when ``max_tries`` draws all fail validation.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected a non-negative int, got {seed!r}")
    n_rooms = home_room_count(settings.generator, seed)
    rng = np.random.default_rng(int(seed))
    last = None
    for _ in range(settings.generator.max_tries):
        spec = random_home_spec(settings, rng, n_rooms)
        spec["name"] = f"{settings.name}_{int(seed)}"
        spec["seed"] = int(seed)
        try:
            scene = _scene_from_spec(spec, path=None)
        except SceneError as e:
            last = e
            continue
        return dataclasses.replace(scene, path=Path(settings.path) if settings.path else None)
    raise ValueError(f"seed: no valid home after {settings.generator.max_tries} draws for seed "
                     f"{seed} (last error: {last})")
