"""The acoustic settings a renderer reads, each read and checked in one place.

A renderer takes ``settings`` as an :class:`jaxssl.scene.AcousticsSpec` (a scene's
``[acoustics]`` table, validated when the scene is loaded), a plain dict, or ``None``:

* the simulation fields (``ism_order``, ``ray_tracing``, ``rir_max_len_s``, ...) through
  :func:`get_setting`, with the defaults :data:`DEFAULTS` for absent fields;
* the JAX backend's options as one typed :class:`jaxssl.scene.JaxOptions`
  (:func:`jax_options`; an Enum for the decay model, defaults in that class only);
* the acoustic draw through :func:`acoustic_draw`.

:func:`settings_key` is the part of the RIR cache key every backend shares.
"""

from __future__ import annotations

import numpy as np

from jaxssl.scene.spec import DecayModel, JaxOptions, TailCoherence

__all__ = ["DEFAULTS", "DRAW_STRIDE", "get_setting", "jax_options", "acoustic_draw",
           "tail_decay", "pra_hybrid", "door_coupling", "tail_coherence", "settings_key",
           "JaxOptions", "DecayModel", "TailCoherence"]

#: Simulator settings used when ``settings`` lacks a field.
DEFAULTS = {
    "ism_order": 3,
    "ray_tracing": True,
    "n_rays": 2000,
    "receiver_radius": 0.5,
    "air_absorption": True,
    "rir_max_len_s": 0.25,
    "hist_bin_size": 0.004,
    "energy_thres": 1e-7,
}

#: Seed offset between acoustic draws (``settings.draw``) of the pyroomacoustics renders.
DRAW_STRIDE = 100003


def _value(settings, name):
    if settings is None:
        return None
    return settings.get(name) if isinstance(settings, dict) else getattr(settings, name, None)


def get_setting(settings, name):
    """Field ``name`` of an ``AcousticsSpec``-like object or dict, else :data:`DEFAULTS`."""
    v = _value(settings, name)
    return DEFAULTS[name] if v is None else v


def jax_options(settings) -> JaxOptions:
    """The JAX backend's options of ``settings`` (absent keys: the defaults), checked once;
    errors name ``settings.<key>`` (an ``AcousticsSpec`` was checked at load)."""
    return JaxOptions.from_settings(settings, "settings")


def tail_decay(settings) -> DecayModel:
    """``settings.jax_decay`` (absent: ``'directional'``), checked."""
    return jax_options(settings).decay


def pra_hybrid(settings) -> bool:
    """``settings.jax_pra_hybrid`` (absent = off), checked."""
    return jax_options(settings).pra_hybrid


def door_coupling(settings) -> bool:
    """``settings.jax_door_coupling`` (absent = off), checked."""
    return jax_options(settings).door_coupling


def tail_coherence(settings) -> TailCoherence:
    """``settings.jax_tail_coherence`` (absent = ``'diffuse'``), checked."""
    return jax_options(settings).tail_coherence


def acoustic_draw(settings) -> int:
    """``settings.draw`` (absent = 0), checked: the acoustic realisation. Draw ``d`` seeds
    pyroomacoustics with ``seed + d * DRAW_STRIDE`` and the JAX tail noise with
    ``PRNGKey(d)``; the geometry, sources, speech and noise stay the same."""
    v = _value(settings, "draw")
    if v is None:
        return 0
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise ValueError(f"settings.draw: expected an integer >= 0, got {v!r}")
    return int(v)


def settings_key(settings) -> dict:
    """The simulator settings every backend's RIRs depend on: the :data:`DEFAULTS` fields,
    and ``draw`` when not 0 (so every earlier cache key stays as it was)."""
    out = {k: get_setting(settings, k) for k in DEFAULTS}
    if acoustic_draw(settings):
        out["draw"] = acoustic_draw(settings)
    return out
