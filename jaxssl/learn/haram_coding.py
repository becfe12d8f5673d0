"""Fuzzy ART arithmetic for HARAM: complement coding, overlaps ``|fc ∧ w|``, learning.

All functions work on one input / one prototype matrix; ``quantized`` (static)
selects uint8 prototypes in units of 1/255 with exact integer sums.

References: Carpenter, Grossberg & Rosen, "Fuzzy ART: fast stable learning and
categorization of analog patterns by an adaptive resonance system", Neural
Networks, 1991; Tan, "Adaptive Resonance Associative Map", Neural Networks, 1995.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["code", "code_of", "room_code", "two_stage_sum", "row_sum", "overlap", "shrink",
           "last_argmax"]


def code(x, dt, quantized: bool):
    """Complement-code ``x [D]``: ``(fc [2D], |fc|)``; ``|fc|`` in the overlap's units.

    Quantized: uint8 ``x`` is taken as value·255, float ``x`` is rounded to the nearest
    multiple of 1/255; ``fc`` is uint8 and ``|fc| = 255·D``.
    """
    if quantized:
        q = x if x.dtype == jnp.uint8 else jnp.round(x.astype(dt) * 255).astype(jnp.uint8)
        fc = jnp.concatenate([q, 255 - q])
        return fc, jnp.asarray(255 * x.shape[0], dt)
    x = x.astype(dt)
    fc = jnp.concatenate([x, 1 - x])
    return fc, fc.sum()


def code_of(x, dt, fc, quantized: bool):
    """:func:`code` of ``x``, or with the already computed code ``fc`` of ``x`` (not None)."""
    if fc is None:
        return code(x, dt, quantized)
    if quantized:
        return fc, jnp.asarray(255 * (fc.shape[-1] // 2), dt)
    return fc, fc.sum()


def room_code(r, n_rooms: int, dt):
    """Complement-coded one-hot of room ``r`` (int, any shape): ``[..., 2·n_rooms]``."""
    oh = jax.nn.one_hot(r, n_rooms, dtype=dt)
    return jnp.concatenate([oh, 1 - oh], axis=-1)


def two_stage_sum(m):
    """Exact int32 sum of uint8 ``m [..., cols]`` in two stages: first over ``g`` column
    blocks element-wise (vectorises well; uint16 holds 8 uint8 values), then along the
    row: ~20x faster on XLA:CPU than one uint8 -> int32 sum."""
    cols = m.shape[-1]
    g = max(d for d in range(1, 9) if cols % d == 0)
    part = m.reshape(m.shape[:-1] + (g, cols // g)).astype(jnp.uint16).sum(-2, dtype=jnp.uint16)
    return part.sum(-1, dtype=jnp.int32)


def row_sum(a, quantized: bool):
    """``|a|`` along the last axis (int32 when quantized: :func:`two_stage_sum`)."""
    return two_stage_sum(a) if quantized else a.sum(-1)


def overlap(w, fc, dt, quantized: bool):
    """``|fc ∧ w_k|`` for every row of ``w [..., rows, cols]``, as float ``[..., rows]``.

    The sum runs in two stages, first over ``g`` column blocks element-wise
    (vectorises well; uint16 holds 8 uint8 values without overflow), then along the
    rows: ~2-3x faster on CPU than one long reduction.
    """
    m = jnp.minimum(w, fc)
    if quantized:
        return two_stage_sum(m).astype(dt)
    cols = m.shape[-1]
    g = max(d for d in range(1, 9) if cols % d == 0)
    return m.reshape(m.shape[:-1] + (g, cols // g)).sum(-2).sum(-1)


def shrink(old, inp, lam: float):
    """Eq. 3.4 of the thesis, ``w ← λ(I∧w) + (1−λ)w`` (fast learning, λ = 1: the
    element-wise minimum, exactly)."""
    m = jnp.minimum(old, inp)
    return m if lam == 1.0 else lam * m + (1 - lam) * old


def last_argmax(v):
    """Index of the maximum of ``v [n]``, ties broken towards the highest index."""
    return v.shape[0] - 1 - jnp.argmax(v[::-1])
