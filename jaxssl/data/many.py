"""Banks of many scenes (e.g. random layouts): cached per scene, batched, in worker processes.

:func:`build_banks` reads each scene's bank from the cache or builds it: with the JAX
backend the layouts are built together (:func:`jaxssl.data.batched.build_batched`), in one
process or in ``jobs`` spawned worker processes; other backends loop over
:func:`jaxssl.data.bank.build_bank`.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os

import numpy as np
from tqdm.auto import tqdm

from jaxssl import cache
from jaxssl._workers import start_worker, started_by, stop_workers
from jaxssl.acoustics.backends import get_backend
from jaxssl.acoustics.rirs import scene_geometry
from jaxssl.data.bank import (
    DEFAULT_FEATURES,
    bank_path,
    build_bank,
    check_features,
    host_encoder,
    load_cached,
    plan_bank,
)
from jaxssl.data.batched import build_batched

__all__ = ["build_banks", "LAYOUT_BATCH", "PLAN_CHUNK"]


def build_banks(scenes, features=DEFAULT_FEATURES, *, backend=None, cache_dir=None,
                progress=True, jobs=None, layout_batch=None, keep=True, encoder=None,
                save=True) -> list:
    """Build (or load from the cache) the SampleBanks of many scenes (e.g. random layouts).

    Each scene is its own cache entry, the one :func:`build_bank` reads and writes
    (atomically, after the layout is done), so an interrupted run keeps every finished
    layout and the next run builds only the rest. With the ``'jax'`` backend the layouts
    are built together (:mod:`jaxssl.data.batched`: RIRs of ``layout_batch`` layouts per
    vmapped call, layouts grouped by wall count, batched mixing and features; layouts are
    planned and built :data:`PLAN_CHUNK` ``* layout_batch`` at a time, so work starts
    early); other backends loop over :func:`build_bank`. With ``save``, each built layout
    holds its entry's :func:`jaxssl.cache.entry_lock` until its bank is written, so
    processes building the same layouts into one cache share them: a layout another
    process is building is read from the cache when that process is done.

    Args:
      scenes: iterable of :class:`jaxssl.scene.Scene` (e.g. ``random_home(settings, i)``).
      features, cache_dir, backend, encoder: as in :func:`build_bank`.
      jobs: RIR worker processes of the pyroomacoustics backend; with the JAX backend,
        ``jobs > 1`` builds the layouts in that many worker processes (default 1: XLA
        runs one program at a time, so one process uses about one core).
      progress: one tqdm bar over the layouts.
      layout_batch: layouts per vmapped RIR call (JAX backend; default
        :data:`LAYOUT_BATCH`).
      keep: return the banks; ``False`` returns only their cache paths (``str``) and never
        loads cached layouts (for many layouts that do not fit in memory together:
        ~1 MB per sample with the spectrum).
      save: write the built banks to the cache (JAX backend in one process; cached banks
        are read either way). ``False`` with ``keep``: the banks live only in memory.

    Returns:
      ``list[SampleBank]`` (or ``list[str]`` paths with ``keep=False``) in the order of
      ``scenes`` (stack with :func:`stack_banks`); ``meta['timings']`` of a built layout
      is its share of its batch's seconds.
    """
    features = check_features(features, encoder)
    scenes = list(scenes)
    if not scenes:
        raise ValueError("scenes: need at least one scene")
    layout_batch = LAYOUT_BATCH if layout_batch is None else int(layout_batch)
    if layout_batch < 1:
        raise ValueError(f"layout_batch: must be >= 1, got {layout_batch}")
    if jobs is not None and int(jobs) < 1:
        raise ValueError(f"jobs: must be >= 1, got {jobs}")
    if jobs is not None and int(jobs) > 1 and len(scenes) > 1 and all(
            get_backend(backend or s.acoustics.backend).batched for s in scenes):
        return _build_banks_procs(scenes, features, backend, cache_dir, progress, int(jobs),
                                  layout_batch, keep, encoder)
    banks, waiting = [None] * len(scenes), []
    step = PLAN_CHUNK * layout_batch  # plan (positions, keys, travel) this many, then build
    with tqdm(total=len(scenes), desc="layouts", unit="layout", disable=not progress) as bar:
        for s0 in range(0, len(scenes), step):
            todo = []
            for i in range(s0, min(s0 + step, len(scenes))):
                plan = plan_bank(scenes[i], features, backend, cache_dir, encoder)
                if plan[3].exists():
                    banks[i] = load_cached(plan[3]) if keep else str(plan[3])
                    bar.update()
                elif get_backend(plan[0]["backend"]).batched:
                    todo.append((i, scenes[i], plan))
                else:
                    b = build_bank(scenes[i], features, jobs=jobs, cache_dir=cache_dir,
                                   backend=backend, progress=False, encoder=encoder)
                    banks[i] = b if keep else b.meta["path"]
                    bar.update()
            if todo:
                with contextlib.ExitStack() as locks:
                    todo, busy = _claim(todo, locks) if save else (todo, [])
                    waiting += busy
                    for i, bank in build_batched(todo, features, layout_batch,
                                                 encoder=encoder, save=save) if todo else ():
                        banks[i] = bank if keep else bank.meta["path"]
                        bar.update()
        for item in waiting:  # layouts another process was building: wait, then read them
            i, path = item[0], item[2][3]
            with cache.entry_lock(path):
                built = None if path.exists() else [  # that process failed: build it here
                    b for _, b in build_batched([item], features, layout_batch,
                                                encoder=encoder, save=save)][0]
            if built is None:
                banks[i] = load_cached(path) if keep else str(path)
            else:
                banks[i] = built if keep else built.meta["path"]
            bar.update()
    return banks


def _claim(todo, locks):
    """Split the layouts ``todo`` (``(index, scene, plan)``) into those this process builds
    (their :func:`jaxssl.cache.entry_lock` taken into the ``ExitStack`` ``locks``, held
    until their banks are written) and those another process is building now."""
    mine, busy = [], []
    for item in todo:
        path = item[2][3]
        try:
            locks.enter_context(cache.entry_lock(path, timeout_s=0))
        except cache.LockTimeout:
            busy.append(item)
            continue
        (busy if path.exists() else mine).append(item)  # written since it was planned
    return mine, busy


def _worker_init() -> tuple:
    """The ``initializer`` and ``initargs`` of the layout workers
    (:func:`jaxssl._workers.start_worker`): they die with this process (a ``kill -9`` of
    ``build-bank`` leaves no worker, even one still importing JAX) and run XLA's Eigen ops
    single-threaded (one worker per core; and a multi-threaded Eigen pool was seen to wedge
    materialising a vmapped RIR batch, all threads idle, cf. PyAutoLabs/PyAutoFit#1530)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        flags = f"{flags} --xla_cpu_multi_thread_eigen=false".strip()
    return start_worker, (os.getpid(), {"XLA_FLAGS": flags})


def _banks_worker(scenes, features, backend, cache_dir, layout_batch, encoder=None):
    cache.enable_compile_cache(cache_dir)
    return build_banks(scenes, features, backend=backend, cache_dir=cache_dir, progress=False,
                       jobs=1, layout_batch=layout_batch, keep=False, encoder=encoder)


def _build_banks_procs(scenes, features, backend, cache_dir, progress, jobs, layout_batch,
                       keep, encoder=None):
    """:func:`build_banks` (JAX backend) split over ``jobs`` worker processes: XLA runs one
    program at a time per process, mostly on one core, so layouts are built side by side
    in separate processes (spawned; each compiles its own programs, once per wall count).
    The layouts are ordered by wall count and cut into ``jobs`` contiguous ranges of about
    equal estimated cost (samples x (1 + walls / 40)), so each worker compiles only the
    wall counts of its range; a range goes to its worker in blocks of 4-8 layout batches
    (progress). Layouts already in the cache are read from it, not sent to a worker."""
    out = [None] * len(scenes)
    todo = []  # layouts already in the cache are not sent to a worker
    for i, s in enumerate(scenes):
        path = bank_path(s, features, backend=backend, cache_dir=cache_dir, encoder=encoder)
        if path.exists():
            out[i] = str(path)
        else:
            todo.append(i)
    if todo:
        built = _spawn_builds([scenes[i] for i in todo], features, backend, cache_dir,
                              progress, jobs, layout_batch, n_cached=len(scenes) - len(todo),
                              encoder=encoder)
        for i, path in zip(todo, built, strict=True):
            out[i] = path
    return [load_cached(p) for p in out] if keep else out


def _spawn_builds(scenes, features, backend, cache_dir, progress, jobs, layout_batch,
                  n_cached=0, encoder=None):
    """Build the (uncached) layouts ``scenes`` in ``jobs`` spawned worker processes;
    returns their bank paths in order."""
    n = len(scenes)
    walls = [len(scene_geometry(s)[0]) for s in scenes]
    order = sorted(range(n), key=lambda i: (walls[i], i))
    cost = np.cumsum([int(scenes[i].n_samples) * (1 + walls[i] / 40) for i in order])
    cuts = [0] + [int(np.searchsorted(cost, cost[-1] * k / jobs)) for k in range(1, jobs)] + [n]
    ranges = [order[a:b] for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]
    ctx = multiprocessing.get_context("spawn")
    out = [None] * n
    encoder = host_encoder(encoder)
    init, initargs = _worker_init()
    pools = [cf.ProcessPoolExecutor(1, mp_context=ctx, initializer=init, initargs=initargs)
             for _ in ranges]
    try:
        futs = {}
        with started_by() as workers:  # the pools start their workers at submit
            for pool, idx in zip(pools, ranges, strict=True):
                block = max(4 * layout_batch, min(-(-len(idx) // 4), 8 * layout_batch))
                for s0 in range(0, len(idx), block):
                    part = idx[s0 : s0 + block]
                    futs[pool.submit(_banks_worker, [scenes[i] for i in part], features,
                                     backend, cache_dir, layout_batch, encoder)] = part
        with tqdm(total=n + n_cached, initial=n_cached, desc="layouts", unit="layout",
                  disable=not progress) as bar:
            for f in cf.as_completed(futs):
                for i, path in zip(futs[f], f.result(), strict=True):
                    out[i] = path
                bar.update(len(futs[f]))
    except BaseException:  # Ctrl-C, SIGTERM, a worker's error: stop now, not after the queue
        stop_workers(workers, futs)  # finished layouts are already in the cache (written atomically)
        raise
    finally:  # with the workers stopped, waiting only joins the pools' threads (no leaks)
        for pool in pools:
            pool.shutdown(cancel_futures=True)
    return out


#: Layouts per vmapped RIR call in :func:`build_banks` (JAX backend). One: the kernel maps
#: over a layout's sources one after another anyway (a ``vmap`` over layouts was no faster,
#: evals/BENCHMARKS.md "JAX acoustic backend"), and one layout per call keeps a home's
#: compiled shapes independent of the other homes it is built with.
LAYOUT_BATCH = 1
#: :func:`build_banks` plans ``PLAN_CHUNK * layout_batch`` layouts, builds them, then the next.
PLAN_CHUNK = 32


