"""The self-supervised exploration episode: rank rooms, visit them, detect the user, learn.

One episode streams the samples of one ordering through a learner (the
``Learner`` protocol of :mod:`jaxssl.learn`: ``init(dim, n_rooms)``,
``update(state, x, room)``, ``scores(state, x)``) inside a ``lax.scan``.  Per
sample the robot

1. asks the learner for room scores (before the update, as the robot would),
2. ranks the candidate rooms by score, ties broken at random by the step key
   (before the first update the ranking is uniformly random, whatever the
   untrained learner's scores are),
3. drives from the station to the rooms in that order until its detector
   fires, then back to the station,
4. labels the sample with the room where the detector fired and updates the
   learner; a sample never detected after all rooms gives no update.

References: Sun, "Self-supervised incremental learning for sound source
localization in complex indoor environment" (thesis, seeds/000), sections 3.2
and 4.2; the original CIESSL-py evaluator (first/second hit = found within one
/ two visits).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl._checks import check_array, check_int, check_unit_interval, is_traced
from jaxssl._parallel import over_cores, over_devices
from jaxssl._parallel import spmd_program as _spmd  # noqa: F401 (tests)

__all__ = ["Detector", "EpisodeTrace", "episode", "run_episodes", "validate_episode_inputs",
           "state_bytes"]


class Detector(NamedTuple):
    """The robot's person detector (OpenPose in the thesis).

    Attributes:
      p_detect: probability of detecting the user when the robot enters the
        room the user is in (1.0 = perfect).
      p_false: probability of a false detection when the robot enters a room
        the user is not in (0.0 = none). A false detection stops the search and
        labels the sample with that (wrong) room: label noise.

    Both are plain floats or scalar arrays, so a sweep can ``vmap`` over them.
    """

    p_detect: float = 1.0
    p_false: float = 0.0


class EpisodeTrace(NamedTuple):
    """Per-step record of one episode; every field has leading axis ``[n_steps]``.

    Attributes:
      scores: ``[T, R]`` learner scores before the update (masked rooms: as
        returned by the learner, never used).
      ranking: ``[T, R]`` int32, room indices in the order the robot would
        visit them (masked rooms last).
      visits: ``[T, R]`` int32, the rooms actually visited in order, ``-1``
        after the search stopped.
      n_visits: ``[T]`` int32, rooms entered (1..R_valid); 0 for a padding step.
      hit_visit: ``[T]`` int32, 1-based visit at which the user was detected
        in their true room; 0 if not (missed, or a false detection came first).
        With a perfect detector it is the true room's rank + 1.
      wrong_visits: ``[T]`` int32, visits that did not find the user
        (``n_visits - (hit_visit > 0)``); with a perfect detector = the number
        of wrong rooms visited before the user's room (thesis Fig. 4.5).
      found: ``[T]`` bool, the detector fired somewhere (an update happened).
      correct: ``[T]`` bool, it fired in the user's room (``hit_visit > 0``).
      label: ``[T]`` int32, room used for the update, ``-1`` if none.
      room: ``[T]`` int32, the user's true room.
      sample: ``[T]`` int32, the sample index streamed (``order``), -1 = padding.
      travel: ``[T]`` float, metres driven: station -> visited rooms -> station.
      valid: ``[T]`` bool, False for padding steps (``order < 0``).
    """

    scores: jax.Array
    ranking: jax.Array
    visits: jax.Array
    n_visits: jax.Array
    hit_visit: jax.Array
    wrong_visits: jax.Array
    found: jax.Array
    correct: jax.Array
    label: jax.Array
    room: jax.Array
    sample: jax.Array
    travel: jax.Array
    valid: jax.Array


def _rank(tie, scores, room_mask, informed):
    """Rooms sorted by descending score, ties (and uninformed steps) broken by ``tie`` [R]."""
    primary = jnp.where(informed, -scores.astype(tie.dtype), jnp.zeros_like(tie))
    primary = jnp.where(jnp.isnan(primary), jnp.inf, primary)
    # Masked rooms go last: their primary key exceeds every finite score (and
    # an inf score of a valid room sorts before them by the secondary key 2).
    big = jnp.finfo(tie.dtype).max
    primary = jnp.where(room_mask, jnp.minimum(primary, big), jnp.inf)
    tie = jnp.where(room_mask, tie, 2.0)
    return jnp.lexsort((tie, primary)).astype(jnp.int32)


def episode(key, learner, X, rooms, order, travel, *, detector=Detector(), room_mask=None,
            always_found: bool = False, table=None) -> EpisodeTrace:
    """Stream the samples ``X[order]`` through ``learner`` with robot exploration.

    Args:
      key: PRNG key for the step draws (tie-breaking uniforms, detector uniforms).
      learner: a ``jaxssl.learn.Learner`` (init, update, scores).
      X: ``[n_samples, D]`` features in [0, 1] (or uint8 = value*255 for
        learners that accept it, e.g. quantized HARAM).
      rooms: ``[n_samples]`` int, the user's room of each sample (0..R-1).
      order: ``[n_steps]`` int, sample indices in streaming order; ``-1`` marks
        a padding step (no sample, no update, ``valid=False``) so orderings of
        layouts with fewer samples can be stacked.
      travel: ``[R+1, R+1]`` metres, index 0 = robot station, ``i+1`` = room
        ``i``'s viewing point (``SampleBank.travel`` / ``Scene.travel``).
      detector: :class:`Detector` (perfect by default).
      room_mask: optional ``[R]`` bool, rooms that exist in this layout
        (padded layouts); masked rooms are never visited nor labelled.
      always_found: static promise that every step finds the user (a perfect
        detector ``Detector(1, 0)`` and no padding steps); the update is then
        unconditional, which saves a select over the learner state per step.
        :func:`run_episodes` sets it when that holds for concrete inputs.
      table: the learner's per-bank precomputation for its fused step
        (``jaxssl.learn._api.batch_table``), made once by a caller that runs many
        episodes on ``X`` (:func:`run_episodes` does); None: not used.

    Returns:
      :class:`EpisodeTrace` with leading axis ``[n_steps]``.

    Pure and jittable; ``jax.vmap`` over ``key`` and ``order`` (and over stacked
    ``X, rooms, travel, room_mask`` for several layouts) needs no recompilation
    per ordering. Inputs are not validated here (they may be traced): call
    :func:`validate_episode_inputs` or use :func:`run_episodes`.

    References: thesis seeds/000 sections 3.2, 4.2 (visit in ranked order, label
    by detection, return to the station; random ranking before the first sample).
    """
    X = jnp.asarray(X)
    rooms = jnp.asarray(rooms, jnp.int32)
    order = jnp.asarray(order, jnp.int32)
    travel = jnp.asarray(travel)
    n_rooms = travel.shape[-1] - 1
    if room_mask is None:
        room_mask = jnp.ones((n_rooms,), bool)
    room_mask = jnp.asarray(room_mask, bool)
    n_valid = jnp.sum(room_mask.astype(jnp.int32))
    p_detect = jnp.asarray(detector.p_detect, travel.dtype)
    p_false = jnp.asarray(detector.p_false, travel.dtype)
    state0 = learner.init(X.shape[-1], n_rooms)
    positions = jnp.arange(n_rooms)

    fused = _fused_step(learner)[0] if always_found else None

    def step(carry, inputs):
        state, n_updates = carry
        t = n_updates  # with always_found: updates so far = steps so far
        (tie, u), idx = inputs
        valid = idx >= 0
        i = jnp.maximum(idx, 0)
        x = X[i]
        r = rooms[i]
        if fused is not None:
            # The learner's registered one-pass scores-then-update (jaxssl.learn's runners
            # use it too): the same scores and state, half the passes over the prototypes.
            fused_state, scores = fused(state, x, r, t, i, table)
        else:
            scores = learner.scores(state, x)
        ranking = _rank(tie, scores, room_mask, n_updates > 0)

        # u: detector draw for each visit position; only the first firing counts.
        is_user = ranking == r
        fires = (u < jnp.where(is_user, p_detect, p_false)) & (positions < n_valid)
        found = jnp.any(fires) & valid
        pos = jnp.where(found, jnp.argmax(fires), n_valid - 1)
        n_visits = jnp.where(valid, pos + 1, 0).astype(jnp.int32)
        label = jnp.where(found, ranking[pos], -1).astype(jnp.int32)
        correct = found & (label == r)
        hit_visit = jnp.where(correct, pos + 1, 0).astype(jnp.int32)
        wrong = (n_visits - correct.astype(jnp.int32)).astype(jnp.int32)
        visited = positions < n_visits
        visits = jnp.where(visited, ranking, -1).astype(jnp.int32)

        # station -> ranking[0] -> ... -> ranking[n_visits-1] -> station
        nodes = ranking + 1
        prev = jnp.concatenate([jnp.zeros((1,), jnp.int32), nodes[:-1]])
        legs = jnp.where(visited, travel[prev, nodes], 0.0)
        back = travel[nodes[jnp.maximum(n_visits - 1, 0)], 0]
        dist = jnp.where(valid, jnp.sum(legs) + back, 0.0)

        if fused is not None:
            state = fused_state
        elif always_found:
            # Perfect detector, no padding: every step updates with the true room (= label),
            # so skip the conditional (under vmap a select over the whole state per step).
            state = learner.update(state, x, r)
        else:
            state = jax.lax.cond(
                found, lambda s: learner.update(s, x, jnp.maximum(label, 0)), lambda s: s, state)
        out = EpisodeTrace(
            scores=scores, ranking=ranking, visits=visits, n_visits=n_visits,
            hit_visit=hit_visit, wrong_visits=wrong, found=found, correct=correct,
            label=label, room=jnp.where(valid, r, -1).astype(jnp.int32),
            sample=jnp.where(valid, idx, -1).astype(jnp.int32), travel=dist, valid=valid)
        return (state, n_updates + found.astype(jnp.int32)), out

    # All step randomness drawn up front (one vectorised draw, a small scan body):
    # [T, 0, R] tie-breakers for the ranking, [T, 1, R] detector draws per visit.
    n_steps = order.shape[0]
    u = jax.random.uniform(key, (n_steps, 2, n_rooms), dtype=travel.dtype)
    carry = (state0, jnp.int32(0))
    outs = []
    for a, b, size in _chunks(state0, n_steps):
        # After t steps at most t updates happened, so a fixed-capacity learner state
        # (HaramState.narrow/widen) needs only its first `size >= b` slots in [a, b).
        state, n_up = carry
        sub = state.narrow(size) if size is not None else state
        (sub, n_up), tr = jax.lax.scan(step, (sub, n_up), ((u[a:b, 0], u[a:b, 1]), order[a:b]))
        carry = (state.widen(sub) if size is not None else sub, n_up)
        outs.append(tr)
    if len(outs) == 1:
        return outs[0]
    return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x, axis=0), *outs)


def _fused_step(learner):
    """``(step, prepare)`` registered by ``jaxssl.learn`` (step: ``(state, x, room, t, i,
    table) -> (state, scores)``), or ``(None, prepare -> None)``."""
    try:
        from jaxssl.learn._api import fused_step
    except ImportError:  # pragma: no cover - learners from elsewhere
        return None, (lambda X: None)
    return fused_step(learner)


def _batch_table(learner, X, n_episodes, n_steps):
    try:
        from jaxssl.learn._api import batch_table
    except ImportError:  # pragma: no cover
        return None
    return batch_table(learner, X, n_episodes, n_steps)


# Chunk the scan only for learner states at least this big (elements): each chunk is
# one more compiled scan body, worth it only when the per-step work is large.
_CHUNK_MIN_ELEMENTS = 1 << 18


def _chunks(state, n_steps: int):
    """Static step chunks ``(start, stop, size)`` with ``size >= stop`` (or size None)."""
    n_el = sum(int(np.prod(leaf.shape)) for leaf in jax.tree_util.tree_leaves(state))
    if (n_steps == 0 or not hasattr(state, "narrow") or not hasattr(state, "widen")
            or n_el < _CHUNK_MIN_ELEMENTS):
        return [(0, n_steps, None)]
    capacity = int(state.capacity)
    out, a, size = [], 0, 32
    while a < n_steps:
        size = min(size, capacity)
        b = n_steps if size >= capacity else min(n_steps, size)
        out.append((a, b, size if size < capacity else None))
        a, size = b, size * 2
    return out


def validate_episode_inputs(X, rooms, orders, travel, *, detector=Detector(), room_mask=None):
    """Check episode inputs at the Python boundary; raises ``ValueError`` naming the argument.

    Accepts one layout (``X [n, D]``, ``rooms [n]``, ``orders [..., T]``,
    ``travel [R+1, R+1]``, ``room_mask [R]``) or stacked layouts (a leading
    ``[L]`` axis on each; ``orders [L, O, T]``).
    """
    X = check_array("X", X, ndim=(2, 3), dtype_kind="fu")
    stacked = X.ndim == 3
    lead = X.shape[:1] if stacked else ()
    if np.dtype(X.dtype).kind == "u":
        if X.dtype != np.uint8:
            raise ValueError(f"X: unsigned integer features must be uint8 (value/255), got {X.dtype}")
    else:
        check_unit_interval("X", X)
    rooms = check_array("rooms", rooms, ndim=len(lead) + 1, dtype_kind="iu")
    if rooms.shape != X.shape[:-1]:
        raise ValueError(f"rooms: expected shape {X.shape[:-1]} (one per sample of X), "
                         f"got {rooms.shape}")
    travel = check_array("travel", travel, ndim=len(lead) + 2, dtype_kind="fiu")
    if travel.shape[:len(lead)] != lead or travel.shape[-1] != travel.shape[-2]:
        raise ValueError(f"travel: expected shape {lead + ('R+1', 'R+1')}, got {travel.shape}")
    n_rooms = travel.shape[-1] - 1
    if n_rooms < 1:
        raise ValueError("travel: needs at least one room (shape [R+1, R+1] with R >= 1)")
    if not is_traced(travel) and np.any(np.asarray(travel) < 0):
        raise ValueError("travel: distances must be >= 0 (inf for unreachable)")
    if room_mask is not None:
        room_mask = check_array("room_mask", room_mask, shape=lead + (n_rooms,))
        if not is_traced(room_mask) and np.any(np.sum(np.asarray(room_mask, bool), -1) < 1):
            raise ValueError("room_mask: every layout needs at least one room")
    orders = check_array("orders", orders, min_ndim=len(lead) + 1, dtype_kind="iu")
    if stacked and orders.shape[0] != lead[0]:
        raise ValueError(f"orders: expected leading layout axis {lead[0]}, got {orders.shape}")
    if not is_traced(rooms):
        r = np.asarray(rooms)
        if r.size and (r.min() < 0 or r.max() >= n_rooms):
            raise ValueError(f"rooms: indices must lie in [0, {n_rooms - 1}] (travel has "
                             f"{n_rooms} rooms), got range [{r.min()}, {r.max()}]")
        if room_mask is not None and not is_traced(room_mask):
            m = np.asarray(room_mask, bool)
            ok = np.take_along_axis(m, r, -1) if stacked else m[r]
            if not np.all(ok):
                raise ValueError("rooms: a sample's room is masked out by room_mask")
    if not is_traced(orders):
        o = np.asarray(orders)
        if o.size and (o.min() < -1 or o.max() >= X.shape[-2]):
            raise ValueError(f"orders: sample indices must lie in [0, {X.shape[-2] - 1}] "
                             f"(or -1 for padding), got range [{o.min()}, {o.max()}]")
    for name in ("p_detect", "p_false"):
        v = getattr(detector, name)
        if not is_traced(v):
            a = np.asarray(v, float)
            if a.ndim != 0 or not np.isfinite(a) or a < 0 or a > 1:
                raise ValueError(f"detector.{name}: expected a probability in [0, 1], got {v!r}")


@functools.lru_cache(maxsize=64)
def _batched(learner, n_order_axes: int, stacked: bool, always_found: bool = False,
             sequential: int = 0):
    def one(key, X, rooms, order, travel, detector, room_mask, table):
        return episode(key, learner, X, rooms, order, travel, detector=detector,
                       room_mask=room_mask, always_found=always_found, table=table)

    f = one
    for d in range(n_order_axes):
        if sequential and d == n_order_axes - 1:
            # Small vmapped groups of `sequential` orderings one after another inside one
            # compiled program (lax.map): the group's states stay in cache, and learners
            # whose step cost grows with their fill (HARAM) pay only for the group's
            # largest fill.
            def f(keys, X, rooms, orders, travel, detector, room_mask, table, g=f):
                return jax.lax.map(
                    lambda ko: g(ko[0], X, rooms, ko[1], travel, detector, room_mask, table),
                    (keys, orders), batch_size=None if sequential == 1 else sequential)
        else:
            f = jax.vmap(f, in_axes=(0, None, None, 0, None, None, None, None))

    def with_table(keys, X, rooms, orders, travel, detector, room_mask, g=f):
        # the learner's per-bank precomputation, once per layout, outside the
        # loops over orderings
        table = (_batch_table(learner, X, int(np.prod(orders.shape[:-1])), orders.shape[-1])
                 if always_found else None)
        return g(keys, X, rooms, orders, travel, detector, room_mask, table)

    f = with_table
    if stacked:
        f = jax.vmap(f, in_axes=(0, 0, 0, 0, 0, None, 0))
    return jax.jit(f)


@functools.lru_cache(maxsize=64)
def _stacked_flat(learner, always_found: bool, group: int):
    """Stacked layouts x orderings as one flat batch of (layout, ordering) episodes,
    in vmapped groups of ``group`` inside a lax.map: one level of vmap, so a
    learner's batching rules (HARAM's fill-bounded loops, in-place row writes)
    apply to the whole batch; each episode indexes its layout's arrays."""
    def one(key, lay, order, X, rooms, travel, detector, room_mask, tables):
        table = None if tables is None else jax.tree_util.tree_map(lambda t: t[lay], tables)
        return episode(key, learner, X[lay], rooms[lay], order, travel[lay], detector=detector,
                       room_mask=room_mask[lay], always_found=always_found, table=table)

    def f(keys, lay, orders, X, rooms, travel, detector, room_mask):
        per_layout = orders.shape[0] // X.shape[0] or 1
        tables = (jax.vmap(lambda x: _batch_table(learner, x, per_layout, orders.shape[-1]))(X)
                  if always_found else None)  # once per layout
        # lax.map with batch_size vmaps `one` over each group itself
        return jax.lax.map(
            lambda a: one(a[0], a[1], a[2], X, rooms, travel, detector, room_mask, tables),
            (keys, lay, orders), batch_size=None if group == 1 else group)

    return jax.jit(f)


# Split episodes over the devices in one SPMD program with whole vmapped groups per part
# (``jaxssl._parallel.over_devices``); False: one jitted call per device from threads
# (``jaxssl._parallel.over_cores``), the last group a remainder (A/B only).
_SPMD = True


def _over_devices(make, args, split, group: int):
    """:func:`jaxssl._parallel.over_devices`, or its previous thread path if ``_SPMD`` is
    False (the A/B of evals/bench_episodes.py)."""
    return over_devices(make, args, split, group, spmd=_SPMD)


def state_bytes(learner, dim: int, n_rooms: int) -> int:
    """Bytes of one learner state (``learner.init(dim, n_rooms)``), without allocating it."""
    shapes = jax.eval_shape(lambda: learner.init(dim, n_rooms))

    def nbytes(s):
        if jnp.issubdtype(s.dtype, jax.dtypes.prng_key):
            return int(np.prod(s.shape)) * 8  # a threefry key: 2 x uint32
        return int(np.prod(s.shape)) * np.dtype(s.dtype).itemsize

    return int(sum(nbytes(s) for s in jax.tree_util.tree_leaves(shapes)))


def run_episodes(key, learner, X, rooms, orders, travel, *, detector=Detector(),
                 room_mask=None, validate=True, batch_size=None,
                 memory_budget=512 * 2**20, sequential=False) -> EpisodeTrace:
    """Run :func:`episode` for many orderings (and layouts) at once, vmapped and jitted.

    Args:
      key: PRNG key; split into one key per ordering (per layout x ordering).
      learner: a ``jaxssl.learn.Learner``; it is static (one compilation per
        learner object and shapes; any number of orderings reuse it).
      X: ``[n, D]`` or stacked layouts ``[L, n, D]`` in [0, 1].
      rooms: ``[n]`` or ``[L, n]`` int.
      orders: ``[O, T]`` (or ``[T]``) sample indices, ``[L, O, T]`` when stacked;
        -1 = padding step.
      travel: ``[R+1, R+1]`` or ``[L, R+1, R+1]`` metres.
      detector: :class:`Detector`.
      room_mask: ``[R]`` / ``[L, R]`` bool, or None (all rooms exist).
      validate: check inputs first (:func:`validate_episode_inputs`).
      batch_size: orderings per vmapped call (the ordering axis is processed in
        equal chunks, the last one padded, so one compilation serves all
        chunks). ``None``: as many as fit ``memory_budget`` bytes of learner
        state (x4 for the scan's temporaries).
      memory_budget: bytes, used when ``batch_size`` is None.
      sequential: run groups of ``batch_size`` orderings (default 16) one after
        another inside one compiled program (``lax.map`` over vmapped groups)
        instead of one vmap over all; same results, faster for HARAM on CPU
        (its per-step cost follows the group's largest fill).
        ``batch_size=1``: strictly one ordering at a time. The orderings (stacked:
        layouts x orderings) are divided over the CPU devices in one SPMD program,
        compiled once, each part padded to whole groups (:func:`_over_devices`).

    Key splitting does not depend on ``batch_size``: results are identical for
    any chunking.

    Returns:
      :class:`EpisodeTrace` whose fields have leading axes ``orders.shape[:-1]``
      (``[O, T, ...]`` or ``[L, O, T, ...]``).
    """
    if validate:
        validate_episode_inputs(X, rooms, orders, travel, detector=detector, room_mask=room_mask)
    X = jnp.asarray(X)  # uint8 (value/255) passes through to learners that take it
    fdt = X.dtype if jnp.issubdtype(X.dtype, jnp.floating) else jnp.asarray(0.0).dtype
    stacked = X.ndim == 3
    orders = jnp.asarray(orders, jnp.int32)
    travel = jnp.asarray(travel, fdt)
    n_rooms = travel.shape[-1] - 1
    lead = orders.shape[:-1]
    if room_mask is None:
        room_mask = jnp.ones(lead[:1] + (n_rooms,) if stacked else (n_rooms,), bool)
    room_mask = jnp.asarray(room_mask, bool)
    n_order_axes = len(lead) - (1 if stacked else 0)
    if lead:
        keys = jax.random.split(key, int(np.prod(lead)))
        keys = keys.reshape(lead + keys.shape[1:])
    else:
        keys = key
    always = (not any(is_traced(v) for v in detector) and not is_traced(orders)
              and float(detector.p_detect) == 1.0 and float(detector.p_false) == 0.0
              and bool(jnp.all(orders >= 0)))
    detector = Detector(*(jnp.asarray(v, fdt) for v in detector))
    rooms = jnp.asarray(rooms, jnp.int32)
    seq = 0
    if sequential:
        seq = 16 if batch_size is None else check_int("batch_size", batch_size, min_value=1)
    if stacked and seq and n_order_axes == 1:
        # layouts x orderings flattened into one batch, split over the CPU devices
        n_l, n_o = lead
        lay = jnp.repeat(jnp.arange(n_l, dtype=jnp.int32), n_o)
        out = _over_devices(lambda g: _stacked_flat(learner, always, g),
                            (keys.reshape(n_l * n_o), lay, orders.reshape(n_l * n_o, -1), X,
                             rooms, travel, detector, room_mask),
                            (True, True, True, False, False, False, False, False), seq)
        return jax.tree_util.tree_map(lambda a: a.reshape((n_l, n_o) + a.shape[1:]), out)
    if not stacked and seq and n_order_axes == 1:  # one layout, orderings [O, T]
        return _over_devices(lambda g: _batched(learner, 1, False, always, g),
                             (keys, X, rooms, orders, travel, detector, room_mask),
                             (True, False, False, True, False, False, False), seq)
    f = _batched(learner, n_order_axes, stacked, always, seq)
    if n_order_axes == 0:
        return f(keys, X, rooms, orders, travel, detector, room_mask)
    ax = 1 if stacked else 0  # the ordering axis that is chunked
    n_o = orders.shape[ax]
    if batch_size is None:
        per = state_bytes(learner, X.shape[-1], n_rooms) * 4 * (lead[0] if stacked else 1)
        per *= int(np.prod(lead[ax + 1:])) if len(lead) > ax + 1 else 1
        batch_size = max(1, int(memory_budget // max(per, 1)))
    batch_size = min(int(batch_size), n_o)
    args = (keys, X, rooms, orders, travel, detector, room_mask)
    if sequential:  # equal parts of the orderings on the CPU cores, concurrently
        return over_cores(f, args, (True, False, False, True, False, False, False), axis=ax)
    if batch_size >= n_o:
        return f(*args)
    n_chunks = -(-n_o // batch_size)
    pad = n_chunks * batch_size - n_o
    take = np.concatenate([np.arange(n_o), np.zeros(pad, int)])
    outs = []
    for c in range(n_chunks):
        idx = take[c * batch_size:(c + 1) * batch_size]
        outs.append(jax.device_get(f(jnp.take(keys, idx, axis=ax), X, rooms,
                                     jnp.take(orders, idx, axis=ax), travel, detector,
                                     room_mask)))
    full = jax.tree_util.tree_map(lambda *a: np.concatenate(a, axis=ax), *outs)
    return jax.tree_util.tree_map(lambda a: np.take(a, np.arange(n_o), axis=ax), full)
