"""Split independent work (orderings, episodes) over the CPU cores.

XLA:CPU runs the learners' small sequential loops (one scan step after another)
on one core, and one CPU device runs one program at a time. With several CPU
devices (``XLA_FLAGS=--xla_force_host_platform_device_count=N``, set before JAX
starts; the ``jaxssl`` command sets N = the number of cores unless XLA_FLAGS
already chooses, or ``JAXSSL_CPU_DEVICES`` says otherwise), a batch is split into
equal parts, part i on device i, and the parts run concurrently on different cores:

- :func:`over_devices` (``run_orderings``, ``run_episodes(sequential=True)``): one
  ``shard_map`` program over the devices (:func:`spmd_program`), compiled once, each
  part padded to whole ``lax.map`` groups (no remainder body);
- :func:`over_cores`: the same jitted function called on every part from its own
  Python thread (one compile per device; any function whose outputs carry the axis).

Either way the outputs are copied into one host buffer per output (aligned, huge
pages where available), which the first device then aliases without a copy, so the
results are the usual arrays on the first device. No cross-device collectives are
involved, so a busy machine only slows it down. With one device the function is
simply called.

``JAXSSL_THREADS`` (default: the number of cores) caps the number of parts.
"""

from __future__ import annotations

import functools
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl._checks import is_traced

__all__ = ["n_workers", "over_cores", "over_devices", "spmd_program"]

_ALIGN = 64  # bytes; XLA:CPU aliases host buffers aligned like this


def n_workers() -> int:
    """Parts to split a batch into: ``$JAXSSL_THREADS``, else the number of cores."""
    v = os.environ.get("JAXSSL_THREADS")
    if v is None:
        try:
            return max(len(os.sched_getaffinity(0)), 1)
        except AttributeError:  # pragma: no cover - not Linux
            return max(os.cpu_count() or 1, 1)
    if not v.isdigit() or int(v) < 1:
        raise ValueError(f"JAXSSL_THREADS: expected a positive integer, got {v!r}")
    return int(v)


def _host_buffer(shape, dtype) -> np.ndarray:
    """An uninitialised host array aligned to ``_ALIGN`` bytes, so that a CPU device
    can alias it (``device_put(..., may_alias=True)``). NumPy backs large arrays with
    transparent huge pages where the kernel allows: one page fault per 2 MiB instead
    of per 4 KiB (faulting fresh 4 KiB pages dominated gathering ~1 GB of states)."""
    dtype = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    raw = np.empty(count * dtype.itemsize + _ALIGN, np.uint8)
    off = -raw.ctypes.data % _ALIGN
    return raw[off:off + count * dtype.itemsize].view(dtype).reshape(shape)


def _gatherable(x) -> bool:
    """A plain-dtype CPU array that can be copied through host memory."""
    return (isinstance(x, jax.Array) and not jax.dtypes.issubdtype(x.dtype, jax.dtypes.extended)
            and all(d.platform == "cpu" for d in x.devices()))


def over_cores(f, args, split, *, axis: int = 0, min_per_part: int = 2):
    """``f(*args)`` with the ``split`` arguments divided along ``axis`` into parts.

    Args:
      f: a (jitted) function whose every output has the split axis at ``axis``.
      args: its positional arguments.
      split: one bool per argument: divide it along ``axis`` (else each part gets it
        whole).
      axis: the batch axis of the split arguments and of every output.
      min_per_part: run in one piece when the parts would be smaller than this.

    Returns:
      ``f``'s outputs for the whole batch, identical to ``f(*args)`` (the parts are
      padded to one size, so ``f`` compiles once, and the padding is dropped).
    """
    if len(split) != len(args):
        raise ValueError(f"over_cores: {len(split)} split flags for {len(args)} arguments")
    sizes = {int(np.shape(a)[axis]) for a, s in zip(args, split, strict=True) if s}
    if len(sizes) != 1:
        raise ValueError(f"over_cores: split arguments disagree on axis {axis}: {sizes}")
    n = sizes.pop()
    devices = jax.local_devices()
    k = min(n_workers(), len(devices), n // max(min_per_part, 1))
    if k <= 1:
        return f(*args)
    per = -(-n // k)
    idx = np.minimum(np.arange(k * per), n - 1).reshape(k, per)  # pad with the last item

    bufs, lock = {}, threading.Lock()

    def gather(i, out):
        """Copy part ``i``'s rows of every output into the shared host buffers."""
        leaves, tree = jax.tree_util.tree_flatten(out)
        rows = min(per, n - i * per)
        for j, x in enumerate(leaves):
            if not _gatherable(x):
                continue
            shape = x.shape[:axis] + (n,) + x.shape[axis + 1:]
            with lock:
                if j not in bufs:
                    bufs[j] = _host_buffer(shape, x.dtype)
            dst = bufs[j][(slice(None),) * axis + (slice(i * per, i * per + rows),)]
            np.copyto(dst, np.asarray(x)[(slice(None),) * axis + (slice(0, rows),)])
        return leaves, tree

    def part(i):
        a_i = [jnp.take(a, idx[i], axis=axis) if s else a
               for a, s in zip(args, split, strict=True)]
        a_i = jax.device_put(a_i, devices[i])
        return gather(i, jax.block_until_ready(f(*a_i)))

    with ThreadPoolExecutor(k) as ex:
        parts = list(ex.map(part, range(k)))
    tree = parts[0][1]

    def combine(j):
        if j in bufs:  # aliased by device 0, no copy
            return jax.device_put(bufs[j], devices[0], may_alias=True)
        o = [jax.device_put(p[0][j], devices[0]) for p in parts]  # e.g. PRNG keys
        return jax.lax.slice_in_dim(jnp.concatenate(o, axis=axis), 0, n, axis=axis)

    return jax.tree_util.tree_unflatten(tree, [combine(j) for j in range(len(parts[0][0]))])


@functools.lru_cache(maxsize=64)
def spmd_program(f, n_devices: int, split: tuple):
    """``f`` as one SPMD program over the first ``n_devices`` CPU devices
    (``shard_map``): the ``split`` arguments' and every output's leading axis divided
    into equal parts, one per device, the others replicated. It compiles once for
    all devices, where one jitted call per device (:func:`over_cores`) compiles once
    per device; the parts run concurrently, one thread per device."""
    from jax.sharding import Mesh, PartitionSpec

    mesh = Mesh(np.asarray(jax.local_devices()[:n_devices]), ("part",))
    specs = tuple(PartitionSpec("part") if s else PartitionSpec() for s in split)
    return jax.jit(jax.shard_map(f, mesh=mesh, in_specs=specs, out_specs=PartitionSpec("part"),
                                 check_vma=False))


def over_devices(make, args, split, group: int, *, spmd: bool = True):
    """``make(g)(*args)`` with the ``split`` arguments' leading axis (``n`` items)
    divided over the CPU devices (at most :func:`n_workers` parts, each of at least 2).

    ``make(g)`` is a jitted function running its items in vmapped groups of ``g``
    inside a ``lax.map``. Each part is padded (repeating the last item, dropped
    afterwards) to a whole number of groups, ``g = min(group, part size)``, so the
    ``lax.map`` has no remainder: a remainder is a second copy of the vmapped body in
    the program, which doubles the compile time. The parts run as one
    :func:`spmd_program`. Items are independent, so the results equal
    ``make(group)(*args)`` exactly (the outputs on the first device).
    ``spmd=False``: :func:`over_cores` on ``make(group)`` (the previous path).
    """
    if not spmd:
        return over_cores(make(group), args, split)
    n = {int(np.shape(a)[0]) for a, s in zip(args, split, strict=True) if s}.pop()
    devices = jax.local_devices()
    k = max(1, min(n_workers(), len(devices), n // 2))
    if k <= 1 or any(is_traced(a) for a in jax.tree_util.tree_leaves(args)):
        return make(max(1, min(group, n)))(*args)  # one device, or inside a trace
    per = -(-n // k)
    group = max(1, min(group, per))
    per = -(-per // group) * group
    f = make(group)
    if k * per != n:
        take = jnp.asarray(np.minimum(np.arange(k * per), n - 1))
        args = tuple(jnp.take(a, take, axis=0) if s else a
                     for a, s in zip(args, split, strict=True))
    out = spmd_program(f, k, tuple(split))(*args)
    leaves, tree = jax.tree_util.tree_flatten(out)
    with ThreadPoolExecutor(k) as ex:
        leaves = list(ex.map(lambda x: _on_device(x, n, devices[0]), leaves))
    return jax.tree_util.tree_unflatten(tree, leaves)


def _on_device(x, n: int, device):
    """The first ``n`` rows of ``x`` (sharded along axis 0 over several CPU devices) as one
    array on ``device``: the shards are copied into one aligned host buffer (huge pages
    where available, see :func:`_host_buffer`) that ``device`` aliases, so large outputs
    (e.g. 1,000 HARAM states) cost one copy and no 4 KiB page faults."""
    if not _gatherable(x):  # e.g. PRNG keys
        return jax.device_put(x, device)[:n]
    buf = _host_buffer((n,) + x.shape[1:], x.dtype)
    for sh in x.addressable_shards:
        a = sh.index[0].start or 0
        b = min(x.shape[0] if sh.index[0].stop is None else sh.index[0].stop, n)
        if b > a:
            np.copyto(buf[a:b], np.asarray(sh.data)[: b - a])
    return jax.device_put(buf, device, may_alias=True)
