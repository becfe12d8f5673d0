"""The one chunked scan over a fill-bounded learner state.

After ``t`` updates a fixed-capacity state (the :class:`~jaxssl.learn.Bounded`
capability, e.g. HARAM's node store) has at most ``t`` filled slots, so the
scan over a sample ordering is cut into static chunks, each run on the state
narrowed to the slots it can reach: ``[0, 32)`` steps on 32 slots, then 64,
128, ... up to the capacity. Each chunk starts from a fresh narrowed state with
the previous chunk's state written in, so no full-capacity state is carried.
Both runners (:func:`jaxssl.learn.run_ordering`, :func:`jaxssl.explore.episode`)
scan through :func:`scan_filled`.

References: the jax-md neighbour-list idea (fixed capacity, fill count).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .protocol import Learner

__all__ = ["fill_chunks", "chunk_plan", "scan_filled"]

# Chunk only states at least this big (elements): each chunk is one more compiled
# scan body, which is worth it only when the per-step work is large.
_CHUNK_MIN_ELEMENTS = 1 << 18


def fill_chunks(n_steps: int, capacity: int) -> list[tuple[int, int, int]]:
    """Static step chunks ``(start, stop, size)``; ``size >= stop`` bounds the fill.

    Sizes double from 32 (each chunk is one more compiled scan body, so few
    chunks keep compile time low; the work stays within ~1.5x of the exact filled
    prefix); the last chunk runs at full ``capacity`` to ``n_steps``.
    """
    out, a, size = [], 0, 32
    while a < n_steps:
        size = min(size, capacity)
        b = n_steps if size >= capacity else min(n_steps, size)
        out.append((a, b, size))
        a, size = b, size * 2
    return out


def chunk_plan(learner: Learner, state, n_steps: int) -> list[tuple[int, int, int | None]]:
    """:func:`fill_chunks` for ``learner``'s ``state``, or ``[(0, n_steps, None)]`` (one
    scan on the whole state) when it is not :class:`~jaxssl.learn.Bounded` or smaller
    than ``_CHUNK_MIN_ELEMENTS`` elements."""
    size = sum(leaf.size for leaf in jax.tree.leaves(state))
    if learner.bounded is None or n_steps == 0 or size < _CHUNK_MIN_ELEMENTS:
        return [(0, n_steps, None)]
    return fill_chunks(n_steps, learner.bounded.capacity(state))


def scan_filled(learner: Learner, body, state, carry, xs):
    """``lax.scan(body, (state, carry), xs)`` in :func:`chunk_plan`'s chunks.

    Args:
      learner: the :class:`~jaxssl.learn.Learner` whose state leads the carry.
      body: ``body((state, carry), x) -> ((state, carry), y)``; a chunk's ``state``
        is narrowed, so ``body`` must not depend on its capacity beyond shapes.
      state: the learner's full-capacity initial state.
      carry: the rest of the scan carry (any pytree).
      xs: per-step inputs, leading axis ``[n_steps]`` on every leaf.

    Returns:
      ``((final state at full capacity, carry), ys)`` exactly as one scan.
    """
    n_steps = jax.tree.leaves(xs)[0].shape[0]
    plan = chunk_plan(learner, state, n_steps)
    if plan[0][2] is None:
        return jax.lax.scan(body, (state, carry), xs)
    b = learner.bounded
    ys, sub = [], None
    for start, stop, size in plan:
        first = b.narrow(state, size)
        first = first if sub is None else b.widen(first, sub)
        (sub, carry), y = jax.lax.scan(body, (first, carry),
                                       jax.tree.map(lambda v, a=start, z=stop: v[a:z], xs))
        ys.append(y)
    if b.capacity(sub) < b.capacity(state):
        sub = b.widen(state, sub)
    return (sub, carry), jax.tree.map(lambda *y: jnp.concatenate(y, axis=0), *ys)
