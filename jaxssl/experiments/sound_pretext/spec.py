"""The ``sound_pretext`` spec (TOML): parsing and validation with errors naming file and key.

Layout (every key optional; defaults in :data:`DEFAULTS`)::

    experiment = "sound_pretext"
    out = "evals/results/sound_pretext"
    seed = 0            # simulation seed
    seeds = 5           # training seeds (vmapped)
    [camera]  width, height (px, multiples of 16, >= 32), hfov_deg,
              backgrounds = "procedural" or a folder of PNG/JPEG photographs for the
              wall patches (relative to the spec's folder)
    [data]    fps, train_sessions, frames_per_session, test_sessions, test_frames,
              split = [T_u, T_l, V] fractions (sum 1)
    [rooms.train], [rooms.test]   size = [x, y, z] m, absorption = [walls, floor, ceiling]
    [audio]   ism_order, late_order, drone_db, room_db, ego_db
    [train]   steps, batch, lr, lam, width, label_fractions (each in (0, 1]), arms
    [full]    the same tables again: overrides applied by ``--full``
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import NamedTuple

from jaxssl.experiments.sound_pretext import audio as au
from jaxssl.experiments.sound_pretext import flight as fl
from jaxssl.experiments.sound_pretext.dataset import IMAGE_SUFFIXES, RoomSpec, SimConfig
from jaxssl.experiments.sound_pretext.models import MIN_SIZE
from jaxssl.experiments.sound_pretext.train import TrainConfig, arm_names

__all__ = ["Spec", "DEFAULTS", "load_spec", "SpecError"]

DEFAULTS: dict = {
    "out": "evals/results/sound_pretext",
    "seed": 0,
    "seeds": 5,
    "camera": {"width": 128, "height": 80, "hfov_deg": 90.0, "backgrounds": "procedural"},
    "data": {"fps": 10.0, "train_sessions": 6, "frames_per_session": 300, "test_sessions": 1,
             "test_frames": 400, "split": [0.7, 0.1, 0.2]},
    "rooms": {"train": {"size": [9.0, 7.0, 3.0], "absorption": [0.15, 0.10, 0.40]},
              "test": {"size": [7.0, 6.0, 2.8], "absorption": [0.25, 0.05, 0.30]}},
    "audio": {"ism_order": 3, "late_order": 12, "drone_db": 68.0, "room_db": 40.0,
              "ego_db": 52.0},
    "train": {"steps": 400, "batch": 16, "lr": 1e-3, "lam": 1.0, "width": 0.25,
              "label_fractions": [0.6, 0.3, 0.1], "arms": "all"},
    "full": {},
}


class SpecError(ValueError):
    """A spec value is missing, unknown or out of range (the message names file and key)."""


class Spec(NamedTuple):
    """A validated spec: simulation, training, arms, seeds, output folder."""
    path: Path
    sim: SimConfig
    train: TrainConfig
    arms: tuple
    label_fractions: tuple
    seeds: int
    out: Path


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _check_keys(path, table: dict, allowed: dict, where: str):
    for k in table:
        if k not in allowed:
            raise SpecError(f"{path}: {where}{k}: unknown key; expected one of {sorted(allowed)}")


def _num(path, key, v, *, lo=None, hi=None, integer=False, lo_open=False):
    ok = isinstance(v, int) if integer else isinstance(v, int | float)
    if isinstance(v, bool) or not ok:
        raise SpecError(f"{path}: {key}: expected {'an integer' if integer else 'a number'}, "
                        f"got {v!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise SpecError(f"{path}: {key}: expected {'>' if lo_open else '>='} {lo}, got {v!r}")
    if hi is not None and v > hi:
        raise SpecError(f"{path}: {key}: expected <= {hi}, got {v!r}")
    return v


def _vec(path, key, v, n, lo=None, hi=None):
    if not isinstance(v, list) or len(v) != n:
        raise SpecError(f"{path}: {key}: expected a list of {n} numbers, got {v!r}")
    return tuple(float(_num(path, f"{key}[{i}]", x, lo=lo, hi=hi)) for i, x in enumerate(v))


def _backgrounds(path: Path, value) -> str:
    """'' for procedural patches, else the resolved folder of photographs."""
    if value == "procedural":
        return ""
    if not isinstance(value, str) or not value:
        raise SpecError(f"{path}: camera.backgrounds: expected \"procedural\" or a folder path, "
                        f"got {value!r}")
    folder = Path(value) if Path(value).is_absolute() else path.parent / value
    if not folder.is_dir():
        raise SpecError(f"{path}: camera.backgrounds: no such folder {folder}")
    if not any(p.suffix.lower() in IMAGE_SUFFIXES for p in folder.iterdir()):
        raise SpecError(f"{path}: camera.backgrounds: {folder} holds no PNG/JPEG image")
    return str(folder.resolve())


def _room(path, key, t) -> RoomSpec:
    _check_keys(path, t, DEFAULTS["rooms"]["train"], f"{key}.")
    size = _vec(path, f"{key}.size", t["size"], 3, lo=2.0, hi=50.0)
    absorption = _vec(path, f"{key}.absorption", t["absorption"], 3, lo=0.0, hi=0.99)
    return RoomSpec(size=size, absorption=absorption)


def _parse(path: Path, doc: dict, full: bool) -> Spec:
    top = {k: v for k, v in doc.items() if k != "experiment"}
    _check_keys(path, top, DEFAULTS, "")
    for k in ("camera", "data", "rooms", "audio", "train", "full"):
        if k in top and not isinstance(top[k], dict):
            raise SpecError(f"{path}: {k}: expected a table, got {top[k]!r}")
        _check_keys(path, top.get(k, {}), DEFAULTS[k] if k != "full" else DEFAULTS, f"{k}.")
    cfg = _merge(DEFAULTS, top)
    if full:
        cfg = _merge(cfg, cfg["full"])
    cam, data, aud, tr = cfg["camera"], cfg["data"], cfg["audio"], cfg["train"]
    w = _num(path, "camera.width", cam["width"], lo=MIN_SIZE, integer=True)
    h = _num(path, "camera.height", cam["height"], lo=MIN_SIZE, integer=True)
    for key, v in (("camera.width", w), ("camera.height", h)):
        if v % 16:
            raise SpecError(f"{path}: {key}: the network needs a multiple of 16 px "
                            f"(its decoder upsamples by 16; its encoder takes >= {MIN_SIZE}), "
                            f"got {v}")
    hfov = _num(path, "camera.hfov_deg", cam["hfov_deg"], lo=10.0, hi=170.0)
    backgrounds = _backgrounds(path, cam["backgrounds"])
    split = _vec(path, "data.split", data["split"], 3, lo=0.0, hi=1.0)
    if abs(sum(split) - 1.0) > 1e-6 or split[0] <= 0 or split[1] <= 0:
        raise SpecError(f"{path}: data.split: expected [T_u, T_l, V] fractions with T_u, T_l > 0 "
                        f"summing to 1, got {list(split)}")
    fracs = tr["label_fractions"]
    if not isinstance(fracs, list) or not fracs:
        raise SpecError(f"{path}: train.label_fractions: expected a list of fractions in (0, 1], "
                        f"got {fracs!r}")
    for i, f in enumerate(fracs):
        _num(path, f"train.label_fractions[{i}]", f, lo=0.0, hi=1.0, lo_open=True)
    known = arm_names(fracs)
    arms = tr["arms"]
    if arms == "all":
        arms = list(known)
    if not isinstance(arms, list) or not arms or any(a not in known for a in arms):
        raise SpecError(f"{path}: train.arms: expected \"all\" or a list of {list(known)}, "
                        f"got {tr['arms']!r}")
    n_frames = _num(path, "data.frames_per_session", data["frames_per_session"], lo=10,
                    integer=True)
    if int(round(split[1] * n_frames * min(fracs))) < 1:
        raise SpecError(f"{path}: data.frames_per_session: {n_frames} frames leave no labelled "
                        f"frame at label fraction {min(fracs)}")
    ism = _num(path, "audio.ism_order", aud["ism_order"], lo=0, hi=8, integer=True)
    late = _num(path, "audio.late_order", aud["late_order"], lo=ism, hi=24, integer=True)
    ap = au.AudioParams(ism_order=ism, late_order=late,
                        drone_db=float(_num(path, "audio.drone_db", aud["drone_db"])),
                        room_db=float(_num(path, "audio.room_db", aud["room_db"])),
                        ego_db=float(_num(path, "audio.ego_db", aud["ego_db"])))
    rooms = cfg["rooms"]
    _check_keys(path, rooms, DEFAULTS["rooms"], "rooms.")
    sim = SimConfig(
        seed=_num(path, "seed", cfg["seed"], lo=0, integer=True), width=w, height=h,
        hfov_deg=float(hfov), fps=float(_num(path, "data.fps", data["fps"], lo=0.1, hi=120)),
        train_sessions=_num(path, "data.train_sessions", data["train_sessions"], lo=1,
                            integer=True),
        frames_per_session=n_frames,
        test_sessions=_num(path, "data.test_sessions", data["test_sessions"], lo=1, integer=True),
        test_frames=_num(path, "data.test_frames", data["test_frames"], lo=10, integer=True),
        split=split, train_room=_room(path, "rooms.train", rooms["train"]),
        test_room=_room(path, "rooms.test", rooms["test"]), audio=ap, flight=fl.FlightParams(),
        backgrounds=backgrounds)
    train = TrainConfig(
        steps=_num(path, "train.steps", tr["steps"], lo=2, integer=True),
        batch=_num(path, "train.batch", tr["batch"], lo=2, integer=True),
        lr=float(_num(path, "train.lr", tr["lr"], lo=0.0, lo_open=True)),
        lam=float(_num(path, "train.lam", tr["lam"], lo=0.0)),
        width=float(_num(path, "train.width", tr["width"], lo=0.05, hi=4.0)),
        chunk=max(d for d in range(1, 51) if int(tr["steps"]) % d == 0))
    seeds = _num(path, "seeds", cfg["seeds"], lo=1, integer=True)
    return Spec(path=path, sim=sim, train=train, arms=tuple(arms),
                label_fractions=tuple(float(f) for f in fracs), seeds=seeds,
                out=Path(cfg["out"]))


def load_spec(path, *, full: bool = False) -> Spec:
    """Read and validate a spec file (``full``: apply its ``[full]`` overrides).

    Raises:
      SpecError: naming the file and the key (missing file, bad TOML, unknown key, a
        value of the wrong type or out of range).
    """
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"{path}: no such spec file")
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{path}: not a valid TOML file ({e})") from None
    return _parse(path, doc, full)
