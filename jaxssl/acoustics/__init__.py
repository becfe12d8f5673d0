"""Acoustics: room impulse responses of a scene's plan, by a registered backend.

``render_polygon`` is the plan-independent low level (a polygon, materials, mics,
sources → ``[S, M, taps]``); ``render_rirs`` renders every sample position of a scene
(in parallel processes or one batched call) with an on-disk cache; ``render_layouts``
renders many layouts with the JAX kernel in one compiled call per wall count.

Backends (:mod:`.backends`, one interface: plan, render, cache key):
``'pyroomacoustics'`` (hybrid image sources + ray tracing, :mod:`.pyroom`) and ``'jax'``
(:mod:`.jax_backend`: jittable, vmappable, differentiable). Settings are read in
:mod:`.settings`; the JAX options are one typed :class:`JaxOptions`.
"""

from __future__ import annotations

from jaxssl.acoustics.backends import BACKENDS, Backend, get_backend, render_polygon
from jaxssl.acoustics.pyroom import RIR_DELAY_SAMPLES, render_pyroomacoustics, to_pra_material
from jaxssl.acoustics.rirs import RirBank, render_rirs, rir_plan
from jaxssl.acoustics.samples import sample_keys, sample_positions, sample_rng, scene_geometry
from jaxssl.acoustics.settings import (
    DEFAULTS,
    DecayModel,
    JaxOptions,
    TailCoherence,
    get_setting,
    jax_options,
)

__all__ = [
    "BACKENDS",
    "Backend",
    "DEFAULTS",
    "DecayModel",
    "JaxOptions",
    "RIR_DELAY_SAMPLES",
    "RirBank",
    "TailCoherence",
    "get_backend",
    "get_setting",
    "jax_options",
    "render_layouts",
    "render_polygon",
    "render_pyroomacoustics",
    "render_rirs",
    "rir_plan",
    "sample_keys",
    "sample_positions",
    "sample_rng",
    "scene_geometry",
    "to_pra_material",
]


def __getattr__(name):
    """``render_layouts`` (:mod:`.jax_driver`) is loaded on first use: it brings JAX in."""
    if name == "render_layouts":
        from jaxssl.acoustics.jax_driver import render_layouts

        return render_layouts
    raise AttributeError(f"module 'jaxssl.acoustics' has no attribute {name!r}")
