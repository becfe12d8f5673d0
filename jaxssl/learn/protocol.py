"""The Learner protocol: three pure functions plus optional, declared extras.

A learner is ``Learner(init, update, scores)``, like optax's
``GradientTransformation``: ``init(dim, n_rooms) -> state``,
``update(state, x, room) -> state`` and ``scores(state, x) -> [n_rooms]``
(higher = visit first). States are NamedTuples of fixed-shape arrays, so states
of many orderings stack along a leading axis.

A learner may declare extras that the runners (:mod:`jaxssl.learn.runner`,
:func:`jaxssl.explore.run_episodes`) use, in the manner of optax's
``GradientTransformationExtraArgs``: a field that is ``None`` is simply not
used, so every capability has one execution path and nothing is looked up by
name or by ``hasattr``.

* ``step(state, x, room, i, table) -> (state, scores)``: scores then update
  fused into one pass (equal to ``scores`` followed by ``update``; HARAM shares
  its pass over the prototypes). ``i`` is the sample index of ``x`` in the
  sample set and ``table`` what ``prepare`` made of it (or None).
* ``prepare(X) -> table | None``: a per-sample-set precomputation made once per
  runner call, outside the loops over orderings (HARAM: pairwise overlaps).
* ``bounded``: a :class:`Bounded` - the state has a fixed capacity of which
  only the first ``t`` slots can be filled after ``t`` updates, so scans may
  run on a narrowed state (:func:`jaxssl.learn.scan.scan_filled`).

References: Z. Zhang, "Sound Source Localization in Complex Indoor Environment:
A Self-Supervised Incremental Learning Approach", M.S. thesis, UCLA, 2019,
section 3; optax's ``GradientTransformation`` / ``GradientTransformationExtraArgs``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax

__all__ = ["Bounded", "Learner", "as_learner", "fused_step", "table_for"]


class Bounded(NamedTuple):
    """A fill-bounded state: after ``t`` updates only slots ``[0, t)`` can be non-empty.

    Attributes:
      capacity: ``capacity(state) -> int`` (static) number of slots.
      narrow: ``narrow(state, size) -> state`` restricted to its first ``size`` slots.
      widen: ``widen(full, sub) -> state``: ``sub`` (a narrowed state) written back
        into the full-capacity ``full``.
    """

    capacity: Callable[[Any], int]
    narrow: Callable[[Any, int], Any]
    widen: Callable[[Any, Any], Any]


class Learner(NamedTuple):
    """An incremental room ranker: three pure, jittable functions and optional extras.

    Attributes:
      init: ``init(dim, n_rooms) -> state`` with static Python ints.
      update: ``update(state, x, room) -> state``; ``x`` ``[dim]`` in [0, 1],
        ``room`` an int32 scalar in ``[0, n_rooms)``.
      scores: ``scores(state, x) -> [n_rooms]`` float, higher = visit first;
        always finite (rooms never seen score like any unseen room).
      step: optional fused ``step(state, x, room, i, table) -> (state, scores)``
        (module docstring); None: ``scores`` then ``update``.
      prepare: optional ``prepare(X [n, dim]) -> table`` (or None) for ``step``.
      bounded: optional :class:`Bounded` capability of the state.

    A learner is a static argument of the jitted runners: build it once (equal
    factory settings should return the same object) and reuse it.
    """

    init: Callable[[int, int], Any]
    update: Callable[[Any, jax.Array, jax.Array], Any]
    scores: Callable[[Any, jax.Array], jax.Array]
    step: Callable[..., tuple[Any, jax.Array]] | None = None
    prepare: Callable[[jax.Array], Any] | None = None
    bounded: Bounded | None = None


def as_learner(learner, name: str = "learner") -> Learner:
    """``learner`` as a :class:`Learner`: itself, or any ``(init, update, scores)``
    triple of callables (e.g. a user's own NamedTuple), without extras.

    Raises:
      ValueError naming ``name`` when it is neither.
    """
    if isinstance(learner, Learner):
        return learner
    try:
        fns = tuple(learner)
    except TypeError:
        fns = ()
    if len(fns) != 3 or not all(callable(f) for f in fns):
        raise ValueError(f"{name}: expected a jaxssl.learn.Learner or an (init, update, scores) "
                         f"triple of callables, got {type(learner).__name__}")
    return Learner(*fns)


def fused_step(learner: Learner):
    """The learner's ``step`` (``(state, x, room, i, table) -> (state, scores)``): its
    declared one, else ``scores`` then ``update``."""
    if learner.step is not None:
        return learner.step

    def step(state, x, room, i=None, table=None):
        s = learner.scores(state, x)
        return learner.update(state, x, room), s

    return step


def table_for(learner: Learner, X, n_episodes: int, n_steps: int):
    """``learner.prepare(X)`` for a batch of ``n_episodes`` episodes of ``n_steps`` over
    ``X [n, D]``, or None: not declared, or it would cost more than it saves (a
    pairwise table is ~n² rows of work; the episodes' overlap passes up to
    ~n_episodes·n_steps²/2)."""
    n = X.shape[-2]
    if learner.prepare is None or n * n > n_episodes * n_steps * n_steps // 4:
        return None
    return learner.prepare(X)
