"""The RIR bank of a scene: every sample position rendered, in parallel, cached.

Sample ``n`` (spot ``n // samples_per_spot`` in spot order) has the key
``jax.random.fold_in(jax.random.PRNGKey(scene.seed), n)`` (``uint32 [2]``).
Host-side draws for the sample (position jitter, speech clip, level, noise)
come from ``numpy.random.default_rng([k0, k1, tag])`` with one ``tag`` per
consumer (:data:`TAG_POSITION`, ...), so they are independent streams and
the same key always gives the same sample.

Each position's RIRs are one cache entry
``<cache>/rirs/<hash>.npz``, ``hash = cache.hash_key(polygon, materials,
height, mic positions, the position, fs, simulator settings, backend,
pyroomacoustics version, guard, seed)``: a killed run keeps the positions
that were written (atomic rename) and the next run renders only the rest.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import functools
import multiprocessing as mp
import os
import time
from typing import NamedTuple

import numpy as np

from jaxssl import cache

__all__ = ["RirBank", "render_rirs", "rir_plan", "sample_positions", "sample_keys", "sample_rng",
           "scene_geometry", "TAG_POSITION", "TAG_SPEECH", "TAG_NOISE", "TAG_RT"]

TAG_POSITION, TAG_SPEECH, TAG_NOISE, TAG_RT = 1, 2, 3, 4

#: Minimum distance (m) of a jittered source from any wall of the polygon.
WALL_MARGIN = 0.15


class RirBank(NamedTuple):
    """RIRs of every sample position of a scene.

    Attributes:
      rirs: ``[n_positions, n_mics, n_taps]`` float32 (conventions in :mod:`.pyroom`).
      fs: sample rate (Hz).
      positions: ``[n_positions, 3]`` metres, the rendered source positions.
      spot: ``[n_positions]`` int32 spot index.
      room: ``[n_positions]`` int32 candidate-room label (0..R-1).
      meta: dict (backend, settings, cache keys, render seconds, n_rendered).
    """

    rirs: np.ndarray
    fs: int
    positions: np.ndarray
    spot: np.ndarray
    room: np.ndarray
    meta: dict


def sample_keys(seed: int, n: int) -> np.ndarray:
    """``uint32 [n, 2]``: ``fold_in(PRNGKey(seed), i)`` for ``i < n``."""
    import jax

    base = jax.random.PRNGKey(int(seed))
    return np.asarray(_fold_in_many()(base, np.arange(n, dtype=np.uint32)), dtype=np.uint32)


@functools.lru_cache(maxsize=1)
def _fold_in_many():
    """Jitted ``vmap(fold_in)`` (integer ops: the same keys as the eager call, without its
    per-call tracing; one compile per key count)."""
    import jax

    return jax.jit(jax.vmap(jax.random.fold_in, in_axes=(None, 0)))


def sample_rng(key, tag: int) -> np.random.Generator:
    """The NumPy generator of sample ``key`` (``uint32 [2]``) for consumer ``tag``."""
    k = np.asarray(key, dtype=np.uint32).ravel()
    return np.random.default_rng([int(k[0]), int(k[1]), int(tag)])


def _samples_per_spot(scene) -> np.ndarray:
    n_spots = len(scene.spots)
    sps = np.asarray(scene.samples_per_spot, dtype=np.int64)
    if sps.ndim == 0:
        sps = np.full(n_spots, int(sps))
    if sps.shape != (n_spots,) or np.any(sps < 0):
        raise ValueError(f"{scene.path}: samples_per_spot must be >= 0 per spot, got {sps}")
    return sps


def _head_range(scene):
    h = float(scene.head_height)
    _, hr = scene.jitter
    if np.ndim(hr) == 1 and len(hr) == 2:
        return float(hr[0]), float(hr[1])
    hr = float(hr)
    return h - hr / 2, h + hr / 2


def scene_geometry(scene):
    """``(corners [k,2], wall_materials (k), floor, ceiling, height, wall_room [k])`` of the plan.

    Floor and ceiling (one surface each in the extruded polygon) take the
    materials of the largest room.
    """
    plan = scene.plan
    max_walls = getattr(scene.acoustics, "max_walls", None) or 40
    corners, wall_room = plan.acoustic_polygon(max_walls=int(max_walls))
    corners = np.asarray(corners, dtype=np.float64)
    wall_room = np.asarray(wall_room, dtype=np.int64)
    rooms = plan.rooms
    walls = [rooms[int(r)].materials.wall for r in wall_room]
    areas = [_area(np.asarray(r.polygon, float)) for r in rooms]
    big = rooms[int(np.argmax(areas))]
    return (corners, walls, big.materials.floor, big.materials.ceiling,
            float(plan.ceiling_height), wall_room)


def _area(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def sample_positions(scene):
    """Per-sample source positions: spot + jitter from the sample key.

    Jitter: uniform in a disc of ``scene.jitter[0]`` metres around the spot,
    head height uniform in the scene's range; redrawn (up to 100 times) until
    the point is inside the plan's acoustic polygon at least
    :data:`WALL_MARGIN` from its walls, else the spot itself is used.

    Returns:
      ``(positions float64 [n, 3], spot int32 [n], room int32 [n], keys uint32 [n, 2])``.
    """
    import shapely

    sps = _samples_per_spot(scene)
    spot = np.repeat(np.arange(len(sps)), sps).astype(np.int32)
    n_total = getattr(scene, "n_samples", None)
    if n_total is not None:  # samples are taken spot-major and the tail is cut
        spot = spot[: int(n_total)]
    n = len(spot)
    keys = sample_keys(scene.seed, n)
    corners = scene_geometry(scene)[0]
    poly = shapely.Polygon(corners)
    inner = poly.buffer(-WALL_MARGIN)
    radius = float(scene.jitter[0])
    h_lo, h_hi = _head_range(scene)
    spots = np.asarray(scene.spots, dtype=np.float64)
    pos = np.zeros((n, 3))
    for i in range(n):
        rng = sample_rng(keys[i], TAG_POSITION)
        c = spots[spot[i]]
        xy = c
        for _ in range(100):
            r = radius * np.sqrt(rng.uniform())
            a = rng.uniform(0, 2 * np.pi)
            cand = c + r * np.array([np.cos(a), np.sin(a)])
            if inner.contains(shapely.Point(cand)):
                xy = cand
                break
        z = rng.uniform(h_lo, h_hi) if h_hi > h_lo else h_lo
        pos[i] = (xy[0], xy[1], z)
    room = np.asarray(scene.spot_room, dtype=np.int32)[spot]
    return pos, spot, room, keys


def _polygon_plan(scene) -> bool:
    return getattr(scene.plan, "kind", None) == "polygon"


def jax_rooms(scene, **pad):
    """The coupled-room description of a polygon-plan scene for the JAX backend's tail
    (``jax_rooms.rooms_of_scene(scene, **pad)``), or None (map plans: one volume)."""
    if not _polygon_plan(scene):
        return None
    from jaxssl.acoustics.jax_rooms import rooms_of_scene

    return rooms_of_scene(scene, **pad)


def _mat_canon(m):
    from jaxssl.acoustics.pyroom import to_pra_material

    pm = to_pra_material(m)
    return {"absorption": pm.energy_absorption, "scattering": pm.scattering}


def _settings_canon(settings, backend="pyroomacoustics", scene=None):
    """The simulator settings the RIRs depend on: pyroomacoustics' :data:`DEFAULTS` fields,
    plus for the JAX backend its tail decay model (``jax_decay``) and ``jax_diffraction``
    (pyroomacoustics keys stay as they were), and ``jax_pra_hybrid`` / ``jax_door_coupling``
    / ``jax_tail_coherence`` when not at their defaults; polygon plans (coupled-room tail)
    also carry
    the coupled tail's revision (2: direction-resolved rooms for 'directional', 21:58 UTC
    2026-12-15; 1: the first jax-3 commit 368d9df)."""
    from jaxssl.acoustics.pyroom import DEFAULTS, get_setting

    out = {k: get_setting(settings, k) for k in DEFAULTS}
    if acoustic_draw(settings):  # only when not 0: every earlier key stays as it was
        out["draw"] = acoustic_draw(settings)
    if backend == "jax":
        from jaxssl.scene.spec import JAX_DECAYS as DECAYS  # the first is the default

        DEFAULT_DECAY = DECAYS[0]

        v = settings.get("jax_decay") if isinstance(settings, dict) else \
            getattr(settings, "jax_decay", None)
        decay = DEFAULT_DECAY if v is None else str(v)
        if decay not in DECAYS:
            raise ValueError(f"settings.jax_decay: expected one of {list(DECAYS)}, "
                             f"got {decay!r}")
        d = settings.get("jax_diffraction") if isinstance(settings, dict) else \
            getattr(settings, "jax_diffraction", None)
        out.update(jax_decay=decay, jax_diffraction=bool(d))
        if pra_hybrid(settings):  # only when on: every earlier key stays as it was
            out["jax_pra_hybrid"] = True
        if door_coupling(settings) and (scene is None or _polygon_plan(scene)):
            out["jax_door_coupling"] = True  # only when on and it can act, likewise
        if tail_coherence(settings) != "diffuse":  # only when not the default, likewise
            out["jax_tail_coherence"] = tail_coherence(settings)
        if scene is not None and _polygon_plan(scene):
            out["coupled_tail"] = 2
    return out


def _setting_value(settings, name):
    return settings.get(name) if isinstance(settings, dict) else getattr(settings, name, None)


def _flag(settings, name) -> bool:
    """``settings.<name>`` (``AcousticsSpec`` or dict; absent = off), checked to be a bool."""
    v = _setting_value(settings, name)
    if v is None:
        return False
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"settings.{name}: expected true or false, got {v!r}")
    return bool(v)


def pra_hybrid(settings) -> bool:
    """``settings.jax_pra_hybrid`` (absent = off), checked."""
    return _flag(settings, "jax_pra_hybrid")


def door_coupling(settings) -> bool:
    """``settings.jax_door_coupling`` (absent = off), checked."""
    return _flag(settings, "jax_door_coupling")


#: Seed offset between acoustic draws (``settings.draw``) of the pyroomacoustics renders.
DRAW_STRIDE = 100003


def acoustic_draw(settings) -> int:
    """``settings.draw`` (absent = 0), checked: the acoustic realisation. Draw ``d`` seeds
    pyroomacoustics with ``seed + d * DRAW_STRIDE`` and the JAX tail noise with
    ``PRNGKey(d)``; the geometry, sources, speech and noise stay the same."""
    v = _setting_value(settings, "draw")
    if v is None:
        return 0
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise ValueError(f"settings.draw: expected an integer >= 0, got {v!r}")
    return int(v)


def tail_coherence(settings) -> str:
    """``settings.jax_tail_coherence`` (absent = ``'diffuse'``), checked."""
    from jaxssl.scene.spec import JAX_TAIL_COHERENCES

    v = _setting_value(settings, "jax_tail_coherence")
    v = JAX_TAIL_COHERENCES[0] if v is None else v
    if v not in JAX_TAIL_COHERENCES:
        raise ValueError(f"settings.jax_tail_coherence: expected one of "
                         f"{list(JAX_TAIL_COHERENCES)}, got {v!r}")
    return str(v)


def _render_one(args):
    """Worker: render one position and write its cache entry.

    Returns ``(index, path, wall seconds, CPU seconds)``."""
    (i, path, geom, mic_xyz, src, fs, settings, backend, seed) = args
    from jaxssl.acoustics.pyroom import render_polygon

    t0, c0 = time.perf_counter(), time.process_time()
    corners, walls, floor, ceiling, height = geom
    h = render_polygon(corners, height, walls, floor, ceiling, mic_xyz, src[None], fs=fs,
                       settings=settings, backend=backend, seed=seed)[0]
    cache.save_npz(path, rir=h)
    return i, str(path), time.perf_counter() - t0, time.process_time() - c0


def _worker_init():
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    os.environ.setdefault("JAX_PLATFORMS", "cpu")


@contextlib.contextmanager
def _env(**kv):
    old = {k: os.environ.get(k) for k in kv}
    os.environ.update(kv)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _progress(total, desc, disable):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="pos", disable=disable, leave=False)


def render_rirs(scene, *, jobs=None, cache_dir=None, backend=None, progress=True) -> RirBank:
    """Render (or load from the cache) the RIRs of every sample position of ``scene``.

    Args:
      scene: a :class:`jaxssl.scene.Scene`.
      jobs: worker processes (default: all cores); 1 renders in this process.
      cache_dir: cache root (else ``$JAXSSL_CACHE``, else ``~/.cache/jaxssl``).
      backend: ``'pyroomacoustics'`` or ``'jax'`` (default: ``scene.acoustics.backend``).
      progress: show a tqdm bar.

    Returns:
      :class:`RirBank`; RIRs zero-padded to the longest position's length
      (each at most ``rir_max_len_s`` long).

    Workers are started with ``spawn`` (the parent has JAX's threads running, so
    ``fork`` is unsafe): a script calling this with ``jobs > 1`` needs the usual
    ``if __name__ == "__main__":`` guard. ``jobs=1`` renders in this process.
    """
    plan = rir_plan(scene, backend=backend, cache_dir=cache_dir)
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs: must be >= 1, got {jobs}")
    fs, settings, backend = plan["fs"], plan["settings"], plan["backend"]
    geom, mic_xyz, positions = plan["geom"], plan["mic_xyz"], plan["positions"]
    paths = plan["paths"]
    todo = [(i, paths[i], geom, mic_xyz, positions[i], fs, settings, backend, plan["seeds"][i])
            for i in range(len(paths)) if not paths[i].exists()]
    t0 = time.perf_counter()
    seconds = []
    bar = _progress(len(todo), f"RIRs {scene.name}", not progress or not todo)
    try:
        if backend == "jax" and todo:  # one batched, in-process call (jit + vmap inside)
            from jaxssl.acoustics import _dispatch_jax

            corners, walls, floor, ceiling, height = geom
            src = np.stack([a[4] for a in todo])
            hs = _dispatch_jax(corners, height, walls, floor, ceiling, mic_xyz, src, fs=fs,
                               settings=settings, rooms=jax_rooms(scene))
            for a, h in zip(todo, hs, strict=True):
                cache.save_npz(a[1], rir=h)
                bar.update()
        elif jobs == 1 or len(todo) <= 1:
            for a in todo:
                seconds.append(_render_one(a)[2:])
                bar.update()
        else:
            ctx = mp.get_context("spawn")
            with _env(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", JAX_PLATFORMS="cpu"), \
                    cf.ProcessPoolExecutor(min(jobs, len(todo)), mp_context=ctx,
                                           initializer=_worker_init) as ex:
                futs = [ex.submit(_render_one, a) for a in todo]
                for f in cf.as_completed(futs):
                    seconds.append(f.result()[2:])
                    bar.update()
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    hs = [cache.load_npz(p)["rir"] for p in paths]
    n_taps = max(h.shape[-1] for h in hs) if hs else 0
    rirs = np.zeros((len(hs), len(mic_xyz), n_taps), dtype=np.float32)
    for i, h in enumerate(hs):
        rirs[i, :, : h.shape[-1]] = h
    meta = {
        "backend": backend, "version": plan["version"], "key": plan["key"],
        "n_rendered": len(todo), "render_seconds": wall,
        "wall_seconds_per_position": float(np.mean([w for w, _ in seconds])) if seconds else 0.0,
        "cpu_seconds_per_position": float(np.mean([c for _, c in seconds])) if seconds else 0.0,
        "worker_cpu_seconds": float(sum(c for _, c in seconds)),
        "jobs": jobs, "n_walls": int(len(geom[0])), "wall_room": plan["wall_room"].tolist(),
        "keys": plan["keys"],
    }
    return RirBank(rirs, fs, positions.astype(np.float32), plan["spot"], plan["room"], meta)


def rir_plan(scene, *, backend=None, cache_dir=None) -> dict:
    """Everything :func:`render_rirs` renders, and the cache paths, without rendering.

    Returns a dict with ``key`` (hash of everything the RIRs depend on), ``paths``
    (one cache entry per position), ``positions``, ``spot``, ``room``, ``keys``,
    ``seeds`` (ray-tracing seeds), ``geom``, ``mic_xyz``, ``fs``, ``settings``, ``backend``.
    """
    import pyroomacoustics as pra

    settings = scene.acoustics
    backend = backend or getattr(settings, "backend", None) or "pyroomacoustics"
    if backend not in ("pyroomacoustics", "jax"):
        raise ValueError(f"backend: expected 'pyroomacoustics' or 'jax', got {backend!r}")
    fs = int(scene.fs)
    corners, walls, floor, ceiling, height, wall_room = scene_geometry(scene)
    mic_xyz = np.asarray(scene.mic_xyz(), dtype=np.float64)
    positions, spot, room, keys = sample_positions(scene)
    if backend == "pyroomacoustics":
        version = pra.__version__
    else:  # the JAX kernel's output version, and whether the coupled-room tail is used
        from jaxssl.acoustics.jax_backend import VERSION

        version = VERSION + ("-coupled" if _polygon_plan(scene) else "")
    base = cache.hash_key(
        "rir-v1", corners, [_mat_canon(m) for m in walls], _mat_canon(floor),
        _mat_canon(ceiling), height, mic_xyz, fs, _settings_canon(settings, backend, scene),
        backend, version, "guard",
    )
    draw = acoustic_draw(settings) * DRAW_STRIDE
    seeds = [int(sample_rng(k, TAG_RT).integers(2**31 - 1)) + draw for k in keys]
    if backend == "jax" and door_coupling(settings) and not _polygon_plan(scene):
        import warnings

        warnings.warn(f"{scene.path}: acoustics.jax_door_coupling has no effect here: the "
                      "JAX backend models this scene as one acoustic volume (no coupled "
                      "rooms, no doors)", stacklevel=2)
    paths = [cache.entry_path("rirs", cache.hash_key(base, p, sd), ".npz", cache_dir)
             for p, sd in zip(positions, seeds, strict=True)]
    return {"key": base, "paths": paths, "positions": positions, "spot": spot, "room": room,
            "keys": keys, "seeds": seeds, "geom": (corners, walls, floor, ceiling, height),
            "wall_room": wall_room, "mic_xyz": mic_xyz, "fs": fs, "settings": settings,
            "backend": backend, "version": version}
