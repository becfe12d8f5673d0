"""The self-supervised exploration episode: rank rooms, visit them, detect the user, learn.

One episode streams the samples of one ordering through a learner (the
``Learner`` protocol of :mod:`jaxssl.learn`: ``init(dim, n_rooms)``,
``update(state, x, room)``, ``scores(state, x)``, optional extras) inside a
``lax.scan`` (:func:`jaxssl.learn.scan_filled`). Per sample the robot

1. asks the learner for room scores (before the update, as the robot would),
2. ranks the candidate rooms by score, ties broken at random by the step key
   (before the first update the ranking is uniformly random, whatever the
   untrained learner's scores are),
3. drives from the station to the rooms in that order until its detector
   fires, then back to the station,
4. labels the sample with the room where the detector fired and updates the
   learner; a sample never detected after all rooms gives no update.

:func:`jaxssl.explore.run_episodes` runs many episodes at once.

References: Z. Zhang, "Sound Source Localization in Complex Indoor Environment:
A Self-Supervised Incremental Learning Approach", M.S. thesis, UCLA, 2019,
sections 3.2 and 4.2; the original CIESSL-py evaluator (first/second hit = found
within one / two visits).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxssl.learn import as_learner, fused_step, scan_filled

__all__ = ["Detector", "EpisodeTrace", "episode", "rank_rooms"]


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


def rank_rooms(tie, scores, room_mask, informed):
    """Rooms ``[R]`` (int32) by descending ``scores [R]``, ties (and every room when not
    ``informed``) broken by ascending ``tie [R]``; rooms outside ``room_mask`` last."""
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
      learner: a ``jaxssl.learn.Learner``, or any (init, update, scores) triple.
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
        unconditional and runs as the learner's fused ``step`` (scores then
        update in one pass; :func:`jaxssl.learn.fused_step`), which also saves a
        select over the learner state per step. :func:`jaxssl.explore.run_episodes` sets it
        when that holds for concrete inputs.
      table: the learner's per-sample-set table for its ``step``
        (:func:`jaxssl.learn.table_for`), made once by a caller that runs many
        episodes on ``X`` (``run_episodes`` does); None: not used.

    Returns:
      :class:`EpisodeTrace` with leading axis ``[n_steps]``.

    Pure and jittable; ``jax.vmap`` over ``key`` and ``order`` (and over stacked
    ``X, rooms, travel, room_mask`` for several layouts) needs no recompilation
    per ordering. Inputs are not validated here (they may be traced): call
    :func:`jaxssl.explore.validate_episode_inputs` or use
    :func:`jaxssl.explore.run_episodes`.

    References: Zhang 2019 (module docstring), sections 3.2, 4.2 (visit in ranked
    order, label by detection, return to the station; random ranking before the
    first sample).
    """
    learner = as_learner(learner)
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

    fused = fused_step(learner) if always_found else None

    def step(carry, inputs):
        state, n_updates = carry
        (tie, u), idx = inputs
        valid = idx >= 0
        i = jnp.maximum(idx, 0)
        x = X[i]
        r = rooms[i]
        if fused is not None:
            # Perfect detector, no padding: every step updates with the true room (= the
            # label), so scores and update run as one step (no select over the state).
            fused_state, scores = fused(state, x, r, i, table)
        else:
            scores = learner.scores(state, x)
        ranking = rank_rooms(tie, scores, room_mask, n_updates > 0)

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
    (_, _), trace = scan_filled(learner, step, state0, jnp.int32(0),
                                ((u[:, 0], u[:, 1]), order))
    return trace
