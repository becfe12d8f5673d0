"""The self-supervised exploration episode (``lax.scan``) and the detector model.

``episode`` runs one sample ordering; ``run_episodes`` runs many orderings (and
stacked layouts) as one jitted batch, compiled once per learner.
"""

from jaxssl.explore.batch import run_episodes, state_bytes, validate_episode_inputs
from jaxssl.explore.episode import Detector, EpisodeTrace, episode, rank_rooms

__all__ = ["Detector", "EpisodeTrace", "episode", "rank_rooms", "run_episodes",
           "validate_episode_inputs", "state_bytes"]
