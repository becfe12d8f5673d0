"""Batches of homes as tasks: in this process, or on a ``dask.distributed`` cluster.

``--scheduler ADDRESS`` connects to a running scheduler (``tcp://host:8786``, started with
``dask scheduler``, workers with ``dask worker tcp://host:8786 --nworkers N --nthreads 1``);
``--scheduler local:N`` starts a ``LocalCluster`` of ``N`` single-threaded worker processes
on this machine. Every worker needs jaxssl installed (the same version) and the scene and
speech files at the same paths; each uses its own cache (``$JAXSSL_CACHE``). The job
(spec, settings, auto-encoder) is sent to the workers once; results come back to the
driver, which writes them (so the run folder needs to exist on the driver only).

Reference: Rocklin, "Dask: Parallel computation with blocked algorithms and task
scheduling", Proc. SciPy (2015); dask.distributed ``Client.submit`` / ``as_completed``.
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["parse_scheduler", "batch_results", "single_threaded_xla", "pin_workers"]


def parse_scheduler(text):
    """``None`` (in-process), ``('local', N)`` or ``('address', ADDRESS)`` from ``--scheduler``.

    Raises:
      ValueError: naming ``--scheduler`` and what was expected.
    """
    if text is None:
        return None
    text = str(text).strip()
    if text.startswith("local:"):
        n = text[len("local:"):]
        if not n.isdigit() or int(n) < 1:
            raise ValueError(f"--scheduler {text}: expected local:N with N >= 1 worker "
                             f"processes")
        return ("local", int(n))
    if "://" not in text and ":" not in text:
        raise ValueError(f"--scheduler {text}: expected a scheduler address "
                         f"(tcp://HOST:PORT) or local:N")
    return ("address", text)


def single_threaded_xla() -> bool:
    """Run XLA's Eigen ops on one thread in this process (and the workers it starts), if JAX
    has not started yet; returns whether the setting is in effect.

    The batches' vmapped RIR renders were seen to wedge in XLA's multi-threaded Eigen pool
    (every thread idle while the main thread waits for the result), in worker processes and
    in-process alike; the parallelism of a run comes from its processes (``--scheduler``)
    and CPU devices (``jaxssl.explore.run_episodes``) instead.
    """
    from jax._src import xla_bridge

    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" in flags:
        return "xla_cpu_multi_thread_eigen=false" in flags
    if xla_bridge.backends_are_initialized():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} --xla_cpu_multi_thread_eigen=false".strip()
    return True


def _pin_process(core: int) -> int:
    """Pin every thread of this process to CPU ``core`` (threads it starts later inherit
    it); returns the number of threads pinned."""
    tids = [int(t) for t in os.listdir("/proc/self/task")]
    for t in tids:
        with contextlib.suppress(OSError):  # a thread that has just exited
            os.sched_setaffinity(t, {core})
    return len(tids)


def pin_workers(client) -> bool:
    """Pin the workers of a local cluster one per CPU (Linux, at most one worker per CPU
    this process may use), before they start XLA; returns whether they were pinned.

    Unpinned, each worker's XLA runtime sizes its thread pool to every core and the
    processes' threads migrate between cores; pinned, a worker runs its programs on its
    own core: ~25 % less CPU time per home on the 2-core benchmark machine
    (evals/BENCHMARKS.md, "Random homes at scale").
    """
    if not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        return False
    cores = sorted(os.sched_getaffinity(0))
    workers = sorted(client.scheduler_info()["workers"])
    if len(workers) > len(cores):
        return False
    for core, addr in zip(cores, workers, strict=False):  # more cores than workers
        client.run(_pin_process, core, workers=[addr])
    return True


@contextlib.contextmanager
def _client(sched):
    from dask.distributed import Client, LocalCluster

    if sched[0] == "local":
        with LocalCluster(n_workers=sched[1], threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None,
                          silence_logs=40) as cluster, Client(cluster) as client:
            client.wait_for_workers(sched[1])
            pin_workers(client)
            yield client
    else:
        try:
            client = Client(sched[1], timeout="30s")
        except OSError as e:
            raise ValueError(f"--scheduler {sched[1]}: cannot reach the scheduler ({e})"
                             ) from None
        with client:
            yield client


def batch_results(fn, job, batches, scheduler=None):
    """Yield ``(batch, fn(job, batch))`` for every batch, as they finish.

    Args:
      fn: ``fn(job, batch) -> result`` (a module-level function: it is pickled by name).
      job: the shared argument (sent to each worker once).
      batches: list of hashable batch descriptions (e.g. lists of home seeds as tuples).
      scheduler: :func:`parse_scheduler` output; None runs them here, in order.
    """
    if scheduler is None:
        for b in batches:
            yield b, fn(job, b)
        return
    from dask.distributed import as_completed

    with _client(scheduler) as client:
        shared = client.scatter(job, broadcast=True)
        futs = {client.submit(fn, shared, b, pure=False): b for b in batches}
        for fut in as_completed(futs):
            yield futs[fut], fut.result()
            fut.release()
