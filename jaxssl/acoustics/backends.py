"""The acoustic backends behind one interface, chosen once by name.

A :class:`Backend` says how to *plan* a scene's RIRs (its output version and the
settings its RIRs depend on: the cache key), and how to *render* them
(``render(corners, height, wall_materials, floor_material, ceiling_material, mic_xyz,
src_xyz, *, fs, settings, ...)`` → ``[S, M, taps]``, conventions in :mod:`.pyroom`).

* ``'pyroomacoustics'``: hybrid image sources + ray tracing (:mod:`.pyroom`), one
  position per call, seeded per position, in worker processes;
* ``'jax'``: the JAX kernel (:mod:`.jax_backend`), every position of a scene in one
  batched, in-process call. Its module is loaded on first use (it brings JAX in).

References: R. Scheibler, E. Bezzam, I. Dokmanić, "Pyroomacoustics: A Python package for
audio room simulation and array processing algorithms", ICASSP 2018.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable

import numpy as np
import pyroomacoustics as pra

from jaxssl.acoustics.pyroom import render_pyroomacoustics
from jaxssl.acoustics.samples import polygon_plan
from jaxssl.acoustics.settings import JaxOptions, jax_options, settings_key

__all__ = ["Backend", "BACKENDS", "get_backend", "cache_settings", "render_polygon"]


@dataclasses.dataclass(frozen=True)
class Backend:
    """One acoustic backend.

    Attributes:
      name: the ``acoustics.backend`` value that selects it.
      batched: renders all positions of a scene in one in-process call (else one
        position per call, seeded per position, possibly in worker processes).
      version: ``scene -> str``, the version of its output (part of the cache key).
      cache_key: ``(settings, scene | None) -> dict``, the settings its RIRs depend on.
      check: ``(scene, settings) -> None``, plan-time checks and warnings.
      render: ``render_polygon``'s positional arguments plus ``fs``, ``settings``,
        ``seed``, ``rooms`` (coupled rooms of the scene, or None) and the backend's own
        options (pyroomacoustics: ``guard``, ``all_at_once``) → ``[S, M, taps]``.
    """

    name: str
    batched: bool
    version: Callable
    cache_key: Callable
    check: Callable
    render: Callable

    def plan(self, scene, settings) -> dict:
        """``{'version', 'settings'}`` of ``scene``'s RIRs (after this backend's checks)."""
        self.check(scene, settings)
        return {"version": self.version(scene), "settings": self.cache_key(settings, scene)}


# ----------------------------------------------------------------------------- pyroomacoustics

def _pra_render(corners, height, wall_materials, floor_material, ceiling_material, mic_xyz,
                src_xyz, *, fs, settings, seed=0, rooms=None, **options):
    return render_pyroomacoustics(corners, height, wall_materials, floor_material,
                                  ceiling_material, mic_xyz, src_xyz, fs=fs, settings=settings,
                                  seed=seed, **options)


def _pra_version(scene) -> str:
    return pra.__version__


def _pra_cache_key(settings, scene=None) -> dict:
    return settings_key(settings)


def _no_check(scene, settings) -> None:
    return None


# ----------------------------------------------------------------------------- jax

def _jax_module():
    """:mod:`jaxssl.acoustics.jax_backend`, loaded on first use (clear error if absent)."""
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
    return jax_backend


def _jax_render(corners, height, wall_materials, floor_material, ceiling_material, mic_xyz,
                src_xyz, *, fs, settings, seed=0, rooms=None, **options):
    if options:
        raise ValueError(f"{sorted(options)}: not options of backend 'jax' (its options are "
                         "settings keys, jaxssl.scene.JaxOptions)")
    out = _jax_module().render(corners, height, wall_materials, floor_material,
                               ceiling_material, mic_xyz, src_xyz, fs=fs, settings=settings,
                               rooms=rooms)
    return np.asarray(out, dtype=np.float32)


def _jax_version(scene) -> str:
    """The JAX kernel's output version, and whether the coupled-room tail is used."""
    return _jax_module().VERSION + ("-coupled" if polygon_plan(scene) else "")


_JAX_DEFAULTS = JaxOptions()


def _jax_cache_key(settings, scene=None) -> dict:
    """:func:`settings_key` plus the tail decay model and ``jax_diffraction``; the other
    options only when not at their defaults, and for polygon plans the coupled tail's
    revision (2: direction-resolved rooms for 'directional'), so that every key from before
    an option existed stays as it was."""
    out = settings_key(settings)
    opts = jax_options(settings)
    out.update(jax_decay=opts.decay.value, jax_diffraction=opts.diffraction)
    if opts.pra_hybrid:
        out["jax_pra_hybrid"] = True
    if opts.door_coupling and (scene is None or polygon_plan(scene)):
        out["jax_door_coupling"] = True  # only when on and it can act
    if opts.tail_coherence != _JAX_DEFAULTS.tail_coherence:
        out["jax_tail_coherence"] = opts.tail_coherence.value
    if scene is not None and polygon_plan(scene):
        out["coupled_tail"] = 2
    return out


def _jax_check(scene, settings) -> None:
    if jax_options(settings).door_coupling and not polygon_plan(scene):
        warnings.warn(f"{scene.path}: acoustics.jax_door_coupling has no effect here: the "
                      "JAX backend models this scene as one acoustic volume (no coupled "
                      "rooms, no doors)", stacklevel=4)


#: The registered backends by name.
BACKENDS = {
    "pyroomacoustics": Backend("pyroomacoustics", False, _pra_version, _pra_cache_key,
                               _no_check, _pra_render),
    "jax": Backend("jax", True, _jax_version, _jax_cache_key, _jax_check, _jax_render),
}


def get_backend(name) -> Backend:
    """The :class:`Backend` called ``name`` (a :class:`Backend` is returned as is)."""
    if isinstance(name, Backend):
        return name
    if name not in BACKENDS:
        raise ValueError(f"backend: expected one of {list(BACKENDS)}, got {name!r}")
    return BACKENDS[name]


def cache_settings(settings, backend="pyroomacoustics", scene=None) -> dict:
    """The settings the RIRs of ``backend`` depend on (its part of the RIR cache key), for
    ``scene`` (None: without the plan-dependent parts)."""
    return get_backend(backend).cache_key(settings, scene)


def render_polygon(corners, height, wall_materials, floor_material, ceiling_material,
                   mic_xyz, src_xyz, *, fs, settings=None, backend="pyroomacoustics",
                   seed=0, **kwargs):
    """RIRs from each source to each mic in an extruded polygon room, by any backend.

    Args:
      corners: ``[k, 2]`` metres, the floor polygon (either orientation; simple, possibly
        non-convex). Edge ``i`` joins corner ``i`` and ``i + 1``.
      height: ceiling height (m).
      wall_materials: ``k`` materials, one per edge (see :func:`.pyroom.to_pra_material`).
      floor_material, ceiling_material: materials of floor and ceiling.
      mic_xyz: ``[M, 3]``; src_xyz: ``[S, 3]`` metres.
      fs: sample rate (Hz).
      settings: an ``AcousticsSpec`` or dict (missing fields: :data:`.settings.DEFAULTS`).
      backend: a name in :data:`BACKENDS` (``'pyroomacoustics'`` or ``'jax'``).
      seed: pyroomacoustics' random seed (ray tracing, tail noise); the JAX tail's key
        comes from ``settings.draw``.
      kwargs: the backend's own options (pyroomacoustics: ``guard``, ``all_at_once`` of
        :func:`.pyroom.render_pyroomacoustics`; the JAX backend has none).

    Returns:
      ``[S, M, taps]`` float32 (conventions and length policy in :mod:`.pyroom`).
    """
    be = get_backend(backend)
    return be.render(corners, height, wall_materials, floor_material, ceiling_material,
                     mic_xyz, src_xyz, fs=fs, settings=settings, seed=seed, **kwargs)
