"""The speaker-identification spec (TOML), validated with errors naming the file and key."""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

from jaxssl._checks import read_toml
from jaxssl.experiments.speaker_id.features import FEATURE_SETS
from jaxssl.experiments.speaker_id.models import MODELS, ModelConfig
from jaxssl.experiments.speaker_id.nets import NetConfig
from jaxssl.experiments.speaker_id.reverb import RoomConfig

__all__ = ["SpeakerIdSpec", "Task", "parse_task", "load_spec"]

_TASK = re.compile(r"^(\d+)-speaker-(clean|reverb-(-?\d+(?:\.\d+)?)dB)$")


class Task(NamedTuple):
    """``name`` = ``'<n>-speaker-clean'`` or ``'<n>-speaker-reverb-<snr>dB'``."""

    name: str
    n_speakers: int
    snr_db: float | None  # None: clean


class SpeakerIdSpec(NamedTuple):
    path: Path
    data: Path
    out: Path
    seed: int
    folds: int
    speakers: tuple | None
    two_speakers: tuple
    max_per_speaker: int | None
    max_seconds: float
    tasks: tuple
    features: tuple
    models: tuple
    upstream_split: bool
    gate_threshold: float
    model_cfg: ModelConfig
    room: RoomConfig


def parse_task(name: str, where: str) -> Task:
    """:class:`Task` from its name; ``ValueError`` naming ``where`` otherwise."""
    m = _TASK.match(str(name))
    if not m:
        raise ValueError(f"{where}: expected '<n>-speaker-clean' or '<n>-speaker-reverb-<snr>dB' "
                         f"(e.g. '6-speaker-reverb-10dB'), got {name!r}")
    snr = None if m.group(2) == "clean" else float(m.group(3))
    return Task(str(name), int(m.group(1)), snr)


_TOP = {"experiment", "description", "out", "data", "seed", "folds", "speakers", "two_speakers",
        "max_per_speaker", "max_seconds", "tasks", "features", "models", "upstream_split",
        "gate", "gmm", "svm", "dnn", "tdnn", "room"}


def _table(doc, key, fields, path):
    t = doc.get(key, {})
    if not isinstance(t, dict):
        raise ValueError(f"{path}: [{key}]: expected a table")
    bad = set(t) - set(fields)
    if bad:
        raise ValueError(f"{path}: [{key}]: unknown keys {sorted(bad)} (allowed: {sorted(fields)})")
    return t


def _num(path, key, v, kind=float, lo=None, hi=None):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (kind is int
                                                                   and not isinstance(v, int)):
        raise ValueError(f"{path}: {key}: expected {'an integer' if kind is int else 'a number'},"
                         f" got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ValueError(f"{path}: {key}: expected a value in [{lo}, {hi}], got {v!r}")
    return kind(v)


def _names(path, key, v, allowed=None):
    if not isinstance(v, list) or not v or not all(isinstance(s, str) for s in v):
        raise ValueError(f"{path}: {key}: expected a non-empty list of strings, got {v!r}")
    if allowed is not None:
        bad = [s for s in v if s not in allowed]
        if bad:
            raise ValueError(f"{path}: {key}: unknown {bad} (allowed: {list(allowed)})")
    return tuple(v)


def _net(path, key, t, base: NetConfig) -> NetConfig:
    kw = {}
    for f, kind, lo in (("width", int, 1), ("context", int, 0), ("steps", int, 1),
                        ("batch", int, 1), ("lr", float, 0.0), ("weight_decay", float, 0.0)):
        if f in t:
            kw[f] = _num(path, f"{key}.{f}", t[f], kind, lo)
    return base._replace(**kw)


def load_spec(path) -> SpeakerIdSpec:
    """Read and validate a ``speaker_id`` spec; relative ``data`` paths are from the spec's folder."""
    path = Path(path)
    doc = read_toml(path, "speaker_id spec")
    bad = set(doc) - _TOP
    if bad:
        raise ValueError(f"{path}: unknown keys {sorted(bad)} (allowed: {sorted(_TOP)})")
    if "data" not in doc or not isinstance(doc["data"], str):
        raise ValueError(f"{path}: data: expected the speaker folder root (a path string)")
    data = Path(doc["data"])
    data = data if data.is_absolute() else (path.parent / data)
    out = Path(doc.get("out", "runs/speaker_id"))
    folds = _num(path, "folds", doc.get("folds", 10), int, 2)
    speakers = doc.get("speakers")
    speakers = None if speakers is None else _names(path, "speakers", speakers)
    two = _names(path, "two_speakers", doc.get("two_speakers", ["jackson", "nicolas"]))
    if len(two) != 2:
        raise ValueError(f"{path}: two_speakers: expected 2 names, got {list(two)}")
    mps = doc.get("max_per_speaker")
    mps = None if mps is None else _num(path, "max_per_speaker", mps, int, 1)
    tasks = tuple(parse_task(t, f"{path}: tasks") for t in
                  _names(path, "tasks", doc.get("tasks", ["2-speaker-clean", "6-speaker-clean"])))
    for t in tasks:
        if t.n_speakers < 2:
            raise ValueError(f"{path}: tasks: {t.name!r} needs >= 2 speakers")
    feats = _names(path, "features", doc.get("features", list(FEATURE_SETS)), FEATURE_SETS)
    models = _names(path, "models", doc.get("models", list(MODELS)), MODELS)
    gate = _table(doc, "gate", {"threshold"}, path)
    g = _table(doc, "gmm", {"components", "iters", "kmeans", "reg_covar", "frame_step"}, path)
    s = _table(doc, "svm", {"C"}, path)
    base = ModelConfig()
    mc = ModelConfig(
        gmm_components=_num(path, "gmm.components", g.get("components", base.gmm_components),
                            int, 1),
        gmm_iters=_num(path, "gmm.iters", g.get("iters", base.gmm_iters), int, 1),
        gmm_kmeans=_num(path, "gmm.kmeans", g.get("kmeans", base.gmm_kmeans), int, 0),
        gmm_reg_covar=_num(path, "gmm.reg_covar", g.get("reg_covar", base.gmm_reg_covar),
                           float, 0.0),
        gmm_frame_step=_num(path, "gmm.frame_step", g.get("frame_step", base.gmm_frame_step),
                            int, 1),
        svm_c=_num(path, "svm.C", s.get("C", base.svm_c), float, 1e-12),
        dnn=_net(path, "dnn", _table(doc, "dnn", set(NetConfig._fields) - {"kind", "n_classes"},
                                     path), base.dnn),
        tdnn=_net(path, "tdnn", _table(doc, "tdnn", set(NetConfig._fields) - {"kind",
                                                                             "n_classes"},
                                       path), base.tdnn),
    )
    r = _table(doc, "room", set(RoomConfig._fields), path)
    rb = RoomConfig()
    room = rb._replace(**{k: (tuple(float(x) for x in v) if isinstance(v, list) else v)
                          for k, v in r.items()})
    if len(room.size) != 3 or len(room.mic) != 3:
        raise ValueError(f"{path}: room.size / room.mic: expected 3 numbers each")
    if not 0 < room.min_distance <= room.max_distance:
        raise ValueError(f"{path}: room.min_distance/max_distance: expected 0 < min <= max")
    return SpeakerIdSpec(
        path, data, out, _num(path, "seed", doc.get("seed", 0), int), folds, speakers, two, mps,
        _num(path, "max_seconds", doc.get("max_seconds", 1.0), float, 0.05), tasks, feats,
        models, bool(doc.get("upstream_split", True)),
        _num(path, "gate.threshold", gate.get("threshold", 0.9375), float, 0.0, 1.0), mc, room)
