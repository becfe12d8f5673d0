"""Tiny learners following the jaxssl.learn Learner protocol (init, update, scores)."""

from typing import NamedTuple

import jax.numpy as jnp
import pytest


class ToyLearner(NamedTuple):
    init: object
    update: object
    scores: object


def _nearest_init(dim, n_rooms):
    return (jnp.zeros((n_rooms, dim)), jnp.zeros((n_rooms,), jnp.int32))


def _nearest_update(state, x, room):
    protos, counts = state
    return (protos.at[room].set(x), counts.at[room].add(1))


def _nearest_scores(state, x):
    protos, counts = state
    return jnp.where(counts > 0, -jnp.sum((protos - x) ** 2, -1), -jnp.inf)


@pytest.fixture(scope="session")
def nearest_learner():
    """Scores rooms by -squared distance to the room's last labelled sample."""
    return ToyLearner(_nearest_init, _nearest_update, _nearest_scores)


def _biased_init(dim, n_rooms):
    return jnp.zeros((n_rooms,), jnp.int32)


def _biased_update(counts, x, room):
    return counts.at[room].add(1)


def _biased_scores(counts, x):
    # Prefers room 0 strongly, then by counts: an untrained learner with non-flat scores.
    return counts.astype(jnp.float32) - 100.0 * jnp.arange(counts.shape[0])


@pytest.fixture(scope="session")
def biased_learner():
    return ToyLearner(_biased_init, _biased_update, _biased_scores)


def _const_init(dim, n_rooms):
    return jnp.zeros((n_rooms,))


@pytest.fixture(scope="session")
def constant_learner():
    """Flat scores: the episode's random tie-breaking makes it a random ranking."""
    return ToyLearner(_const_init, lambda s, x, r: s, lambda s, x: s)
