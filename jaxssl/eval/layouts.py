"""Random-home layouts of a multi-layout experiment (``layouts = {...}`` in a spec).

A layout is ``jaxssl.scene.random_home(settings, seed)`` with two changes, both
deep-merged into its generated scene spec and re-validated by the scene loader
(so the bank cache keys see them):

- the spec's ``scene_overrides`` (e.g. ``acoustics.backend = "jax"``);
- ``samples_per_spot`` raised to ``ceil(min_samples / n_spots)`` (never lowered
  below the settings file's value), so every home has at least ``min_samples``
  recordings whatever its room count (2 rooms x 3 spots -> 21 per spot for 125;
  6 rooms x 3 spots -> 7 per spot). The thesis lab has ~12 per spot.

References: ``jaxssl.scene.random_homes``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

__all__ = ["layout_scene", "layout_scenes", "layout_settings", "deep_merge"]


def deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def layout_settings(settings, room_counts=None):
    """``settings`` with ``generator.room_counts`` replaced (None: unchanged)."""
    if room_counts is None or room_counts == settings.generator.room_counts:
        return settings
    from jaxssl.scene.random_homes import ROOM_COUNTS

    if room_counts not in ROOM_COUNTS:
        raise ValueError(f"room_counts: expected one of {ROOM_COUNTS}, got {room_counts!r}")
    return dataclasses.replace(settings, generator=dataclasses.replace(
        settings.generator, room_counts=room_counts))


def layout_scene(settings, seed: int, *, min_samples: int = 0, overrides=None):
    """One random home as a validated ``Scene``.

    Args:
      settings: ``jaxssl.scene.random_homes.RandomHomeSettings``.
      seed: layout seed (non-negative int).
      min_samples: raise ``samples_per_spot`` so the home has at least this many
        samples (0 = the settings' ``samples_per_spot``).
      overrides: dict deep-merged into the generated scene spec.

    Returns:
      ``Scene`` named ``<settings.name>_<seed>``, ``path`` = the settings file.
    """
    from jaxssl.scene import scene_from_spec
    from jaxssl.scene.random_homes import random_home

    if isinstance(min_samples, bool) or not isinstance(min_samples, int) or min_samples < 0:
        raise ValueError(f"min_samples: expected a non-negative int, got {min_samples!r}")
    scene = random_home(settings, seed)
    spec = copy.deepcopy(scene.spec)
    if overrides:
        spec = deep_merge(spec, overrides)
    n_spots = len(scene.spots)
    sps = max(int(spec.get("samples_per_spot", settings.samples_per_spot)),
              math.ceil(min_samples / n_spots))
    if sps == scene.samples_per_spot and not overrides:
        return scene
    spec["samples_per_spot"] = sps
    spec.pop("n_samples", None)
    out = scene_from_spec(spec, path=None)
    return dataclasses.replace(out, path=Path(settings.path) if settings.path else None)


def layout_scenes(settings_path, seeds, *, min_samples: int = 0, overrides=None,
                  room_counts=None) -> list:
    """``layout_scene`` for each seed of ``seeds`` (settings read from ``settings_path``,
    ``room_counts`` as :func:`layout_settings`)."""
    from jaxssl.scene.random_homes import load_random_homes

    settings = layout_settings(load_random_homes(settings_path), room_counts)
    return [layout_scene(settings, int(s), min_samples=min_samples, overrides=overrides)
            for s in seeds]
