"""HARAM's per-step kernels with batching rules of their own: overlaps of the filled
rows, overlaps of flagged rows, and row writes.

Each works on one state (one ordering); under ``jax.vmap`` (many orderings) a
custom batching rule keeps the work proportional to what the batch needs:

* :func:`overlap_prefix` runs its row-block loop to the batch's largest fill with
  contiguous slices (not gathers), skipping blocks no example needs;
* :func:`overlap_rows` gathers one needed row per example per iteration;
* :func:`set_row` writes one row per example in place (XLA would otherwise turn a
  batched ``m.at[i].set(row)`` into a scatter that rewrites the whole matrix);
* :func:`any_batch` makes a ``lax.cond`` predicate the OR over the batch, so the
  branch stays a real branch.

References: JAX ``jax.custom_batching.custom_vmap``; the jax-md neighbour-list idea
(fixed capacity, fill count).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .haram_coding import overlap

__all__ = ["overlap_prefix", "overlap_rows", "set_row", "put", "any_batch"]

_BLOCK = 16  # node rows per block of the prefix loop


def overlap_prefix(w, fc, bound, dt, quantized: bool, need=None):
    """:func:`~jaxssl.learn.haram_coding.overlap` of the first ``bound`` rows only
    (others 0), in row blocks.

    Args:
      w: ``[rows, cols]`` prototypes; fc: ``[cols]`` the coded input.
      bound: the fill count ``n`` (rows past it are empty).
      dt: float dtype of the result; quantized: static, uint8 prototypes.
      need: optional ``[rows]`` bool: row blocks with no needed row are skipped
        (their overlaps are 0).

    ``w`` is threaded through the loop and returned: callers must use the returned
    matrix for their row write, else XLA keeps the loop's operand alive by copying
    the whole matrix every step.

    Returns:
      ``(overlaps [rows] (float dt), w)``.
    """
    if need is None:
        need = jnp.ones(w.shape[:1], bool)
    return _prefix_fn(jnp.dtype(dt), quantized)(w, fc, jnp.asarray(bound, jnp.int32), need)


def _prefix_loop(w, fc, bound, need, dt, quantized, axis):
    rows = w.shape[axis]
    block = min(_BLOCK, rows)
    n_blocks = (jnp.minimum(bound, rows) + block - 1) // block

    def body(b, carry):
        acc, w = carry
        start = jnp.minimum(b * block, rows - block)
        nb = jax.lax.dynamic_slice_in_dim(need, start, block, axis=axis)
        # slice inside the branch: a skipped block is never read
        val = jax.lax.cond(
            jnp.any(nb),
            lambda: overlap(jax.lax.dynamic_slice_in_dim(w, start, block, axis=axis), fc, dt,
                            quantized),
            lambda: jnp.zeros(nb.shape, dt))
        return jax.lax.dynamic_update_slice_in_dim(acc, val, start, axis), w

    return jax.lax.fori_loop(0, n_blocks, body, (jnp.zeros(w.shape[:axis + 1], dt), w))


def _batch_all(axis_size, args, batched):
    """``args`` with a leading batch axis on each (unbatched ones broadcast), for the
    custom batching rules."""
    return tuple(a if b else jnp.broadcast_to(a, (axis_size,) + a.shape)
                 for a, b in zip(args, batched, strict=True))


@functools.cache
def _prefix_fn(dt, quantized):
    @jax.custom_batching.custom_vmap
    def f(w, fc, bound, need):
        return _prefix_loop(w, fc, bound, need, dt, quantized, 0)

    @f.def_vmap
    def rule(axis_size, in_batched, w, fc, bound, need):
        w, fc, need = _batch_all(axis_size, (w, fc, need), in_batched[:2] + in_batched[3:])
        if in_batched[2]:
            bound = jnp.max(bound)
        return _prefix_loop(w, fc[:, None, :], bound, need, dt, quantized, 1), (True, True)

    return f


def overlap_rows(w, fc, need, dt, quantized: bool):
    """:func:`~jaxssl.learn.haram_coding.overlap` of the rows flagged in ``need [rows]``
    only (others 0).

    One row per loop iteration, gathered by index; under ``vmap`` the batching rule
    gathers one needed row per example per iteration and runs to the batch's
    largest count. ``w`` is threaded through (see :func:`overlap_prefix`).

    Returns:
      ``(overlaps [rows] (float dt), w)``.
    """
    return _rows_fn(jnp.dtype(dt), quantized)(w, fc, need)


def _rows_loop(w, fc, need, dt, quantized):  # batched: w [B, rows, C], fc [B, C], need [B, rows]
    size, rows = need.shape
    flat = need.reshape(-1)
    total = flat.sum(dtype=jnp.int32)
    lanes = size  # (example, row) pairs per iteration, from any examples

    def run(w):
        wf = w.reshape(size * rows, w.shape[-1])

        def body(_, carry):
            acc, left, wf = carry
            # the next `lanes` needed (example, row) pairs (top_k of a 0/1 mask)
            val, ii = jax.lax.top_k(left, lanes)
            ii = ii.astype(jnp.int32)
            r = wf.at[ii].get(mode="promise_in_bounds")  # [lanes, C]
            f = fc.at[ii // rows].get(mode="promise_in_bounds")
            v = jnp.where(val > 0, overlap(r, f, dt, quantized), 0)
            return (acc.at[ii].add(v, mode="promise_in_bounds"),
                    left.at[ii].set(0, mode="promise_in_bounds"), wf)

        n_it = (total + lanes - 1) // lanes
        acc, _, wf = jax.lax.fori_loop(
            0, n_it, body, (jnp.zeros(flat.shape, dt), flat.astype(jnp.float32), wf))
        return acc.reshape(need.shape), wf.reshape(w.shape)

    return jax.lax.cond(total > 0, run, lambda w: (jnp.zeros(need.shape, dt), w), w)


@functools.cache
def _rows_fn(dt, quantized):
    @jax.custom_batching.custom_vmap
    def f(w, fc, need):
        acc, w = _rows_loop(w[None], fc[None], need[None], dt, quantized)
        return acc[0], w[0]

    @f.def_vmap
    def rule(axis_size, in_batched, w, fc, need):
        w, fc, need = _batch_all(axis_size, (w, fc, need), in_batched)
        return _rows_loop(w, fc, need, dt, quantized), (True, True)

    return f


@jax.custom_batching.custom_vmap
def set_row(m, i, row):
    """``m.at[i].set(row)`` as a dynamic-update-slice, in place on CPU.

    Under ``vmap`` (a different row per example) XLA would turn it into a scatter
    that rewrites the whole batched matrix every step; the batching rule instead
    writes one row per example with a loop of in-place dynamic-update-slices.
    """
    return jax.lax.dynamic_update_slice_in_dim(m, row[None].astype(m.dtype), i, axis=0)


@set_row.def_vmap
def _set_row_rule(axis_size, in_batched, m, i, row):
    m_b, i_b, row_b = in_batched
    if not m_b:
        m = jnp.broadcast_to(m, (axis_size,) + m.shape)
    i = i if i_b else jnp.broadcast_to(i, (axis_size,))
    row = row if row_b else jnp.broadcast_to(row, (axis_size,) + row.shape)
    zero = jnp.zeros((), jnp.int32)

    def body(b, m):
        r = jax.lax.dynamic_index_in_dim(row, b, 0, keepdims=True)[:, None].astype(m.dtype)
        return jax.lax.dynamic_update_slice(m, r, (jnp.asarray(b, jnp.int32),
                                                   jnp.asarray(i[b], jnp.int32), zero))

    return jax.lax.fori_loop(0, axis_size, body, m), True


def put(a, j, v):
    """``a.at[j].set(v)`` for a small per-node array ``a [rows, ...]``, as a select:
    under ``vmap`` one elementwise op that fuses with its neighbours, where a
    scatter is a separate loop (the per-step overhead of the scan body)."""
    hit = (jnp.arange(a.shape[0]) == j).reshape((a.shape[0],) + (1,) * (a.ndim - 1))
    return jnp.where(hit, jnp.asarray(v, a.dtype), a)


@jax.custom_batching.custom_vmap
def any_batch(pred):
    """``pred`` (a bool scalar); under ``vmap`` the OR over the batch, unbatched, so a
    ``lax.cond`` on it stays a real branch (skipped when no example needs it)."""
    return pred


@any_batch.def_vmap
def _any_batch_rule(axis_size, in_batched, pred):
    return (jnp.any(pred) if in_batched[0] else pred), False
