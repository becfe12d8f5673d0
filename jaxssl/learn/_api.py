"""The Learner protocol, input validation and the ordering runner.

A learner is a triple of pure functions, like optax's ``GradientTransformation``:
``init(dim, n_rooms) -> state``, ``update(state, x, room) -> state`` and
``scores(state, x) -> [n_rooms]`` (higher = visit first). States are NamedTuples
of fixed-shape arrays, so states of many orderings stack along a leading axis.

References: Sun, "Self-supervised incremental learning for sound source
localization in complex indoor environment" (thesis, seeds/000), section 3.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl._checks import check_array, check_int, check_unit_interval, is_traced
from jaxssl._parallel import over_devices

__all__ = ["Learner", "validate", "run_ordering", "run_orderings", "register_step"]


class Learner(NamedTuple):
    """An incremental room ranker: three pure, jittable functions.

    Attributes:
      init: ``init(dim, n_rooms) -> state`` with static Python ints.
      update: ``update(state, x, room) -> state``; ``x`` ``[dim]`` in [0, 1],
        ``room`` an int32 scalar in ``[0, n_rooms)``.
      scores: ``scores(state, x) -> [n_rooms]`` float, higher = visit first;
        always finite (rooms never seen score like any unseen room).
    """

    init: Callable[[int, int], Any]
    update: Callable[[Any, jax.Array, jax.Array], Any]
    scores: Callable[[Any, jax.Array], jax.Array]


def validate(X, rooms, n_rooms, *, dim=None, order=None):
    """Check a sample set at the Python boundary, before anything is jitted.

    Args:
      X: ``[n_samples, dim]`` features, float in [0, 1] (or uint8 = value·255).
      rooms: ``[n_samples]`` int room labels in ``[0, n_rooms)``.
      n_rooms: number of candidate rooms (Python int >= 1).
      dim: optional expected feature dimension (the learner's ``dim``).
      order: optional ``[..., n_steps]`` int sample indices in ``[0, n_samples)``.

    Returns:
      ``(X, rooms)`` as NumPy arrays (rooms as int32).

    Raises:
      ValueError naming the argument: wrong rank/dtype, NaN/inf, values outside
      [0, 1], a room index outside ``[0, n_rooms)``, a dimension mismatch, or an
      order index out of range.
    """
    n_rooms = check_int("n_rooms", n_rooms, min_value=1)
    if is_traced(X) or is_traced(rooms):
        raise ValueError("validate: X and rooms must be concrete arrays (call it before jit)")
    X = check_array("X", np.asarray(X), ndim=2, dtype_kind="fu")
    if X.dtype.kind == "u" and X.dtype != np.uint8:
        raise ValueError(f"X: unsigned integer features must be uint8 (value/255), got {X.dtype}")
    if X.dtype.kind == "f":
        check_unit_interval("X", X)
    rooms = check_array("rooms", np.asarray(rooms), ndim=1, dtype_kind="iu")
    if rooms.shape[0] != X.shape[0]:
        raise ValueError(
            f"rooms: expected one label per sample ({X.shape[0]}), got {rooms.shape[0]}"
        )
    if rooms.size and (rooms.min() < 0 or rooms.max() >= n_rooms):
        raise ValueError(
            f"rooms: labels must lie in [0, n_rooms={n_rooms}), "
            f"got range [{rooms.min()}, {rooms.max()}]"
        )
    if dim is not None:
        dim = check_int("dim", dim, min_value=1)
        if X.shape[1] != dim:
            raise ValueError(f"X: expected feature dimension {dim}, got {X.shape[1]}")
    if order is not None and not is_traced(order):
        order = check_array("order", np.asarray(order), min_ndim=1, dtype_kind="iu")
        if order.size and (order.min() < 0 or order.max() >= X.shape[0]):
            raise ValueError(
                f"order: indices must lie in [0, n_samples={X.shape[0]}), "
                f"got range [{order.min()}, {order.max()}]"
            )
    return X, rooms.astype(np.int32)


# Chunk the scan (below) only for states at least this big (elements of the
# prototype matrix): each chunk is another compiled scan body, which is not worth
# it for small problems.
_CHUNK_MIN_ELEMENTS = 1 << 18


def _chunks(n_steps: int, capacity: int):
    """Static step chunks ``(start, stop, size)``: ``size >= stop`` bounds the fill.

    Sizes double from 32 (each chunk is one more compiled scan body, so few
    chunks keep compile time low; the work stays within ~1.5x of the exact
    filled prefix).
    """
    out, a, size = [], 0, 32
    while a < n_steps:
        size = min(size, capacity)
        b = n_steps if size >= capacity else min(n_steps, size)
        out.append((a, b, size))
        a, size = b, size * 2
    return out


# Optional fused ``step(state, x, room, t, i, table) -> (new_state, scores)`` per
# learner, equal to ``scores`` then ``update`` at step ``t`` but sharing work (HARAM:
# one pass over the filled prototypes instead of two over all). ``i`` is the sample
# index and ``table = prepare(X)`` a per-sample-set precomputation (or None), made
# once per call of a runner, outside its loops over orderings. Only the runners here
# (and jaxssl.explore) use it.
_STEPS: dict = {}


def register_step(learner: Learner, step, prepare=None) -> None:
    """Register a fused scores-then-update ``step`` (and its ``prepare(X)``) (internal)."""
    _STEPS[learner] = (step, prepare)


def fused_step(learner):
    """``(step, prepare)`` registered for ``learner``, or ``(None, None)`` (internal)."""
    step, prepare = _STEPS.get(learner, (None, None))
    return step, (prepare or (lambda X: None))


def batch_table(learner, X, n_episodes: int, n_steps: int):
    """The learner's per-bank table for a batch of ``n_episodes`` episodes of
    ``n_steps`` over ``X [n, D]``, or None when it would cost more than it saves
    (a pairwise table is ~n² rows of work; the episodes' overlap passes up to
    ~n_episodes·n_steps²/2)."""
    n = X.shape[-2]
    if n * n > n_episodes * n_steps * n_steps // 4:
        return None
    return fused_step(learner)[1](X)


def _scan(learner, X, rooms, order, state, t0=0, table=None):
    fused, _ = fused_step(learner)

    def step(carry, o):
        state, t = carry
        x = X[o]
        if fused is not None:
            state, s = fused(state, x, rooms[o], t, o, table)
        else:
            s = learner.scores(state, x)
            state = learner.update(state, x, rooms[o])
        return (state, t + 1), s

    (state, _), s = jax.lax.scan(step, (state, jnp.asarray(t0, jnp.int32)), order)
    return state, s


@functools.partial(jax.jit, static_argnames=("learner", "n_rooms"))
def _run_ordering(learner, X, rooms, order, n_rooms, table=None):
    state = learner.init(X.shape[1], n_rooms)
    n_steps = order.shape[0]
    size = sum(leaf.size for leaf in jax.tree.leaves(state))
    if not hasattr(state, "narrow") or n_steps == 0 or size < _CHUNK_MIN_ELEMENTS:
        state, s = _scan(learner, X, rooms, order, state, table=table)
        return s, state
    # Only the filled prefix of a fixed-capacity state can be non-empty: after
    # t steps at most t nodes exist. Chunk the scan so each chunk works on a
    # statically narrowed state instead of the whole capacity.
    # Each chunk starts from a fresh state of its size with the previous chunk's
    # state written in (no full-capacity state is carried and narrowed).
    outs, sub = [], None
    for a, b, size in _chunks(n_steps, state.capacity):
        start = state.narrow(size) if sub is None else state.narrow(size).widen(sub)
        sub, s = _scan(learner, X, rooms, order[a:b], start, a, table)
        outs.append(s)
    if sub.capacity < state.capacity:
        sub = state.widen(sub)
    return jnp.concatenate(outs, axis=0), sub


def _n_rooms(rooms, n_rooms):
    if n_rooms is None:
        if is_traced(rooms):
            raise ValueError("n_rooms: required when rooms is traced (inside jit)")
        r = np.asarray(rooms)
        return int(r.max()) + 1 if r.size else 1
    return check_int("n_rooms", n_rooms, min_value=1)


def run_ordering(learner: Learner, X, rooms, order, *, n_rooms=None):
    """Stream ``X[order]`` through ``learner``: scores before each update.

    Jitted (one compilation per learner, shapes and ``n_rooms``);
    ``jax.vmap(run_ordering, in_axes=(None, None, None, 0))`` maps over an
    ``[n_orderings, n_steps]`` array of orders without recompiling per ordering.

    Args:
      learner: a :class:`Learner`.
      X: ``[n_samples, dim]`` features in [0, 1] (validated when concrete).
      rooms: ``[n_samples]`` int room labels.
      order: ``[n_steps]`` int sample indices.
      n_rooms: number of rooms (static); default ``max(rooms) + 1`` (needs
        concrete ``rooms``).

    Returns:
      ``(scores [n_steps, n_rooms], final_state)``; ``scores[t]`` is the
      learner's output for ``X[order[t]]`` after updates on ``order[:t]``.
    """
    n_rooms = _n_rooms(rooms, n_rooms)
    if not (is_traced(X) or is_traced(rooms)):
        X, rooms = validate(X, rooms, n_rooms, order=order)
    order = jnp.asarray(order, jnp.int32)
    if order.ndim != 1:
        raise ValueError(f"order: expected rank 1 (vmap for more), got shape {order.shape}")
    return _run_ordering(learner, jnp.asarray(X), jnp.asarray(rooms, jnp.int32), order, n_rooms)


def run_orderings(learner: Learner, X, rooms, orders, *, n_rooms=None, batch_size=None):
    """:func:`run_ordering` over ``orders [n_orderings, n_steps]``.

    ``batch_size`` orderings are vmapped at once and the batches run in
    sequence (``lax.map``), which bounds memory and keeps each batch's states
    in cache; ``1`` runs the orderings one by one unbatched; ``None`` vmaps all
    orderings at once. (Measured on 2 CPU cores, D = 4228: uint8 HARAM is
    fastest around 16, float32 and hierarchical HARAM unbatched.)

    Returns:
      ``(scores [n_orderings, n_steps, n_rooms], final states stacked)``.
    """
    n_rooms = _n_rooms(rooms, n_rooms)
    if not (is_traced(X) or is_traced(rooms)):
        X, rooms = validate(X, rooms, n_rooms, order=orders)
    orders = jnp.asarray(orders, jnp.int32)
    if orders.ndim != 2:
        raise ValueError(f"orders: expected shape [n_orderings, n_steps], got {orders.shape}")
    if batch_size is not None:
        batch_size = check_int("batch_size", batch_size, min_value=1)
    # equal parts of the orderings on the CPU devices, concurrently, as one SPMD program
    # (compiled once; each part padded to whole batches, so no lax.map remainder body)
    group = orders.shape[0] if batch_size is None else batch_size
    return over_devices(lambda g: _orderings_fn(learner, n_rooms, g),
                        (jnp.asarray(X), jnp.asarray(rooms, jnp.int32), orders),
                        (False, False, True), max(group, 1))


@functools.lru_cache(maxsize=64)
def _orderings_fn(learner, n_rooms, batch_size):
    return jax.jit(lambda X, rooms, orders: _run_orderings(learner, X, rooms, orders, n_rooms,
                                                           batch_size))


@functools.partial(jax.jit, static_argnames=("learner", "n_rooms", "batch_size"))
def _run_orderings(learner, X, rooms, orders, n_rooms, batch_size):
    table = batch_table(learner, X, orders.shape[0], orders.shape[1])  # once, for all orderings

    def one(o):
        return _run_ordering(learner, X, rooms, o, n_rooms, table)

    if batch_size is None or batch_size >= orders.shape[0]:
        return jax.vmap(one)(orders)
    if batch_size == 1:  # one ordering at a time, unbatched
        return jax.lax.map(one, orders)
    return jax.lax.map(one, orders, batch_size=batch_size)
