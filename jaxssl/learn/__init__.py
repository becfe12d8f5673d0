"""Incremental room rankers: the Learner protocol, HARAM, an online MLP and baselines.

Every learner is ``Learner(init, update, scores)`` with fixed-shape NamedTuple
state; :func:`run_ordering` streams one sample ordering through it
(``lax.scan``, scores before each update) and is ``jax.vmap``-able over orders.
"""

from ._api import Learner, run_ordering, run_orderings, validate
from .baselines import FrequencyState, RandomState, frequency_prior, random_ranking
from .haram import HaramState, haram
from .mlp import MLPState, online_mlp

__all__ = [
    "Learner",
    "run_ordering",
    "run_orderings",
    "validate",
    "haram",
    "HaramState",
    "online_mlp",
    "MLPState",
    "random_ranking",
    "RandomState",
    "frequency_prior",
    "FrequencyState",
]
