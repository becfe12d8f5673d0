"""Acoustic backends: room impulse responses of a scene's plan.

``render_polygon`` is the plan-independent low level (a polygon, materials,
mics, sources → ``[S, M, taps]``); ``render_rirs`` renders every sample
position of a scene in parallel processes with an on-disk cache.

Backends: ``'pyroomacoustics'`` (hybrid image sources + ray tracing, in
:mod:`.pyroom`) and ``'jax'`` (:mod:`.jax_backend`, same arguments).
"""

from __future__ import annotations

from jaxssl.acoustics.pyroom import (
    DEFAULTS,
    RIR_DELAY_SAMPLES,
    get_setting,
    render_polygon,
    to_pra_material,
)
from jaxssl.acoustics.rirs import RirBank, render_rirs, sample_positions

__all__ = [
    "DEFAULTS",
    "RIR_DELAY_SAMPLES",
    "RirBank",
    "get_setting",
    "render_polygon",
    "render_rirs",
    "sample_positions",
    "to_pra_material",
]


def _dispatch_jax(corners, height, wall_materials, floor_material, ceiling_material, mic_xyz,
                  src_xyz, *, fs, settings, **kwargs):
    """Call ``jax_backend.render`` with ``render_polygon``'s arguments (clear error if absent).

    ``kwargs`` go to ``render`` (e.g. ``rooms=jax_rooms.rooms_of_scene(scene)`` for the
    coupled-room tail)."""
    try:
        from jaxssl.acoustics import jax_backend
    except ImportError as e:
        if e.name in ("jaxssl.acoustics.jax_backend", None):
            raise ValueError(
                "backend: 'jax' needs jaxssl.acoustics.jax_backend, which is not "
                "installed in this build; use backend='pyroomacoustics'"
            ) from e
        raise
    if not hasattr(jax_backend, "render"):
        raise ValueError("backend: jaxssl.acoustics.jax_backend has no render() function")
    import numpy as np

    out = jax_backend.render(corners, height, wall_materials, floor_material, ceiling_material,
                             mic_xyz, src_xyz, fs=fs, settings=settings, **kwargs)
    return np.asarray(out, dtype=np.float32)
