"""Split independent work (orderings) over the CPU cores.

XLA:CPU runs the learners' small sequential loops (one scan step after another)
on one core, and one CPU device runs one program at a time. With several CPU
devices (``XLA_FLAGS=--xla_force_host_platform_device_count=N``, set before JAX
starts; the ``jaxssl`` command sets N = the number of cores unless XLA_FLAGS
already chooses, or ``JAXSSL_CPU_DEVICES`` says otherwise), :func:`over_cores`
splits a batch into equal parts, places part i on device i and runs the same
compiled program on every part from its own Python thread, so the parts run
concurrently on different cores; the results are gathered on the first device.
No cross-device collectives are involved, so a busy machine only slows it down.
With one device it simply calls the function.

``JAXSSL_THREADS`` (default: the number of cores) caps the number of parts.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["n_workers", "over_cores"]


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

    def part(i):
        a_i = [jnp.take(a, idx[i], axis=axis) if s else a
               for a, s in zip(args, split, strict=True)]
        a_i = jax.device_put(a_i, devices[i])
        return jax.device_put(jax.block_until_ready(f(*a_i)), devices[0])

    with ThreadPoolExecutor(k) as ex:
        outs = list(ex.map(part, range(k)))
    return jax.tree_util.tree_map(
        lambda *o: jax.lax.slice_in_dim(jnp.concatenate(o, axis=axis), 0, n, axis=axis), *outs)
