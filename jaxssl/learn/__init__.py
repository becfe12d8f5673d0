"""Incremental room rankers: the Learner protocol, HARAM, an online MLP and baselines.

Every learner is ``Learner(init, update, scores)`` with fixed-shape NamedTuple
state and optional declared extras (``step``, ``prepare``, ``bounded``);
:func:`run_ordering` streams one sample ordering through it (``lax.scan``,
scores before each update) and is ``jax.vmap``-able over orders.
"""

from .baselines import FrequencyState, RandomState, frequency_prior, random_ranking
from .haram import HaramConfig, HaramState, haram
from .mlp import MLPState, online_mlp
from .protocol import Bounded, Learner, as_learner, fused_step, table_for
from .runner import run_ordering, run_orderings, validate
from .scan import chunk_plan, fill_chunks, scan_filled

__all__ = [
    "Learner",
    "Bounded",
    "as_learner",
    "fused_step",
    "table_for",
    "scan_filled",
    "chunk_plan",
    "fill_chunks",
    "run_ordering",
    "run_orderings",
    "validate",
    "haram",
    "HaramConfig",
    "HaramState",
    "online_mlp",
    "MLPState",
    "random_ranking",
    "RandomState",
    "frequency_prior",
    "FrequencyState",
]
