"""A scene back to a fully explicit spec dict, and spec dicts to TOML text."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxssl.scene.plan import FloorPlan
from jaxssl.scene.spec import Material, RoomMaterials

if TYPE_CHECKING:
    from jaxssl.scene.scene import Scene

__all__ = ["plan_to_spec", "scene_to_spec", "dumps_toml"]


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
