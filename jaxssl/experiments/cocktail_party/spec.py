"""The cocktail-party spec: a TOML file, validated once into a frozen :class:`Spec`.

Every key has a default; an unknown key, a wrong type or a bad value raises
``ValueError("FILE: key 'section.key': reason")``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from jaxssl.experiments.cocktail_party.render import BACKENDS
from jaxssl.experiments.cocktail_party.scene import ARRAYS

__all__ = ["Spec", "load_spec", "DEFAULTS", "SPEAKERS"]

#: The Free Spoken Digit Dataset's six speakers.
SPEAKERS = ("george", "jackson", "lucas", "nicolas", "theo", "yweweler")

#: section -> key -> default (the type of the default is the expected type).
DEFAULTS: dict[str, dict] = {
    "": {"experiment": "cocktail_party", "name": "cocktail_party", "out": "results",
         "seed": 0, "episodes": 64, "batch": 16, "description": ""},
    "room": {"size": [10.5, 10.5, 3.0], "rt60_s": 0.6, "rir_len_s": 0.3, "backend": "jax",
             "ism_order": 2},
    "sources": {"n_talkers": 3, "talker_spl_db": 60.0, "tv_spl_db": 55.0,
                "sensor_noise_spl_db": 25.0, "speakers": list(SPEAKERS),
                "keyword_digit": 7, "keyword_speaker": "", "speakers_dir": "",
                "tv_clips_dir": "", "min_separation_m": 1.2, "wall_margin_m": 0.75,
                "talker_height_m": 1.2},
    "array": {"kind": "uca16", "height_m": 1.0},
    "doa": {"nfft": 512, "hop": 256, "f_lo_hz": 300.0, "f_hi_hz": 2800.0, "max_sources": 3,
            "grid_deg": 10.0, "t_r": 16, "window_hop": 8, "threshold": 1.2,
            "recording_s": 1.0, "lead_in_s": 0.25},
    "voice": {"train_indices": [10, 50], "scene_indices": [0, 10], "n_components": 16,
              "n_iter": 30, "identity": "registered"},
    "vision": {"fov_deg": 60.0, "p_max": 0.95, "max_yaw_deg": 90.0, "full_range_m": 3.0,
               "max_range_m": 8.0, "false_accept": 0.02},
    "motion": {"speed_mps": 0.5, "dt_s": 0.25, "turn_rate_rps": 1.5, "stop_distance_m": 1.0,
               "w_target": 1.0, "w_interferer": 0.5, "replan_m": 1.0, "max_steps": 96,
               "wall_clearance_m": 0.4, "person_clearance_m": 0.6, "blind_travel_m": 2.0},
    "metrics": {"success_radius_m": 1.5, "bootstrap": 2000},
}


@dataclasses.dataclass(frozen=True)
class Spec:
    """A validated spec: ``path`` plus one dict per section (``top``, ``room``, ...)."""

    path: Path
    top: dict
    room: dict
    sources: dict
    array: dict
    doa: dict
    voice: dict
    vision: dict
    motion: dict
    metrics: dict

    def resolve(self, p: str) -> Path:
        """A path of the spec, relative to the spec's folder."""
        q = Path(p)
        return q if q.is_absolute() else (self.path.parent / q)


def _typed(path, key, value, default):
    where = f"{path}: key {key!r}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true/false, got {value!r}")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ValueError(f"{where}: expected a finite number, got {value!r}")
        value = float(value)
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
    elif isinstance(default, list):
        if not isinstance(value, list) or not value:
            raise ValueError(f"{where}: expected a non-empty list, got {value!r}")
        kind = type(default[0])
        for v in value:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) \
                if kind is float else isinstance(v, kind) and not isinstance(v, bool)
            if not ok:
                raise ValueError(f"{where}: expected a list of {kind.__name__}, got {value!r}")
        value = [kind(v) for v in value]
    return value


def _check(path, cond, key, why):
    if not cond:
        raise ValueError(f"{path}: key {key!r}: {why}")


def load_spec(path, overrides: dict | None = None) -> Spec:
    """Read and validate a cocktail-party spec; ``overrides`` ``{"section.key": value}``."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except OSError as e:
        raise ValueError(f"{path}: cannot read the spec ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not a valid TOML file ({e})") from None
    out = {}
    for sec, keys in DEFAULTS.items():
        given = doc if sec == "" else doc.get(sec, {})
        if sec and not isinstance(given, dict):
            raise ValueError(f"{path}: key {sec!r}: expected a table")
        vals = {}
        for k, d in keys.items():
            full = k if sec == "" else f"{sec}.{k}"
            v = (overrides or {}).get(full, given.get(k, d))
            vals[k] = _typed(path, full, v, d)
        unknown = set(given) - set(keys) - (set(DEFAULTS) if sec == "" else set())
        if unknown:
            name = sorted(unknown)[0]
            raise ValueError(f"{path}: key {name if sec == '' else sec + '.' + name!r}: "
                             f"unknown key (allowed: {sorted(keys)})")
        out[sec or "top"] = vals
    _validate(path, out)
    return Spec(path=path, **out)


def _validate(path, s):
    t, r, so, a, d = s["top"], s["room"], s["sources"], s["array"], s["doa"]
    vo, vi, m, me = s["voice"], s["vision"], s["motion"], s["metrics"]
    c = lambda cond, key, why: _check(path, cond, key, why)  # noqa: E731
    c(t["experiment"] == "cocktail_party", "experiment", "must be 'cocktail_party'")
    c(t["episodes"] >= 1, "episodes", f"must be >= 1, got {t['episodes']}")
    c(t["batch"] >= 1, "batch", f"must be >= 1, got {t['batch']}")
    c(len(r["size"]) == 3 and min(r["size"]) > 0, "room.size",
      f"expected 3 positive lengths [Lx, Ly, Lz] in m, got {r['size']}")
    c(r["rt60_s"] > 0, "room.rt60_s", f"must be > 0, got {r['rt60_s']}")
    c(r["rir_len_s"] > 0.01, "room.rir_len_s", f"must be > 0.01 s, got {r['rir_len_s']}")
    c(r["backend"] in BACKENDS, "room.backend",
      f"expected one of {list(BACKENDS)}, got {r['backend']!r}")
    c(0 <= r["ism_order"] <= 6, "room.ism_order", f"expected 0..6, got {r['ism_order']}")
    c(a["kind"] in ARRAYS, "array.kind", f"expected one of {sorted(ARRAYS)}, got {a['kind']!r}")
    n_mics = {"ps_eye": 4, "uca16": 16}[a["kind"]]
    c(0 < a["height_m"] < r["size"][2], "array.height_m", "must be inside the room")
    c(0 < so["talker_height_m"] < r["size"][2], "sources.talker_height_m",
      "must be inside the room")
    for k in ("talker_spl_db", "tv_spl_db", "sensor_noise_spl_db"):
        c(so[k] >= 0, f"sources.{k}", f"must be a level >= 0 dB SPL, got {so[k]}")
    bad = [x for x in so["speakers"] if x not in SPEAKERS]
    c(not bad, "sources.speakers", f"unknown speakers {bad}; the data has {list(SPEAKERS)}")
    c(len(set(so["speakers"])) == len(so["speakers"]), "sources.speakers", "repeated names")
    c(2 <= so["n_talkers"] <= len(so["speakers"]), "sources.n_talkers",
      f"expected 2..{len(so['speakers'])} (the number of speakers), got {so['n_talkers']}")
    c(so["n_talkers"] <= n_mics - 1, "sources.n_talkers",
      f"{so['n_talkers']} talkers need a {so['n_talkers']}-dimensional signal subspace; the "
      f"{a['kind']} array ({n_mics} mics) resolves at most {n_mics - 1} sources")
    c(so["keyword_speaker"] in ("",) + tuple(so["speakers"]), "sources.keyword_speaker",
      f"expected '' (random) or one of sources.speakers {so['speakers']}, "
      f"got {so['keyword_speaker']!r}")
    c(0 <= so["keyword_digit"] <= 9, "sources.keyword_digit",
      f"expected a digit 0..9, got {so['keyword_digit']}")
    c(so["min_separation_m"] > 0 and so["wall_margin_m"] > 0, "sources.min_separation_m",
      "distances must be > 0")
    c(d["nfft"] >= 16 and d["nfft"] % 2 == 0, "doa.nfft", f"expected an even >= 16, got {d['nfft']}")
    c(0 < d["hop"] <= d["nfft"], "doa.hop", f"expected 1..nfft, got {d['hop']}")
    c(0 <= d["f_lo_hz"] < d["f_hi_hz"] <= 8000, "doa.f_lo_hz",
      f"expected 0 <= f_lo < f_hi <= fs/2, got {d['f_lo_hz']}, {d['f_hi_hz']}")
    c(1 <= d["max_sources"] <= n_mics - 1, "doa.max_sources",
      f"expected 1..{n_mics - 1} for the {a['kind']} array, got {d['max_sources']}")
    c(0 < d["grid_deg"] <= 45, "doa.grid_deg", f"expected (0, 45], got {d['grid_deg']}")
    c(d["threshold"] > 0, "doa.threshold", f"must be > 0, got {d['threshold']}")
    c(0 < d["lead_in_s"] < d["recording_s"], "doa.lead_in_s", "must be in (0, recording_s)")
    talk_frames = int((d["recording_s"] - d["lead_in_s"]) * 16000) // d["hop"]
    c(1 <= d["t_r"] <= talk_frames - 1, "doa.t_r",
      f"expected 1..{talk_frames - 1} frames (the talk part of a recording), got {d['t_r']}")
    c(d["window_hop"] >= 1, "doa.window_hop", "must be >= 1")
    c(int(d["lead_in_s"] * 16000) // d["hop"] >= 4, "doa.lead_in_s",
      "too short: GSVD needs at least 4 noise-only frames")
    for k in ("train_indices", "scene_indices"):
        v = vo[k]
        c(len(v) == 2 and 0 <= v[0] < v[1] <= 50, f"voice.{k}",
          f"expected [first, stop) utterance indices within 0..50, got {v}")
    c(vo["train_indices"][1] <= vo["scene_indices"][0]
      or vo["scene_indices"][1] <= vo["train_indices"][0], "voice.scene_indices",
      "must not overlap voice.train_indices (the GMMs would hear their training words)")
    c(vo["identity"] in ("registered", "keyword"), "voice.identity",
      f"expected 'registered' or 'keyword', got {vo['identity']!r}")
    c(vo["n_components"] >= 1 and vo["n_iter"] >= 1, "voice.n_components", "must be >= 1")
    c(0 < vi["fov_deg"] < 360, "vision.fov_deg", f"expected (0, 360), got {vi['fov_deg']}")
    for k in ("p_max", "false_accept"):
        c(0 <= vi[k] <= 1, f"vision.{k}", f"expected a probability, got {vi[k]}")
    c(0 < vi["full_range_m"] < vi["max_range_m"], "vision.full_range_m",
      "expected 0 < full_range_m < max_range_m")
    for k in ("speed_mps", "dt_s", "turn_rate_rps", "stop_distance_m", "replan_m"):
        c(m[k] > 0, f"motion.{k}", f"must be > 0, got {m[k]}")
    for k in ("w_target", "w_interferer", "wall_clearance_m", "person_clearance_m",
              "blind_travel_m"):
        c(m[k] >= 0, f"motion.{k}", f"must be >= 0, got {m[k]}")
    c(m["w_target"] > 0, "motion.w_target", "must be > 0")
    c(m["max_steps"] >= 1, "motion.max_steps", "must be >= 1")
    c(me["success_radius_m"] > 0, "metrics.success_radius_m", "must be > 0")
    c(me["bootstrap"] >= 100, "metrics.bootstrap", "must be >= 100")
